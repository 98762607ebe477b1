# The scenario suite with a robot count drawn per episode: every episode of every world draws a
# scenario (by weight), its number of robots N and an arrival distance. random, swap, corridor
# and sudden_stop hold 2 to 8 robots, dense and circle 8 (their own size); a world keeps 8 rows,
# the robots beyond the episode's N are absent (envs.scenario.ScenarioConfig.n_agents_choices).
# The other robots fill a row's slots nearest first (slot_order: distance), as the rows of
# max_neighbours do, so that no slot stands for a fixed robot and a policy trained here reads the
# rows of the K = 7 nearest robots unchanged at any N.
name: suite_varn
layout: mixture
n_agents: 8
n_max: 8
n_agents_choices: [2, 3, 4, 5, 6, 7, 8]
slot_order: distance
arrival_distance: 0.3
arrival_distances: [1.0, 0.8, 0.3]
comm_range: 2.0
mixture:
  - {scenario: random, weight: 3}
  - {scenario: swap, weight: 1}
  - {scenario: corridor, weight: 1}
  - {scenario: sudden_stop, weight: 1}
  - {scenario: dense, weight: 1, n_agents_choices: [8]}
  - {scenario: circle, weight: 1, n_agents_choices: [8]}
