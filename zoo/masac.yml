# MASAC baseline: SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications")
# with decentralised squashed-Gaussian actors pi(a_i | o_i) and twin centralised soft critics
# Q_k(x, a_1..a_N) over the global state and the joint action, as MASAC is used in MARL
# benchmarks: target r_i + gamma (1 - d) (min_k Q'_k(x', a'_1..a'_N) - alpha log pi(a'_i | o'_i))
# with a'_j ~ pi(. | o'_j) for every robot, actor loss alpha log pi(a~_i | o_i) - min_k Q_k(x,
# a~_i, a_-i from the buffer), automatic entropy tuning (target entropy -dim(A) per robot),
# world-level replay (gbsrl_sb3.algos.masac.MASAC); no safety screen (screened variant:
# --set "screen={horizon_steps: 5}").
# Where it differs from MASAC as usually described:
# - parameter sharing: one actor and one pair of critics for all robots (often per agent); the row
#   is ego-first, so slot 0 tells the shared critics whose Q_i it is.
# - o_i is the robot's decentralised row: its own node and those of the robots within R_c (MLP
#   actor). x is the nodes (LiDAR, state, goal) of all robots plus the presence mask, in the
#   ego's slot order; the joint action is in the same order, zeros for padding.
# - robots that have arrived (their actions are ignored by the env) have their actions zeroed in
#   the critic input, are left out of the actor and entropy losses and get no entropy bonus in
#   the target; timeouts bootstrap (SB3).
# - sized for 2M agent-steps in ~15 min on 2 CPU cores: batch 128 world transitions = 512 ego
#   rows, an update every 2 vector steps = 16 world transitions, buffer 500k agent-steps = 125k
#   world transitions; networks 2 x 64 ReLU as the MADDPG / MATD3 configs (SB3's SAC: 2 x 256).
name: masac
algo: gbsrl_sb3.algos.masac.MASAC
policy: gbsrl_sb3.algos.masac.MASACPolicy
n_timesteps: 2000000
n_worlds: 8
seed: 0
env:
  scenario: suite             # mixture of the suite; each episode draws a scenario and an arrival distance
  n_agents: 4
screen: null
checkpoint_freq: 100000
hyperparams:
  buffer_size: 500000     # agent-steps (rows), as SB3 counts them
  learning_starts: 10000  # agent-steps of uniform random actions
  batch_size: 128         # world transitions per gradient step (x 4 robots = 512 ego rows)
  train_freq: 2           # vector-env steps (2 x 32 agent-steps) between updates
  gradient_steps: 1
  learning_rate: 3.0e-4
  gamma: 0.99
  tau: 0.005
  ent_coef: auto
policy_kwargs:
  actor: mlp              # MLP over the ego and its R_c neighbours: one layer of 2 * d_model = 64
  d_model: 32
  n_critics: 2
  net_arch:
    pi: [64]
    qf: [64, 64]
