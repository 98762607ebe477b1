# MATD3 baseline: SB3 TD3 with parameter sharing (one row per robot, one shared actor and twin
# critics), no safety screen. How it differs from the original MATD3: SB3's replay buffer samples
# rows independently and its ContinuousCritic sees the row's observation and only the row's own
# action, never the joint action. The row holds every present robot's node (a centralised view
# of the state) but not the others' actions, so the critic is "centralised state, own action".
name: matd3
algo: stable_baselines3.TD3
policy: MlpPolicy
n_timesteps: 2000000
n_worlds: 8
seed: 0
env:
  scenario: random
  n_agents: 4
screen: null
action_noise_std: 0.2
checkpoint_freq: 100000
hyperparams:
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  train_freq: 4
  gradient_steps: 4
  learning_rate: 1.0e-3
  gamma: 0.99
  tau: 0.005
  policy_delay: 2
policy_kwargs:
  net_arch: [256, 256]
