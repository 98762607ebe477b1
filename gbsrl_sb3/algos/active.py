"""Which robots can act: the one rule shared by MAPPO's active masks, the world-level replay and
the training monitor's intervention rate.

A robot that has arrived stays in its world, and the env ignores its actions until the world's
episode ends; a reset world starts with every robot able to act. Envs without ``info["arrived"]``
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


def can_act_next(arrived: np.ndarray, dones: np.ndarray) -> np.ndarray:
    """Rows whose action at the next step will act: not arrived, or their world was just reset.

    :param arrived: ``[rows]`` arrived after this step (:func:`arrived_rows`)
    :param dones: ``[rows]`` the world's episode ended at this step
    :return: ``[rows]`` bool
    """
    return ~arrived | np.asarray(dones, dtype=bool)
