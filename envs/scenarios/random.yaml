# Random starts, goals and obstacles (feasible by construction, see envs.scenario.RandomLayout).
name: random
layout: random
n_agents: 4
n_max: 8
width: 6.0
height: 6.0
t_max: 400
arrival_distance: 0.3
comm_range: 2.0
random:
  n_circles: 2
  n_rectangles: 2
  size: [0.3, 0.8]
  passage: 0.6
  clearance: 0.25
  min_goal_distance: 2.0
  max_goal_distance: 5.0
