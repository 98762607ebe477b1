# The harder suite (suite_hard.yaml) with one of its three corridor draws holding 8 robots instead of
# 4: the crowd at the one-lane corridor's mouth that Table II's N = 8 fails in (results/README.md,
# "Deadlocks, fifth pass"). Every other draw is suite_hard's, 4 robots; a world keeps 8 rows, the robots
# beyond an episode's N are absent (n_agents_choices). The held-out corridor_long, swap_crowd and door
# stay out of it. zoo/ours_crowd.yml trains on it.
name: suite_hard_crowd
layout: mixture
n_agents: 8
n_max: 8
n_agents_choices: [4]
arrival_distance: 0.3
arrival_distances: [1.0, 0.8, 0.3]
evaluate_on: suite           # Table I (gbsrl evaluate RUN, no --scenario) plays the suite's own mixture
comm_range: 2.0
mixture:
  - {scenario: random, weight: 2}
  - {scenario: swap, weight: 2}
  - {scenario: corridor, weight: 2}
  - {scenario: corridor, weight: 1, n_agents_choices: [8]}
  - {scenario: sudden_stop, weight: 1}
  - {scenario: dense, weight: 2}
  - {scenario: circle, weight: 1}
