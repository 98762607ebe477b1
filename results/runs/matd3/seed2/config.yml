name: matd3
algo: gbsrl_sb3.algos.matd3.MATD3
policy: gbsrl_sb3.algos.matd3.MATD3Policy
n_timesteps: 2000000
n_worlds: 8
seed: 2
env:
  scenario: suite
  n_agents: 4
screen: null
hyperparams:
  buffer_size: 500000
  learning_starts: 10000
  batch_size: 128
  train_freq: 2
  gradient_steps: 1
  learning_rate: 0.001
  gamma: 0.99
  tau: 0.005
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
policy_kwargs:
  actor: mlp
  d_model: 32
  n_critics: 2
  net_arch:
    pi:
    - 64
    qf:
    - 64
    - 64
scale_reward: false
action_noise_std: 0.2
checkpoint_freq: 100000
device: cpu
