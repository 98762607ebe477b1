# MATD3 baseline (Ackermann et al. 2019, "Reducing Overestimation Bias in Multi-Agent Domains
# Using Double Centralized Critics"): MADDPG with twin centralised critics Q_k(x, a_1..a_N), the
# minimum of the twin targets, delayed actor updates (every 2 critic updates) and target policy
# smoothing (noise 0.2 clipped at 0.5 on every robot's target action), trained from world-level
# replay (gbsrl_sb3.algos.matd3.MATD3); no safety screen, as in the paper (screened variant:
# --set "screen={horizon_steps: 5}").
# Where it differs from the paper:
# - parameter sharing: one actor and one pair of critics for all robots (the paper trains them per
#   agent); the row is ego-first, so slot 0 tells the shared critics whose Q_i it is.
# - o_i is the robot's decentralised row: its own node and those of the robots within R_c (MLP
#   actor). x is the nodes (LiDAR, state, goal) of all robots plus the presence mask, in the
#   ego's slot order; the joint action is in the same order, zeros for padding.
# - continuous actions: tanh actor plus Gaussian exploration noise (std 0.2).
# - robots that have arrived (their actions are ignored by the env) have their actions zeroed in
#   the critic input and are left out of the actor loss; timeouts bootstrap (SB3).
# - SB3-scale hyperparameters, sized for 2M agent-steps in ~15 min on 2 CPU cores, the same as
#   zoo/maddpg.yml (not MADDPG's published ones): gamma 0.99, lr 1e-3, tau 0.005, batch 128 world
#   transitions = 512 ego rows, an update every 2 vector steps = 16 world transitions, buffer 500k
#   agent-steps = 125k world transitions. Networks 2 x 64 ReLU, as MADDPG's.
name: matd3
algo: gbsrl_sb3.algos.matd3.MATD3
policy: gbsrl_sb3.algos.matd3.MATD3Policy
n_timesteps: 2000000
n_worlds: 8
seed: 0
env:
  scenario: suite             # mixture of the suite; each episode draws a scenario and an arrival distance
  n_agents: 4
screen: null
action_noise_std: 0.2
checkpoint_freq: 100000
hyperparams:
  buffer_size: 500000     # agent-steps (rows), as SB3 counts them
  learning_starts: 10000  # agent-steps of uniform random actions
  batch_size: 128         # world transitions per gradient step (x 4 robots = 512 ego rows)
  train_freq: 2           # vector-env steps (2 x 32 agent-steps) between updates
  gradient_steps: 1
  learning_rate: 1.0e-3
  gamma: 0.99
  tau: 0.005
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
policy_kwargs:
  actor: mlp              # MLP over the ego and its R_c neighbours: one layer of 2 * d_model = 64
  d_model: 32
  n_critics: 2
  net_arch:
    pi: [64]              # + one layer of 64: a 2 x 64 actor
    qf: [64, 64]          # 2 x 64 critics
