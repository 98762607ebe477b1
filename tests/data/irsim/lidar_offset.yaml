# Two robots whose LiDARs sit off-centre (offset [x, y, theta] in the robot frame) with a blind
# zone (range_min) and a 270-degree sweep; a circle given with a centre off its object's origin.
world:
  height: 6
  width: 6
  step_time: 0.1
  sample_time: 0.1
  offset: [0, 0]
  collision_mode: 'stop'
  control_mode: 'auto'

robot:
  - number: 2
    distribution: {name: 'manual'}
    kinematics: {name: 'diff'}
    shape: {name: 'circle', radius: 0.15}
    state:
      - [2.0, 3.0, 0.2]
      - [3.4, 3.6, -2.6]
    goal:
      - [5, 5, 0]
      - [3, 0.8, 0]
    vel_max: [0.4, 2.0]
    vel_min: [-0.1, -2.0]
    sensors:
      - type: 'lidar2d'
        range_min: 0.25
        range_max: 3.5
        angle_range: 4.71238898038469
        number: 61
        noise: False
        std: 0.2
        angle_std: 0.2
        offset: [0.1, -0.05, 0.4]
        alpha: 0.3

obstacle:
  - shape: {name: 'circle', radius: 0.4, center: [0.5, 0.2]}  # centre in the object's frame
    state: [1.5, 4.4, 0.8]
  - shape: {name: 'rectangle', length: 1.5, width: 0.3}
    state: [4.4, 2.0, 1.1]
  - shape: {name: 'polygon', vertices: [[0, 0], [0.8, -0.2], [1.0, 0.6], [0.3, 0.9]]}
    state: [0.6, 1.2, -0.5]
  - shape: {name: 'linestring', vertices: [[0, 0], [6, 0], [6, 6], [0, 6], [0, 0]]}
    state: [0, 0, 0]
