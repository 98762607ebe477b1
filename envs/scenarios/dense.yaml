# Dense crossing flows: 8 robots, half crossing west -> east, half south -> north, through a
# field of 6 round obstacles in the middle (feasible by construction, see envs.scenario.CrossingLayout).
name: dense
layout: crossing
n_agents: 8
n_max: 8
width: 7.0
height: 7.0
t_max: 600
arrival_distance: 0.3
comm_range: 2.0
crossing:
  n_obstacles: 6
  size: [0.3, 0.6]
  margin: 0.6
  passage: 0.6
  clearance: 0.4
  jitter: 0.15
