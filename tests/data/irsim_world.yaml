# Test world in ir-sim's world-file format (ir-sim 2.12): two Turtlebot3-sized robots crossing an
# 8 m x 6 m room with a pillar, a tilted box and a triangular ramp.
# Objects are given in their own frame and placed by `state: [x, y, theta]`; a rectangle's
# `length` runs along its own x axis and `width` along its y axis. ir-sim has no implicit walls
# around the world, so the room's walls are four linestrings. The LiDAR's beams are spread
# evenly from -angle_range/2 (the robot's right) to +angle_range/2 (its left).
world:
  height: 6.0
  width: 8.0
  step_time: 0.1
  collision_mode: 'stop'

robot:
  - name: 'robot_0'
    kinematics: {name: 'diff'}
    shape: {name: 'circle', radius: 0.105}
    state: [1.0, 1.0, 0.0]
    goal: [7.0, 5.0, 0.0]
    vel_min: [0.0, -2.84]
    vel_max: [0.22, 2.84]
    goal_threshold: 0.3
    sensors:
      - {name: 'lidar2d', range_min: 0.0, range_max: 3.5, angle_range: 3.141592653589793, number: 36, noise: False}
  - name: 'robot_1'
    kinematics: {name: 'diff'}
    shape: {name: 'circle', radius: 0.105}
    state: [1.0, 5.0, -0.5]
    goal: [7.0, 1.0, 0.0]
    vel_min: [0.0, -2.84]
    vel_max: [0.22, 2.84]
    goal_threshold: 0.3
    sensors:
      - {name: 'lidar2d', range_min: 0.0, range_max: 3.5, angle_range: 3.141592653589793, number: 36, noise: False}

obstacle:
  - {name: 'pillar', shape: {name: 'circle', radius: 0.4}, state: [4.0, 3.0, 0.0]}
  - {name: 'box', shape: {name: 'rectangle', length: 1.0, width: 0.6}, state: [2.6, 4.3, 0.4]}
  - {name: 'ramp', shape: {name: 'polygon', vertices: [[0.0, 0.0], [1.1, 0.0], [0.4, 0.9]]}, state: [5.3, 0.7, 0.2]}
  - {name: 'wall_south', shape: {name: 'linestring', vertices: [[0.0, 0.0], [8.0, 0.0]]}, state: [0.0, 0.0, 0.0]}
  - {name: 'wall_east', shape: {name: 'linestring', vertices: [[8.0, 0.0], [8.0, 6.0]]}, state: [0.0, 0.0, 0.0]}
  - {name: 'wall_north', shape: {name: 'linestring', vertices: [[8.0, 6.0], [0.0, 6.0]]}, state: [0.0, 0.0, 0.0]}
  - {name: 'wall_west', shape: {name: 'linestring', vertices: [[0.0, 6.0], [0.0, 0.0]]}, state: [0.0, 0.0, 0.0]}
