# Lever (m) of the deadlock study: zoo/ours.yml (lever (i): liveness layer, intervention penalty, the
# harder mixture, gamma 0.995) trained with the open escape side (escape_side: open), the side ours is
# best deployed with. Lever (f) trained with it at gamma 0.99 and was worse than deploying it on a policy
# trained without it; this asks the same at the longer horizon.
# Table I: evaluate it on the suite's mixture, gbsrl evaluate RUN does (the mixture file says evaluate_on: suite).
name: ours_open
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
  liveness: escape            # a stalled robot escapes to the right (docs/screen.md, "Liveness"); none = the paper's
  escape_side: open           # toward the clearly more open half of its scan at the stall, else right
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
