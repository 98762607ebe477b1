"""The shared-parameter vector env: PettingZoo worlds -> one SB3 row per robot.

Two engines give the same rows (row ``k * N + i`` is robot i of world k, world k seeded
``seed + k``, automatic resets with ``info["terminal_observation"]``):

- ``batched``: an env that offers ``vector_env(n_worlds)`` (coop_nav_v0 does, see
  :class:`envs.vector.CoopNavVectorEnv`) steps all its worlds as one batch of array
  operations. The default whenever the env offers it.
- ``supersuit``: any PettingZoo ParallelEnv, through SuperSuit's ``pettingzoo_env_to_vec_env_v1``
  (a world's N robots become N rows) and ``concat_vec_envs_v1`` (worlds one after the other).

Both are adapted to SB3 by :class:`SeededSB3VecEnv`. Two of SuperSuit's traps are handled
here (see ``docs/pitfalls.md``): SB3's ``seed()`` reaches ``ConcatVecEnv``, which has none, so
:class:`SeededSB3VecEnv` keeps the seed for the next reset (and answers SB3's
``get_attr`` for the attributes every world shares, see :data:`WORLD_ATTRS`); and timeouts are marked by the
env itself (``info["TimeLimit.truncated"]``), which SuperSuit passes through, so PPO
bootstraps on them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import supersuit as ss
from pettingzoo import ParallelEnv
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

WORLD_ATTRS = ("render_mode", "layout", "robot", "lidar", "dt", "config")
"""Attributes that every world of a stack shares, answered by ``get_attr`` from the first world:
``render_mode`` (SB3's VecEnvWrapper asks for it) and the specs the screen reads
(:func:`gbsrl_sb3.safety.adapter.env_specs`)."""


class SeededSB3VecEnv(SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper with a working ``seed``: world k of the stack is reset with
    ``seed + k`` at the next :meth:`reset`, so ``PPO(..., seed=s)`` is reproducible.

    :param venv: SuperSuit's ``ConcatVecEnv`` or a batched vector env (same interface)
    :param world: one world of the stack (a ParallelEnv), for :data:`WORLD_ATTRS`
    """

    def __init__(self, venv: Any, world: ParallelEnv | None = None) -> None:
        super().__init__(venv)
        self.world = world
        self._next_seed: int | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._next_seed = seed
        return [None if seed is None else seed + k for k in range(self.num_envs)]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        # SuperSuit's ConcatVecEnv has no get_attr; the attributes all worlds share come from one of them
        if attr_name == "render_mode":
            return [self.render_mode] * len(self._get_indices(indices))
        if attr_name in WORLD_ATTRS and self.world is not None:
            return [getattr(self.world.unwrapped, attr_name)] * len(self._get_indices(indices))
        return super().get_attr(attr_name, indices)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        observations, rewards, terminations, truncations, infos = self.venv.step_wait()
        return observations, rewards, np.logical_or(terminations, truncations), infos

    def reset(self, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        if seed is not None:
            self._next_seed = seed
        observations, self.reset_infos = self.venv.reset(seed=self._next_seed, options=options)
        self._next_seed = None
        return observations


ENGINES = ("auto", "batched", "supersuit")
"""Values of ``make_vec_env(engine=...)``: ``auto`` is ``batched`` when the env offers it (and
does not render), else ``supersuit``."""


def make_vec_env(env_fn: Callable[[], ParallelEnv], n_worlds: int = 1, seed: int | None = None,
                 engine: str = "auto") -> SeededSB3VecEnv:
    """Stack ``n_worlds`` copies of a ParallelEnv as one SB3 VecEnv with a row per robot.

    Rows are ordered world by world, robot by robot: row ``k * N + i`` is robot i of world k.

    :param env_fn: builds one world, e.g. ``lambda: coop_nav_v0.parallel_env(n_agents=4)``
    :param n_worlds: number of worlds stepped in this process
    :param seed: seed for the first reset (world k gets ``seed + k``); None = a fresh random seed
    :param engine: one of :data:`ENGINES` (see the module docstring); both give the same numbers
    :return: an SB3 VecEnv of ``n_worlds * N`` rows
    """
    if not isinstance(n_worlds, int) or n_worlds < 1:
        raise ValueError(f"n_worlds: must be an integer >= 1, got {n_worlds!r}")
    if engine not in ENGINES:
        raise ValueError(f"engine: {engine!r} is not one of {ENGINES}")
    par_env = env_fn()
    if not isinstance(par_env, ParallelEnv):
        raise TypeError(f"env_fn must build a pettingzoo ParallelEnv, got {type(par_env).__name__}")
    batchable = callable(getattr(par_env, "vector_env", None)) and par_env.render_mode is None
    if engine == "batched" and not batchable:
        raise ValueError(f"engine='batched': {type(par_env).__name__} offers no vector_env(n_worlds) or renders "
                         f"(render_mode={par_env.render_mode!r}); use engine='supersuit'")
    if engine == "supersuit" or not batchable:
        markov = ss.pettingzoo_env_to_vec_env_v1(par_env)
        inner = ss.concat_vec_envs_v1(markov, n_worlds, num_cpus=0, base_class="gymnasium")
    else:
        inner = par_env.vector_env(n_worlds)
    venv = SeededSB3VecEnv(inner, par_env)
    # SuperSuit clones the first world, random state included: unseeded copies would replay
    # each other's episodes, so an unseeded stack draws a fresh seed for its first reset
    venv.seed(int(np.random.SeedSequence().entropy % 2**31) if seed is None else seed)
    return venv
