# Lever (q) of the deadlock study: zoo/ours.yml trained with the screen's safety radius r_safe 0.15 m
# instead of its default 0.2 (lever (p): the shipped ours deployed with 0.15 and the open side, no
# retraining). The footprint's checks, hence the collision guarantee, do not depend on r_safe; it is
# the margin the horizon disk and the stop keep (docs/screen.md, "The safety radius"). Deploy it with
# the open side (--screen-set escape_side=open), as ours is deployed.
# Table I: evaluate it on the suite's mixture, gbsrl evaluate RUN does (the mixture file says evaluate_on: suite).
name: ours_r015
algo: gbsrl_sb3.algos.ppo.MAPPO
policy: gbsrl_sb3.nn.policies.GraphActorCriticPolicy
n_timesteps: 2000000
n_worlds: 8
seed: 0
env:
  scenario: suite_hard        # the suite, its corridor x3, swap and dense x2 (0.4; suite before)
  n_agents: 4
screen:                       # gbsrl_sb3.safety.cblf.CBLFConfig keys; the rest are its defaults
  horizon_steps: 5            # Delta T = 0.5 s (with 10 steps: more interventions and timeouts)
  r_safe: 0.15                # the safety disk's radius, metres (CBLFConfig's default: 0.2)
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
