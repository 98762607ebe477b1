# Ten robots on a circle, each bound for the opposite point, in the style of ir-sim's own
# examples (cf. irsim/usage/04collision_avoidance): a behavior, colours, no sensors. This env
# gives every robot its own LiDAR (36 beams over 180 degrees to 3.5 m, LidarSpec's defaults: the
# shipped runs' LiDAR; docs/irsim.md "Robots without a LiDAR"). Ten robots are more than the
# training n_max (8): `gbsrl evaluate results/runs/ours/seed0 --sim irsim --scenario this.yaml`
# is a zero-shot evaluation, in ir-sim itself, of a policy rebuilt for 10 slots.
# Turtlebot3-sized robots, as the shipped runs trained with.
world:
  height: 6
  width: 6
  step_time: 0.1
  sample_time: 0.1
  offset: [0, 0]
  collision_mode: 'stop'
  control_mode: 'auto'

robot:
  - number: 10
    distribution: {name: 'circle', radius: 1.6, center: [3, 3]}
    kinematics: {name: 'diff'}
    shape:
      - {name: 'circle', radius: 0.105}
    behavior: {name: 'rvo', vxmax: 0.22, vymax: 0.22, acce: 1.0, factor: 1.0}
    vel_min: [0, -2.84]
    vel_max: [0.22, 2.84]
    color: ['royalblue', 'red', 'green', 'orange', 'purple', 'yellow', 'cyan', 'magenta', 'lime', 'pink']
    arrive_mode: position
    goal_threshold: 0.3
    plot:
      show_trail: True
      show_goal: True

obstacle:
  - name: 'walls'
    shape: {name: 'linestring', vertices: [[0, 0], [6, 0], [6, 6], [0, 6], [0, 0]]}
    state: [0, 0, 0]
