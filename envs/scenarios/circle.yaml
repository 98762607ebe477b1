# Antipodal circle swap in the style of ir-sim's `circle` distribution: 8 robots evenly spaced on
# a circle, each goal diametrically opposite, around a pillar in the centre: all 8 paths meet there.
name: circle
layout: swap
n_agents: 8
n_max: 8
width: 7.0
height: 7.0
t_max: 600
arrival_distance: 0.3
comm_range: 2.0
swap:
  radius: 2.8
  jitter: 0.3
  pillar: 0.3
