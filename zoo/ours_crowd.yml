# Lever (n) of the deadlock study: zoo/ours.yml (lever (i)) on envs/scenarios/suite_hard_crowd.yaml, one
# corridor draw in eleven with 8 robots (Table II's N = 8 failures). A world keeps 8 rows, 4 of them
# absent in the 4-robot draws, so 8 x 4 rows per step as ours' 8 x 4, and 3.6M rows for about ours'
# 2M robot-steps (about 55% of the rows are robots). Table I: gbsrl evaluate RUN --n-agents 4.
name: ours_crowd
algo: gbsrl_sb3.algos.ppo.MAPPO
policy: gbsrl_sb3.nn.policies.GraphActorCriticPolicy
n_timesteps: 3600000
n_worlds: 4                   # x 8 rows: 32 rows per step, as ours' 8 x 4
seed: 0
env:
  scenario: suite_hard_crowd  # suite_hard, one corridor draw in eleven with 8 robots
  n_agents: 8                 # rows per world: the most robots an episode holds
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
  critic_graph: full
