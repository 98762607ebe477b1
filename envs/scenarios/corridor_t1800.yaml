# Evaluation only, a diagnostic: corridor.yaml with three times its time limit (1800 steps instead of 600).
# Nothing in a robot's observation depends on the time limit, so a trial plays the same steps as on
# corridor.yaml up to step 600: where corridor.yaml times out, this tells a robot that is slow (it arrives
# later) from one that never arrives.
name: corridor_t1800
layout: corridor
n_agents: 4
width: 8.0
height: 5.0
t_max: 1800
arrival_distance: 0.3
comm_range: 2.0
corridor:
  gap: 0.8
  length: 1.0
  margin: 1.0
