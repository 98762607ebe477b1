# Held out, evaluation only (benchmarks/liveness_eval.py; not in suite.yaml): the antipodal swap
# of swap.yaml with 8 robots instead of 4 and no pillar: all eight straight paths cross the centre
# at once.
name: swap_crowd
layout: swap
n_agents: 8
n_max: 8
width: 6.0
height: 6.0
t_max: 600
arrival_distance: 0.3
comm_range: 2.0
swap:
  radius: 2.4
  jitter: 0.2
  pillar: 0.0
