# Held out, evaluation only (benchmarks/liveness_eval.py; not in suite.yaml): two rooms joined by
# a door, a 0.7 m gap in a 0.2 m thick wall; four robots, two on each side, cross to the other
# room, so both flows meet in the doorway.
name: door
layout: corridor
n_agents: 4
width: 8.0
height: 5.0
t_max: 600
arrival_distance: 0.3
comm_range: 2.0
corridor:
  gap: 0.7
  length: 0.2
  margin: 1.0
