"""Which robots can act: the one rule shared by MAPPO's active masks, the world-level replay and
the training monitor's intervention rate.

A robot that has arrived stays in its world, and the env ignores its actions until the world's
episode ends; a reset world starts with every robot able to act, but for the robots absent from
its new episode (``n_agents_choices``, ``info["absent"]``, which the reset infos carry). SB3's
wrappers do not hand the reset infos on: after the vector env's own ``reset()`` they are read
from the innermost env of the wrapper chain that keeps them (:func:`absent_after_reset`). Envs without ``info["arrived"]``
have every robot active.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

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


def absent_after_reset(venv: Any) -> np.ndarray | None:
    """``info["absent"]`` of every row after the last ``reset()`` of a VecEnv, from the first env
    down its wrapper chain (``.venv``) whose ``reset_infos`` report it; None when none does.

    :param venv: an SB3 VecEnv, wrapped or not
    """
    env = venv
    while env is not None:
        infos = getattr(env, "reset_infos", None)
        if infos and any("absent" in info for info in infos):
            return absent_rows(infos)
        env = getattr(env, "venv", None)
    return None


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
