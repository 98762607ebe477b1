# A wall across the world with one narrow corridor; robots cross from both sides.
name: corridor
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
