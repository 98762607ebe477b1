"""gbsrl-sb3: safe multi-robot RL with Stable-Baselines3 (attention actor, GAT critic, CBLF screen).

The package is layered; a module imports only from its own layer or the ones above it here:

1. ``layout``, ``spec``, ``dataclass_io``, ``atomic``: contracts (numpy / PyYAML only; the envs
   may import these).
2. ``store/``: what a run leaves on disk (the run-dir format, trial records, config differences,
   provenance); neither SB3 nor torch.
3. ``nn/`` (torch policies), ``safety/`` (the screen: CBLF maths and wrappers), ``vec_env``
   (PettingZoo -> SuperSuit -> SB3 rows).
4. ``algos/``: SB3 algorithm subclasses for multi-robot rows, one per module (MAPPO with active
   masks and value normalisation; MADDPG / MATD3 / MASAC with world-level replay).
5. ``run/``: configs, builders, training, evaluation, sweeps, tuning.
6. ``report/``: tables and plots from run dirs.
7. ``cli``: the ``gbsrl`` command.

``docs/design.md`` in the repository draws the whole map.
"""

__version__ = "0.3.0"
