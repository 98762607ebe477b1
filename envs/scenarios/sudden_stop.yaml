# A column of robots; the leaders' goals lie in the trailing robots' path (paper Fig. 3).
name: sudden_stop
layout: sudden_stop
n_agents: 4
width: 10.0
height: 4.0
t_max: 500
arrival_distance: 0.3
comm_range: 2.0
sudden_stop:
  spacing: 0.7
  lateral: 0.5
  margin: 0.8
