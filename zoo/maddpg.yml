# MADDPG baseline (Lowe et al. 2017, "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive
# Environments"): decentralised deterministic actors mu(o_i), a centralised critic
# Q_i(x, a_1..a_N) over the global state and the joint action, trained from world-level replay
# (gbsrl_sb3.algos.matd3.MADDPG); no safety screen, as in the paper (screened variant:
# --set "screen={horizon_steps: 5}").
# Where it differs from the paper:
# - parameter sharing: one actor and one critic for all robots (the paper trains one pair per
#   agent); the row is ego-first, so slot 0 tells the shared critic whose Q_i it is.
# - o_i is the robot's decentralised row: its own node and those of the robots within R_c (MLP
#   actor). x is the nodes (LiDAR, state, goal) of all robots plus the presence mask, in the
#   ego's slot order; the joint action is in the same order, zeros for padding.
# - continuous actions: tanh actor plus Gaussian exploration noise (std 0.2), not Gumbel-Softmax.
# - robots that have arrived (their actions are ignored by the env) have their actions zeroed in
#   the critic input and are left out of the actor loss; timeouts bootstrap (SB3).
# - SB3-scale hyperparameters, sized for 2M agent-steps in ~15 min on 2 CPU cores: gamma 0.99
#   (paper 0.95), lr 1e-3 (1e-2), tau 0.005 (0.01), batch 128 world transitions = 512 ego rows
#   (1024), an update every 2 vector steps = 16 world transitions (every 100), buffer 500k
#   agent-steps = 125k world transitions (1e6). Networks as in the paper: 2 x 64 ReLU.
# - no policy ensembles and no approximation of the other agents' policies (the paper's options).
name: maddpg
algo: gbsrl_sb3.algos.matd3.MADDPG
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
policy_kwargs:
  actor: mlp              # MLP over the ego and its R_c neighbours: one layer of 2 * d_model = 64
  d_model: 32
  net_arch:
    pi: [64]              # + one layer of 64: the paper's 2 x 64 actor
    qf: [64, 64]          # the paper's 2 x 64 critic
