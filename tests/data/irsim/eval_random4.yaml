# Sim-to-sim evaluation world (results/irsim/README.md): a walled 6 m x 6 m room, four
# Turtlebot3-sized diff robots with random starts and goals, four static obstacles; in ir-sim
# 2.12's own style (cf. irsim/usage/08random_obstacle). `gbsrl evaluate RUN --sim irsim
# --scenario this.yaml` drives it in ir-sim, `--sim builtin` in this package's env; trial k of
# both is drawn with seed 1000000 + k (irsim.make(path, seed=...); envs/irsim.py draws the same).
#
# ir-sim's `random` distribution keeps starts (and goals) min_distance from each other but never
# from obstacles. So the robots are drawn in one box, the hall y in [1.7, 4.3] across the room,
# 1 m apart, and the obstacles stand beside it, at least 0.36 m (robot radius + the training
# clearance 0.25 m) from the box: no start or goal can lie inside or next to an obstacle, whatever
# the seed. Obstacle sizes are the training worlds' (envs/scenarios/random.yaml: 0.3 - 0.8 m).
world:
  height: 6
  width: 6
  step_time: 0.1
  offset: [0, 0]
  collision_mode: 'stop'

robot:
  - number: 4
    distribution: {name: 'random', range_low: [0.5, 1.7, -3.14159], range_high: [5.5, 4.3, 3.14159],
                   min_distance: 1.0}
    kinematics: {name: 'diff'}
    shape: {name: 'circle', radius: 0.105}
    vel_min: [0, -2.84]
    vel_max: [0.22, 2.84]
    goal_threshold: 0.3
    sensors:
      - name: 'lidar2d'
        range_min: 0
        range_max: 3.5
        angle_range: 3.141592653589793
        number: 36
        noise: False

obstacle:
  - {name: 'pillar_s', shape: {name: 'circle', radius: 0.3}, state: [1.5, 1.0, 0]}
  - {name: 'box_s', shape: {name: 'rectangle', length: 0.8, width: 0.4}, state: [4.2, 0.9, 0.3]}
  - {name: 'box_n', shape: {name: 'rectangle', length: 0.6, width: 0.5}, state: [2.0, 5.05, -0.4]}
  - {name: 'pillar_n', shape: {name: 'circle', radius: 0.25}, state: [4.6, 5.0, 0]}
  - name: 'walls'
    shape: {name: 'linestring', vertices: [[0, 0], [6, 0], [6, 6], [0, 6], [0, 0]]}
    state: [0, 0, 0]
