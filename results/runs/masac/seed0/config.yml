name: masac
algo: gbsrl_sb3.algos.masac.MASAC
policy: gbsrl_sb3.algos.masac.MASACPolicy
n_timesteps: 2000000
n_worlds: 8
seed: 0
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
  learning_rate: 0.0003
  gamma: 0.99
  tau: 0.005
  ent_coef: auto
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
action_noise_std: null
checkpoint_freq: 100000
device: cpu
