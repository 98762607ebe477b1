"""gbsrl-sb3: safe multi-robot RL with Stable-Baselines3 (attention actor, GAT critic, CBLF screen).

The package is layered; a module imports only from its own layer or the ones above it here:

1. ``layout``, ``dataclass_io``: contracts (numpy / PyYAML only; the envs may import these).
2. ``nn/`` (torch policies), ``safety/`` (the screen: CBLF maths and wrappers), ``vec_env``
   (PettingZoo -> SuperSuit -> SB3 rows).
3. ``algos/``: SB3 algorithm subclasses for multi-robot rows (MAPPO's active masks and value
   normalisation; MADDPG / MATD3 / MASAC with world-level replay and joint-action critics).
4. ``run/``: configs, run dirs, builders, training, evaluation.
5. ``report/``: tables and plots from run dirs.
6. ``cli``: the ``gbsrl`` command.

``docs/design.md`` in the repository draws the whole map.
"""

from gbsrl_sb3 import _moved

__version__ = "0.2.0"

_moved.install()
