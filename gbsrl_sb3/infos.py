"""The per-row flags a step reports in its infos (one dict per row, as SB3's VecEnv hands them on):
``arrived`` and ``absent`` from the envs, ``cblf_intervened`` and ``cblf_unverified`` from the screen.
A leaf that the screen, the algorithms and the training monitor all read them through."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def info_flags(infos: Sequence[dict], key: str) -> np.ndarray:
    """``bool(info[key])`` of every row, False where a row does not report ``key``.

    :param infos: one dict per row
    :param key: the flag, e.g. ``"arrived"``
    :return: ``[rows]`` bool
    """
    return np.fromiter((bool(info.get(key, False)) for info in infos), dtype=bool, count=len(infos))


__all__ = ["info_flags"]
