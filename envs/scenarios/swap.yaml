# Antipodal swap: robots on a circle, each goal diametrically opposite; all meet in the middle.
name: swap
layout: swap
n_agents: 4
width: 6.0
height: 6.0
t_max: 500
arrival_distance: 0.3
comm_range: 2.0
swap:
  radius: 2.2
  jitter: 0.2
  pillar: 0.0
