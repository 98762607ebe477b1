"""SB3 algorithm subclasses for multi-robot rows (one SB3 row per robot, worlds stacked world by world).

- :mod:`gbsrl_sb3.algos.active`: which robots can act (the rule every user of ``info["arrived"]`` shares).
- :mod:`gbsrl_sb3.algos.ppo`: PPO with MAPPO's active masks and value normalisation.
- :mod:`gbsrl_sb3.algos.offpolicy`: MADDPG, MATD3 and MASAC with world-level replay and
  centralised joint-action critics.
"""
