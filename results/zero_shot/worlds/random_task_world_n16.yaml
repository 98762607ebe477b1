# 16 robots grown from envs/scenarios/random.yaml by gbsrl_sb3.run.scale.grown_world(rule='task_world');
# written by benchmarks/zero_shot_worlds.py (docs/evaluation.md, 'Zero-shot to many robots')
name: random_task_world_n16
layout: random
n_agents: 16
n_max: 8
width: 12.0
height: 12.0
t_max: 800
arrival_distance: 0.3
comm_range: 2.0
random:
  n_circles: 8
  n_rectangles: 8
  size:
  - 0.3
  - 0.8
  passage: 0.6
  clearance: 0.25
  min_goal_distance: 2.0
  max_goal_distance: 5.0
  max_tries: 8000
  tile:
  - 6.0
  - 6.0
position_scale: 3.0
max_neighbours: 7
