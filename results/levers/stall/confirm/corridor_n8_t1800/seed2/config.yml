name: ours
algo: gbsrl_sb3.algos.ppo.MAPPO
policy: gbsrl_sb3.nn.policies.GraphActorCriticPolicy
n_timesteps: 2000000
n_worlds: 8
seed: 2
env:
  scenario: suite_hard
  n_agents: 4
screen:
  horizon_steps: 5
  liveness: escape
  intervention_penalty: 0.05
  escape_side: open
  r_safe: 0.15
  stall_count: since_progress
  fallback_turn: nominal
hyperparams:
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  learning_rate: 0.0003
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
policy_kwargs:
  actor: attention
  critic: gat
  d_model: 64
  n_heads: 4
  gat_layers: 2
  critic_graph: full
scale_reward: true
action_noise_std: null
checkpoint_freq: 100000
device: cpu
