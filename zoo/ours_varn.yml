# zoo/ours.yml trained over a topology that changes: the suite with the robot count drawn per
# episode (envs/scenarios/suite_varn.yaml: 2-8 robots, dense and circle 8; 8 rows per world, the
# robots beyond the episode's N absent and left out of the losses), the other robots in a row
# nearest first. Everything else is zoo/ours.yml: the screen with its liveness layer and the
# intervention penalty, the attention actor, the GAT critic over every robot of the world.
# n_timesteps counts rows (absent ones included, about 28% of them): the same 32 rows per step and
# 8,192 per rollout as zoo/ours.yml.
name: ours_varn
algo: gbsrl_sb3.algos.ppo.MAPPO
policy: gbsrl_sb3.nn.policies.GraphActorCriticPolicy
n_timesteps: 2000000
n_worlds: 4                   # x 8 rows: 32 rows per step, as the 4-robot configs' 8 x 4
seed: 0
env:
  scenario: suite_varn        # the suite with N drawn per episode (2-8; dense and circle 8), nearest-first slots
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
