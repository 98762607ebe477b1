# 256 robots grown from envs/scenarios/random.yaml by gbsrl_sb3.run.scale.grown_world(rule='task_world');
# written by benchmarks/zero_shot_worlds.py (docs/evaluation.md, 'Zero-shot to many robots')
name: random_task_world_n256
layout: random
n_agents: 256
n_max: 8
width: 48.0
height: 48.0
t_max: 3200
arrival_distance: 0.3
comm_range: 2.0
random:
  n_circles: 128
  n_rectangles: 128
  size:
  - 0.3
  - 0.8
  passage: 0.6
  clearance: 0.25
  min_goal_distance: 2.0
  max_goal_distance: 5.0
  max_tries: 128000
  tile:
  - 6.0
  - 6.0
position_scale: 3.0
max_neighbours: 7
