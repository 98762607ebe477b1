"""Which robots can act: the one rule shared by MAPPO's active masks, the world-level replay and
the training monitor's intervention rate.

A robot that has arrived stays in its world, and the env ignores its actions until the world's
episode ends; a reset world starts with every robot able to act, but for the robots absent from
its new episode (``n_agents_choices``, ``info["absent"]``, which the reset infos carry). The
first step after the vector env's own ``reset()`` (once per ``learn()``) counts every row as one
that can act: SB3's wrappers do not hand the reset infos on. Envs without ``info["arrived"]``
have every robot active.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def arrived_rows(infos: Sequence[dict]) -> np.ndarray:
    """``info["arrived"]`` of every row after a step (False where the env does not report it).

    :param infos: the step's infos, one per row
    :return: ``[rows]`` bool
    """
    return np.fromiter((bool(info.get("arrived", False)) for info in infos), dtype=bool, count=len(infos))


def absent_rows(infos: Sequence[dict]) -> np.ndarray:
    """``info["absent"]`` of every row: a robot that is not part of the (next) episode, with
    ``n_agents_choices`` (False where the env does not report it).

    :param infos: the step's infos, one per row (at a reset: the new episode's flags)
    :return: ``[rows]`` bool
    """
    return np.fromiter((bool(info.get("absent", False)) for info in infos), dtype=bool, count=len(infos))


def can_act_next(arrived: np.ndarray, dones: np.ndarray, absent: np.ndarray | None = None) -> np.ndarray:
    """Rows whose action at the next step will act: not arrived, or their world was just reset,
    and not absent from the next step's episode.

    :param arrived: ``[rows]`` arrived after this step (:func:`arrived_rows`)
    :param dones: ``[rows]`` the world's episode ended at this step
    :param absent: ``[rows]`` absent from the episode of the next step (:func:`absent_rows`); None: nobody
    :return: ``[rows]`` bool
    """
    can = ~arrived | np.asarray(dones, dtype=bool)
    return can if absent is None else can & ~absent
