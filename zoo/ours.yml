# The paper's method: PPO with parameter sharing, attention actor (sec. IV-C), GAT centralised
# critic (sec. IV-D) and the LiDAR CBLF screen (sec. IV-B) between the policy and the env.
# PPO stores the policy's nominal action u_t; the env executes the screened u_t*. Two changes to the
# paper's screen (0.3, docs/deviations.md): its liveness layer (a robot stalled in a jam escapes to
# the right) and a reward penalty on every intervention; zoo/ours_paper.yml is the paper's screen.
# MAPPO's active masks: robots that have arrived (their actions are ignored) are left out of the
# losses. The critic attends over every robot of the world (critic_graph: full), with the R_c
# topology as an edge feature; critic_graph: comm is eq. (11) as printed (R_c edges only).
# Trained on envs/scenarios/suite_hard.yaml (0.4): every episode of every world draws random, swap,
# corridor, sudden_stop, dense or circle (4 robots each), the corridor three times and swap and dense
# twice as often as in the suite, and one of the arrival distances 1.0 / 0.8 / 0.3 m; gamma 0.995
# (0.99 before). Both are the deadlock study's lever (i), zoo/ours_hard_g995.yml. Table I evaluates
# on the suite's own mixture: gbsrl evaluate RUN does (the mixture file says evaluate_on: suite).
# --set env.scenario=random trains on the random layout alone (0.2).
name: ours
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
