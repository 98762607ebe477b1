# 1024 robots grown from envs/scenarios/random.yaml by gbsrl_sb3.run.scale.grown_world(rule='task_world');
# written by benchmarks/zero_shot_worlds.py (docs/evaluation.md, 'Zero-shot to many robots')
name: random_task_world_n1024
layout: random
n_agents: 1024
n_max: 8
width: 96.0
height: 96.0
t_max: 6400
arrival_distance: 0.3
comm_range: 2.0
random:
  n_circles: 512
  n_rectangles: 512
  size:
  - 0.3
  - 0.8
  passage: 0.6
  clearance: 0.25
  min_goal_distance: 2.0
  max_goal_distance: 5.0
  max_tries: 512000
  tile:
  - 6.0
  - 6.0
position_scale: 3.0
max_neighbours: 7
