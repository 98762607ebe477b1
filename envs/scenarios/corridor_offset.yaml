# The suite's corridor with its gap off the robots' way: the corridor's centre line is drawn per
# episode within +- 1.2 m of the world's, the robots' rows stay about the world's centre. A robot
# must find the gap along the wall (the held-out door's failures are lone robots that do not).
# A training component of envs/scenarios/suite_walls.yaml.
name: corridor_offset
layout: corridor
n_agents: 4
width: 8.0
height: 5.0
t_max: 600
arrival_distance: 0.3
comm_range: 2.0
corridor:
  gap: 0.8
  length: 1.0
  margin: 1.0
  offset: 1.2
