# The scenario suite with more weight on its deadlock-prone scenarios (issue 27's lever "more weight
# on the hard scenarios in the mixture"): the one-lane corridor three times as often as in suite.yaml,
# swap and dense twice, random a third less. Same robots, LiDAR, reward, N and arrival distances; the
# held-out corridor_long, swap_crowd and door stay out of it. zoo/ours_hard.yml trains on it.
name: suite_hard
layout: mixture
n_agents: 4
n_max: 8
arrival_distance: 0.3
arrival_distances: [1.0, 0.8, 0.3]
evaluate_on: suite           # Table I (gbsrl evaluate RUN, no --scenario) plays the suite's own mixture
comm_range: 2.0
mixture:
  - {scenario: random, weight: 2}
  - {scenario: swap, weight: 2}
  - {scenario: corridor, weight: 3}
  - {scenario: sudden_stop, weight: 1}
  - {scenario: dense, weight: 2}
  - {scenario: circle, weight: 1}
