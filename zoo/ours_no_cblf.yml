# Ablation "w/o CBLF screening": the method without the safety screen.
# Everything else is zoo/ours.yml's: trained on envs/scenarios/suite_hard.yaml with gamma 0.995 (0.4); Table I
# evaluates on the suite: gbsrl evaluate RUN does (the mixture file says evaluate_on: suite).
name: ours_no_cblf
algo: gbsrl_sb3.algos.ppo.MAPPO
policy: gbsrl_sb3.nn.policies.GraphActorCriticPolicy
n_timesteps: 2000000
n_worlds: 8
seed: 0
env:
  scenario: suite_hard        # the suite, its corridor x3, swap and dense x2 (0.4; suite before)
  n_agents: 4
screen: null                  # ablation: no CBLF screen
scale_reward: true
checkpoint_freq: 100000
hyperparams:
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.995               # about 200 steps of horizon (0.4; 0.99 before)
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
