# Held out, evaluation only, a diagnostic: door.yaml with three times its time limit (1800 steps
# instead of 600). Nothing in a robot's observation depends on the time limit, so a trial plays the
# same steps as on door.yaml up to step 600: where door.yaml times out, this tells a robot that is
# slow (it arrives later) from one that never arrives.
name: door_t1800
layout: corridor
n_agents: 4
width: 8.0
height: 5.0
t_max: 1800
arrival_distance: 0.3
comm_range: 2.0
corridor:
  gap: 0.7
  length: 0.2
  margin: 1.0
