# A world in the style of ir-sim's own examples (cf. irsim/usage/03robot_world, 07render,
# 08random_obstacle): robots with a behavior, colours and trails, and no sensors at all. This env
# gives every robot its own LiDAR (envs/irsim.py, docs/irsim.md "Robots without a LiDAR"), and
# `gbsrl evaluate --sim irsim` writes the same LiDAR into the world it hands to ir-sim.
# Three robot groups (manual, random, circle) and one obstacle of every shape: circle,
# rectangle, polygon, linestring and compound.
world:
  height: 10
  width: 10
  step_time: 0.1
  sample_time: 0.1
  offset: [0, 0]
  collision_mode: 'stop'
  control_mode: 'auto'

robot:
  - number: 2
    distribution: {name: 'manual'}
    kinematics: {name: 'diff'}
    shape:
      - {name: 'circle', radius: 0.2}
    state:
      - [1, 1, 0]
      - [1, 9, 0]
    goal:
      - [9, 9, 0]
      - [9, 1, 0]
    vel_min: [0, -1.0]
    vel_max: [0.5, 1.0]
    goal_threshold: 0.3
    behavior: {name: 'dash'}
    color: ['royalblue', 'red']
    plot:
      show_trail: True
      show_goal: True

  - number: 3
    distribution: {name: 'random', range_low: [1, 3, -3.14], range_high: [3, 7, 3.14], min_distance: 1.0}
    kinematics: {name: 'diff'}
    shape: {name: 'circle', radius: 0.2}
    vel_min: [0, -1.0]
    vel_max: [0.5, 1.0]
    goal_threshold: 0.3
    behavior: {name: 'rvo', vxmax: 0.5, vymax: 0.5, acce: 1.0, factor: 1.0}
    color: 'green'

  - number: 3
    distribution: {name: 'circle', radius: 1.5, center: [7, 5]}
    kinematics: {name: 'diff'}
    shape: {name: 'circle', radius: 0.2}
    vel_min: [0, -1.0]
    vel_max: [0.5, 1.0]
    goal_threshold: 0.3
    arrive_mode: position
    color: 'orange'

obstacle:
  - {name: 'pillar', shape: {name: 'circle', radius: 0.4}, state: [5, 8.5, 0]}
  - {name: 'crate', shape: {name: 'rectangle', length: 1.2, width: 0.5}, state: [4.5, 1.5, 0.3]}
  - {name: 'wedge', shape: {name: 'polygon', vertices: [[0, 0], [1.0, 0.2], [0.4, 0.9]]}, state: [4.0, 5.0, 0.0]}
  - name: 'crane'
    state: [8.5, 8.5, 1.57]
    shape:
      name: 'compound'
      parts:
        - {name: 'rectangle', length: 1.0, width: 0.2}
        - {name: 'circle', radius: 0.25, pose: [0.5, 0, 0]}
  - name: 'walls'
    shape: {name: 'linestring', vertices: [[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]}
    state: [0, 0, 0]
