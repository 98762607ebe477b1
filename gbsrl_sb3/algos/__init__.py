"""SB3 algorithm subclasses for multi-robot rows (one SB3 row per robot, worlds stacked world by world).

One algorithm per module, as in SB3:

- :mod:`gbsrl_sb3.algos.ppo`: MAPPO, PPO with active masks and value normalisation.
- :mod:`gbsrl_sb3.algos.matd3`: MATD3 and MADDPG (MATD3 with its tricks off, as SB3's DDPG is TD3's).
- :mod:`gbsrl_sb3.algos.masac`: MASAC.
- :mod:`gbsrl_sb3.algos.offpolicy`: what the three off-policy algorithms and their policies share
  (the ego batch, centralised joint-action critics, arrivals).

Their buffers and the rule they share:

- :mod:`gbsrl_sb3.algos.rollout`: MAPPO's rollout buffer with the active mask.
- :mod:`gbsrl_sb3.algos.replay`: world-level replay for the off-policy algorithms.
- :mod:`gbsrl_sb3.algos.active`: which robots can act (the rule every user of ``info["arrived"]`` shares).
"""
