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

from typing import Any

import numpy as np

from gbsrl_sb3.infos import info_flags


def absent_after_reset(venv: Any) -> np.ndarray | None:
    """``info["absent"]`` of every row after the last ``reset()`` of a VecEnv, from the first env
    down its wrapper chain (``.venv``) whose ``reset_infos`` report it; None when none does.

    :param venv: an SB3 VecEnv, wrapped or not
    """
    env = venv
    while env is not None:
        infos = getattr(env, "reset_infos", None)
        if infos and any("absent" in info for info in infos):
            return info_flags(infos, "absent")
        env = getattr(env, "venv", None)
    return None


def can_act_next(arrived: np.ndarray, dones: np.ndarray, absent: np.ndarray | None = None) -> np.ndarray:
    """Rows whose action at the next step will act: not arrived, or their world was just reset,
    and not absent from the next step's episode.

    :param arrived: ``[rows]`` arrived after this step (:func:`gbsrl_sb3.infos.info_flags` ``"arrived"``)
    :param dones: ``[rows]`` the world's episode ended at this step
    :param absent: ``[rows]`` absent from the episode of the next step (``"absent"``); None: nobody
    :return: ``[rows]`` bool
    """
    can = ~arrived | np.asarray(dones, dtype=bool)
    return can if absent is None else can & ~absent
