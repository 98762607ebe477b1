# Evaluation only, a diagnostic: random.yaml with three times its time limit (1200 steps instead of 400).
# Nothing in a robot's observation depends on the time limit, so a trial plays the same steps as on
# random.yaml up to step 400: where random.yaml times out, this tells a robot that is slow (it arrives
# later) from one that never arrives.
name: random_t1200
layout: random
n_agents: 4
n_max: 8
width: 6.0
height: 6.0
t_max: 1200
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
