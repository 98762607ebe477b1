# Lever (e) of the deadlock study: zoo/ours.yml (liveness layer and intervention penalty) trained on
# envs/scenarios/suite_hard.yaml, the suite with more weight on its deadlock-prone scenarios (corridor
# x3, swap and dense x2, random 2/3). Its own mixture is another distribution than the suite's: for
# Table I evaluate it on the suite's, gbsrl evaluate RUN does (the mixture file says evaluate_on: suite).
name: ours_hard
algo: gbsrl_sb3.algos.ppo.MAPPO
policy: gbsrl_sb3.nn.policies.GraphActorCriticPolicy
n_timesteps: 2000000
n_worlds: 8
seed: 0
env:
  scenario: suite_hard        # the suite, its corridor, swap and dense drawn more often
  n_agents: 4
screen:                       # gbsrl_sb3.safety.cblf.CBLFConfig keys; the rest are its defaults
  horizon_steps: 5            # Delta T = 0.5 s (with 10 steps: more interventions and timeouts)
  liveness: escape            # a stalled robot escapes to the right (docs/screen.md, "Liveness"); none = the paper's
  intervention_penalty: 0.05  # reward lost per unit of ||u - u*||^2: the policy learns that it was overridden
scale_reward: true
checkpoint_freq: 100000
hyperparams:
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.99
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
