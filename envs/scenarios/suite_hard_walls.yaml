# The harder suite (suite_hard.yaml) with a small weight of walls whose gap is off the robots' way:
# its three corridor draws stay, corridor_offset.yaml (the gap's centre line drawn within +- 1.2 m of
# the world's) comes in once beside them, one draw in twelve. Lever (g) drew the offset gap as often
# as the suite's corridor and lost the one-lane corridor_long; this asks whether a little of it keeps
# that and still teaches the door. Same robots, LiDAR, reward, N and arrival distances; the held-out
# corridor_long, swap_crowd and door stay out of it. zoo/ours_hard_walls.yml trains on it.
name: suite_hard_walls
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
  - {scenario: corridor_offset, weight: 1}
  - {scenario: sudden_stop, weight: 1}
  - {scenario: dense, weight: 2}
  - {scenario: circle, weight: 1}
