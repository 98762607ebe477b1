# One diff robot with a 360-degree LiDAR in a walled room holding one obstacle of each shape.
# In ir-sim's own style (cf. irsim/usage/05lidar_world/lidar_world.yaml).
world:
  height: 5  # the height of the world
  width: 6   # the width of the world
  step_time: 0.1  # 10Hz calculate each step
  collision_mode: 'stop'

robot:
  - kinematics: {name: 'diff'}
    shape: {name: 'circle', radius: 0.2}
    state: [3, 2.5, 0.3]
    goal: [5.2, 1.2, 0]
    vel_min: [0, -1.5]
    vel_max: [0.5, 1.5]
    goal_threshold: 0.2
    sensors:
      - name: 'lidar2d'
        range_min: 0
        range_max: 4
        angle_range: 6.283185307179586
        number: 72
        noise: False

obstacle:
  - shape: {name: 'circle', radius: 0.5}  # radius
    state: [4.8, 3.9, 0]
  - shape: {name: 'rectangle', length: 1.0, width: 0.6}  # length, width
    state: [1.2, 1.0, 0.4]
  - shape: {name: 'polygon', vertices: [[0, 0], [1.1, 0], [0.4, 0.9]]}  # vertices in the body frame
    state: [3.9, 0.4, 0.2]
  - shape: {name: 'linestring', vertices: [[0, 0], [6, 0], [6, 5], [0, 5], [0, 0]]}  # the room's walls
    state: [0, 0, 0]
  - shape: {name: 'linestring', vertices: [[0, 0], [0.9, 0.5]]}
    state: [1.0, 3.6, -0.3]
