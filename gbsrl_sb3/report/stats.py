"""Estimates over seeds with rliable: means, interquartile means and probabilities of improvement,
each with its 95% stratified-bootstrap interval. Pure numpy functions; the tables
(:mod:`gbsrl_sb3.report.tables`) and the learning curves (:mod:`gbsrl_sb3.report.plots`) use them.

How they are read (see docs/evaluation.md, "Statistics"): the score of a seed (run) in a cell
(N, arrival distance) is its figure in ``eval.csv``. A cell's value is the mean over the seeds
that have the cell; its interval is rliable's 95% stratified-bootstrap interval (percentile
method, ``reps`` resamples) of that mean: every cell of a config is one *task* of the
[runs x tasks] score matrix, and the stratified bootstrap resamples the seeds within each task,
so a cell's interval is over its seeds alone (cells are never pooled). The IQM is rliable's
interquartile mean per task (25% trimmed mean over seeds; with fewer than 4 seeds it trims
nothing and equals the mean). The probability of improvement of X over Y in a cell is rliable's:
the chance that a seed of X has a higher score than a seed of Y, ties counting half (0.5 for
identical configs), its interval from resampling both configs' seeds independently. With fewer
than two seeds (on either side) there is no interval: ``nan``. The bootstrap is seeded
(:data:`BOOTSTRAP_SEED`), so the same scores give the same intervals; NumPy's global generator
is left as it was. rliable is imported only when a bootstrap runs.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

BOOTSTRAP_REPS = 2000
"""Bootstrap resamples per interval (the default everywhere)."""
BOOTSTRAP_SEED = 0
"""Seed of NumPy's global generator for each bootstrap (restored afterwards): reproducible intervals."""
CONFIDENCE = 0.95
"""Coverage of the intervals."""

Cell = tuple[Any, ...]
"""The key of a cell, e.g. (N, arrival distance)."""


@dataclass(frozen=True)
class Estimate:
    """A cell's figure over seeds: the mean and IQM with their 95% intervals (nan with < 2 seeds)."""

    n_seeds: int
    """seeds with a figure in this cell (finite value)"""
    mean: float
    """mean over those seeds (nan with none)"""
    lo: float = math.nan
    """lower end of the mean's interval"""
    hi: float = math.nan
    """upper end of the mean's interval"""
    iqm: float = math.nan
    """interquartile mean over the seeds"""
    iqm_lo: float = math.nan
    """lower end of the IQM's interval"""
    iqm_hi: float = math.nan
    """upper end of the IQM's interval"""


MISSING = Estimate(0, math.nan)
"""The estimate of a cell that no seed has."""


def seeds_label(n: int) -> str:
    """How many seeds an estimate is over, as text.

    :param n: the number of seeds
    :return: ``"1 seed"``, ``"3 seeds"``
    """
    return f"{n} seed{'s' if n != 1 else ''}"


def check_reps(reps: Any) -> int:
    """The number of bootstrap resamples, checked.

    :param reps: resamples per interval
    :return: ``reps``
    :raises ValueError: unless an integer >= 1
    """
    if isinstance(reps, bool) or not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps: must be an integer >= 1 (bootstrap resamples per interval), got {reps!r}")
    return int(reps)


@contextlib.contextmanager
def _seeded_global_rng(seed: int) -> Iterator[None]:
    """Seed NumPy's global generator for the block and restore its state afterwards.

    rliable 1.2 draws its resampling indices with ``np.random.choice`` (the global generator; its
    ``random_state`` argument does not reach them), so this is what makes its intervals reproducible.

    :param seed: the seed of the block
    """
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def interval_estimates(
    arrays: Sequence[np.ndarray], func: Callable[..., np.ndarray], reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point estimates and 95% stratified-bootstrap intervals of ``func`` with rliable.

    Calls :func:`rliable.library.get_interval_estimates` (percentile method) on the score
    matrices; each ``[runs x tasks]`` array is resampled independently, over its runs within
    each task.

    :param arrays: score matrices ``[R_k, T_k]`` (e.g. seeds x cells); each needs ``R_k >= 2``
    :param func: ``func(*arrays) -> [K]`` the statistics
    :param reps: bootstrap resamples
    :param seed: seed of the resampling
    :return: ``(point [K], lo [K], hi [K])``
    """
    from rliable import library

    reps = check_reps(reps)
    with _seeded_global_rng(seed):
        points, intervals = library.get_interval_estimates(
            {"scores": [np.asarray(a, dtype=np.float64) for a in arrays]}, func, method="percentile", reps=reps,
            confidence_interval_size=CONFIDENCE)
    interval = np.asarray(intervals["scores"], dtype=np.float64).reshape(2, -1)
    return np.asarray(points["scores"], dtype=np.float64).ravel(), interval[0], interval[1]


def mean_per_task(scores: np.ndarray) -> np.ndarray:
    """The mean over runs of every task (column) of a ``[runs x tasks]`` matrix.

    :param scores: ``[R, T]``
    :return: ``[T]``
    """
    return scores.mean(axis=0)


def iqm_per_task(scores: np.ndarray) -> np.ndarray:
    """The interquartile mean of every task (column) of a ``[runs x tasks]`` matrix.

    rliable's :func:`rliable.metrics.aggregate_iqm` is ``scipy.stats.trim_mean(scores, 0.25)``
    over all entries; this is the same 25% trimmed mean (``int(0.25 * runs)`` runs cut at each
    end) per task, with one sort for all tasks instead of scipy's call per task.

    :param scores: ``[R, T]``
    :return: ``[T]``
    """
    n = scores.shape[0]
    cut = int(0.25 * n)
    return np.sort(scores, axis=0)[cut:n - cut].mean(axis=0)


def mean_and_iqm(*arrays: np.ndarray) -> np.ndarray:
    """Per task (column) of each ``[runs x tasks]`` array: the means, then the IQMs (:func:`iqm_per_task`).

    :param arrays: score matrices ``[R_k, T_k]``
    :return: ``[mean of the T_0 tasks, IQM of the T_0 tasks, mean of the T_1 tasks, ...]``
    """
    return np.concatenate([np.concatenate([mean_per_task(a), iqm_per_task(a)]) for a in arrays])


def probability_of_improvement(*arrays: np.ndarray) -> np.ndarray:
    """Per task, the probability of improvement of X over Y for pairs ``x, y`` of arrays.

    The same number as :func:`rliable.metrics.probability_of_improvement` on one task (the
    Mann-Whitney U of ``x`` over ``y`` divided by ``n_x n_y``: ``P(X > Y) + P(X = Y) / 2``,
    0.5 when ``x`` and ``y`` are equal), vectorised over tasks so that a bootstrap stays fast.

    :param arrays: ``x_0 [R_x, T_0], y_0 [R_y, T_0], x_1, y_1, ...``
    :return: ``[K]`` with ``K = T_0 + T_1 + ...``
    """
    out = []
    for x, y in zip(arrays[::2], arrays[1::2]):
        greater = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
        ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
        out.append(greater + 0.5 * ties)
    return np.concatenate(out)


def _by_count(samples: Mapping[Hashable, Sequence[float]]) -> dict[int, list[Hashable]]:
    """The cells with two or more values, grouped by their number of values (first appearance first).

    :param samples: the values per cell
    :return: cell keys by number of values
    """
    groups: dict[int, list[Hashable]] = {}
    for key, values in samples.items():
        if len(values) >= 2:
            groups.setdefault(len(values), []).append(key)
    return groups


def seed_estimates(samples: Mapping[Hashable, Sequence[float]], reps: int = BOOTSTRAP_REPS,
                   seed: int = BOOTSTRAP_SEED) -> dict[Hashable, Estimate]:
    """Mean and IQM over seeds with 95% intervals, for every cell of one config.

    Every cell is one task; cells with the same number of (finite) seeds form one
    ``[seeds x cells]`` matrix, and all matrices go to one rliable bootstrap. Non-finite values
    (``avg_steps`` of a seed without a success) are left out of their cell.

    :param samples: the seeds' values per cell
    :param reps: bootstrap resamples
    :param seed: seed of the resampling
    :return: the estimate per cell, in the order of ``samples``
    """
    finite = {key: [float(v) for v in values if math.isfinite(v)] for key, values in samples.items()}
    out: dict[Hashable, Estimate] = {}
    for key, values in finite.items():
        if len(values) == 1:
            out[key] = Estimate(1, values[0], iqm=values[0])
        elif not values:
            out[key] = MISSING
    groups = list(_by_count(finite).items())
    if groups:
        arrays = [np.array([finite[key] for key in keys]).T for _, keys in groups]  # [seeds, cells]
        point, lo, hi = interval_estimates(arrays, mean_and_iqm, reps, seed)
        at = 0
        for n, keys in groups:
            t = len(keys)
            for j, key in enumerate(keys):
                m, q = at + j, at + t + j
                out[key] = Estimate(n, point[m], lo[m], hi[m], point[q], lo[q], hi[q])
            at += 2 * t
    return {key: out[key] for key in samples}


def improvement_estimates(ref: Mapping[Cell, Sequence[float]], other: Mapping[Cell, Sequence[float]],
                          reps: int = BOOTSTRAP_REPS,
                          seed: int = BOOTSTRAP_SEED) -> dict[Cell, tuple[float, float, float]]:
    """P(reference > other) with its 95% interval in every cell both have.

    One bootstrap for all cells with at least two seeds on both sides (cells with the same
    numbers of seeds form one pair of ``[seeds x cells]`` matrices); the others get the point
    estimate and nan.

    :param ref: the reference config's seed scores per cell, keyed (N, arrival distance)
    :param other: the other config's
    :param reps: bootstrap resamples
    :param seed: seed of the resampling
    :return: ``(probability, lo, hi)`` per shared cell, by N ascending, then arrival distance descending
    """
    shared = sorted(set(ref) & set(other), key=lambda key: (key[0], -key[1]))
    out: dict[Cell, tuple[float, float, float]] = {}
    by_shape: dict[tuple[int, int], list[Cell]] = {}
    for key in shared:
        x, y = np.array(ref[key])[:, None], np.array(other[key])[:, None]
        if len(x) >= 2 and len(y) >= 2:
            by_shape.setdefault((len(x), len(y)), []).append(key)
        else:
            out[key] = (float(probability_of_improvement(x, y)[0]), math.nan, math.nan)
    if by_shape:
        groups = list(by_shape.values())
        arrays = [np.array([side[key] for key in keys]).T for keys in groups for side in (ref, other)]
        point, lo, hi = interval_estimates(arrays, probability_of_improvement, reps, seed)
        for k, key in enumerate(key for keys in groups for key in keys):
            out[key] = (point[k], lo[k], hi[k])
    return {key: out[key] for key in shared}


def seed_band(values: np.ndarray, reps: int = BOOTSTRAP_REPS,
              seed: int = BOOTSTRAP_SEED) -> tuple[np.ndarray, np.ndarray]:
    """The 95% stratified-bootstrap interval of the mean over seeds at every point (a pointwise band).

    :param values: ``[R, X]`` seeds x points (e.g. the grid of a learning curve), each point a task
    :param reps: bootstrap resamples
    :param seed: seed of the resampling
    :return: ``(low [X], high [X])``; nan with fewer than two seeds and where a seed has no figure
    """
    low, high = np.full(values.shape[1], np.nan), np.full(values.shape[1], np.nan)
    ok = np.isfinite(values).all(axis=0)  # [X]
    if values.shape[0] >= 2 and ok.any():
        _, low[ok], high[ok] = interval_estimates([values[:, ok]], mean_per_task, reps, seed)
    return low, high
