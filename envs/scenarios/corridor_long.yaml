# Held out, evaluation only (benchmarks/liveness_eval.py; not in suite.yaml): the corridor of
# corridor.yaml, 2.5 m long instead of 1.0. It is one lane wide (0.8 m: a stopped robot needs
# r_safe = 0.2 m from both walls), so robots that meet inside it cannot pass each other: one side
# has to turn round and leave.
name: corridor_long
layout: corridor
n_agents: 4
width: 8.0
height: 5.0
t_max: 600
arrival_distance: 0.3
comm_range: 2.0
corridor:
  gap: 0.8
  length: 2.5
  margin: 1.0
