# Evaluation only, a diagnostic: dense.yaml with three times its time limit (1800 steps instead of 600).
# Nothing in a robot's observation depends on the time limit, so a trial plays the same steps as on
# dense.yaml up to step 600: where dense.yaml times out, this tells a robot that is slow (it arrives
# later) from one that never arrives.
name: dense_t1800
layout: crossing
n_agents: 8
n_max: 8
width: 7.0
height: 7.0
t_max: 1800
arrival_distance: 0.3
comm_range: 2.0
crossing:
  n_obstacles: 6
  size: [0.3, 0.6]
  margin: 0.6
  passage: 0.6
  clearance: 0.4
  jitter: 0.15
