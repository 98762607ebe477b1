# The scenario suite as one training distribution: every episode of every world draws one of
# these scenarios (by weight) and one of the three arrival distances of Table I. The robots,
# LiDAR, reward, n_agents and n_max below apply to every component.
name: suite
layout: mixture
n_agents: 4
n_max: 8
arrival_distance: 0.3
arrival_distances: [1.0, 0.8, 0.3]
comm_range: 2.0
mixture:
  - {scenario: random, weight: 3}
  - {scenario: swap, weight: 1}
  - {scenario: corridor, weight: 1}
  - {scenario: sudden_stop, weight: 1}
  - {scenario: dense, weight: 1}
  - {scenario: circle, weight: 1}
