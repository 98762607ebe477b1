# Groups, distributions, compound and unobstructed obstacles in a world that does not start at
# the origin (offset): ir-sim's world spans [-3, 7] x [2, 10]; this env's is [0, 10] x [0, 8].
# Every robot shares the LiDAR through a YAML anchor. The random draws (the obstacles of the
# `random` group and their `random_shape` polygons) use custom.seed, so irsim.make(path, seed=7)
# builds the same world.
world:
  height: 8
  width: 10
  step_time: 0.1
  sample_time: 0.2
  offset: [-3, 2]
  collision_mode: 'unobstructed_obstacles'
  control_mode: 'auto'

gui:
  keyboard: {backend: 'mpl'}

custom:
  seed: 7

robot:
  - number: 2
    distribution: {name: 'manual'}
    kinematics: {name: 'diff'}
    shape:
      - {name: 'circle', radius: 0.2}
    state:
      - [-2, 3.5, 0]
      - [-2, 9, -0.5]
    goal:
      - [6, 7, 0]
      - [6, 5]
    vel_max: [0.5, 1.0]
    vel_min: [0, -1.0]
    goal_threshold: 0.3
    behavior:
      - {name: 'dash'}
    color: ['royalblue', 'red']
    plot:
      show_text: True
    sensors: &lidar
      - name: 'lidar2d'
        range_max: 5
        angle_range: 3.14159
        number: 45
        alpha: 0.4

  - number: 3
    distribution: {name: 'circle', radius: 1.2, center: [3, 6]}
    kinematics: {name: 'diff'}
    shape: {name: 'circle', radius: 0.2}
    vel_max: [0.5, 1.0]
    vel_min: [0, -1.0]
    goal_threshold: 0.3
    arrive_mode: position
    color: 'cycle'
    sensors: *lidar

obstacle:
  - number: 3
    distribution: {name: 'manual'}
    state: [[0, 4], [0.5, 8.5, 0.3], [5.5, 3.2, 0.7]]
    shape:
      - {name: 'circle', radius: 0.3}
      - {name: 'rectangle', length: 0.8, width: 0.4}
    color: 'k'

  - number: 3
    distribution: {name: 'random', range_low: [4.6, 8.0, -3.14], range_high: [6.6, 9.6, 3.14], min_distance: 0.6}
    kinematics: {name: 'static'}
    shape: {name: 'polygon', random_shape: true, is_convex: true, avg_radius_range: [0.15, 0.3],
            num_vertices_range: [4, 7]}

  - name: 'crane'
    shape:
      name: 'compound'
      parts:
        - {name: 'rectangle', length: 1.0, width: 0.2}
        - {name: 'circle', radius: 0.25, pose: [0.5, 0, 0]}
        - {name: 'polygon', vertices: [[0, 0], [0.3, 0], [0, 0.3]], pose: [-0.5, 0, 1.0]}
    state: [0.6, 6.0, 0.5]

  - name: 'ghost'  # seen in ir-sim's window only: nothing collides with it nor sees it
    shape: {name: 'circle', radius: 0.4}
    state: [-1.0, 3.5, 0]
    unobstructed: True
    plot:
      obj_linestyle: '--'

  - name: 'parked'  # a robot-like obstacle frozen by static: true
    kinematics: {name: 'diff'}
    behavior: {name: 'dash'}
    static: true
    shape: {name: 'circle', radius: 0.25}
    state: [1.5, 3.0, 0]
    goal: [6, 9, 0]

  - name: 'walls'
    shape: {name: 'linestring', vertices: [[-3, 2], [7, 2], [7, 10], [-3, 10], [-3, 2]]}
    state: [0, 0, 0]
