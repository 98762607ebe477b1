"""Sample efficiency of training runs, read from their ``monitor.csv``, over seeds with intervals.

Per run (:func:`run_efficiency`): the agent-steps and training seconds until the rolling success
rate over the last ``WINDOW`` world episodes first reaches 90% and 95%, and the area under that
rolling success curve over the run's budget (agent-steps), divided by the budget: 1.0 for a run
that succeeds from its first episode on, lower the later and the less it learns. A run that
never reaches a level is *censored* at its budget (its steps count as the budget, its seconds as
its training time) and counted in ``reached_<level>``: the means are then lower bounds.

Per config (:func:`efficiency_rows`): the mean over seeds of each figure with its 95%
stratified-bootstrap interval (:func:`gbsrl_sb3.report.stats.seed_estimates`), and the
probability that a seed of the reference config has the larger area than a seed of the config
(:func:`gbsrl_sb3.report.stats.improvement_estimates`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gbsrl_sb3.report.stats import BOOTSTRAP_REPS, BOOTSTRAP_SEED, MISSING, improvement_estimates, seed_estimates
from gbsrl_sb3.store.runconfig import read_run_config, unique_run_dirs
from gbsrl_sb3.store.rundir import MONITOR_FILE, read_monitor_rows

WINDOW = 100
"""World episodes of the rolling success rate (the training log's and the learning curves')."""
LEVELS = (0.90, 0.95)
"""The rolling success rates whose first crossing is reported."""
FIGURES = ("steps_to_90", "seconds_to_90", "steps_to_95", "seconds_to_95", "success_auc")
"""The per-run figures, in column order."""


def _level_name(level: float) -> str:
    return f"{round(100 * level)}"


def rolling_success(outcomes: Sequence[str], window: int = WINDOW) -> np.ndarray:
    """The success rate of the last ``window`` episodes (fewer at the start) after each episode.

    :param outcomes: every world episode's outcome, in order (``success``, ``collision``, ``timeout``)
    :param window: the window, episodes (>= 1)
    :return: ``[episodes]`` rates in [0, 1]
    """
    if window < 1:
        raise ValueError(f"window: the rolling success needs a window of >= 1 episodes, got {window}")
    hits = np.cumsum([o == "success" for o in outcomes], dtype=np.float64)
    k = np.arange(1, len(hits) + 1)
    before = np.concatenate(([0.0], hits))[np.maximum(k - window, 0)]
    return (hits - before) / np.minimum(k, window)


def run_efficiency(steps: Sequence[float], seconds: Sequence[float], outcomes: Sequence[str], budget: float,
                   window: int = WINDOW) -> dict[str, float]:
    """The sample-efficiency figures of one run (see the module docstring).

    :param steps: each episode's end, in agent-steps since the start of training (non-decreasing)
    :param seconds: each episode's end in training seconds
    :param outcomes: each episode's outcome
    :param budget: the run's budget in agent-steps (> 0): the censoring point and the area's width
    :param window: episodes of the rolling success rate
    :return: ``steps_to_90``, ``seconds_to_90``, ``reached_90``, the same for 95, and ``success_auc``
    """
    if not budget > 0:
        raise ValueError(f"budget: the run's agent-steps must be > 0, got {budget}")
    steps_a, seconds_a = np.asarray(steps, dtype=np.float64), np.asarray(seconds, dtype=np.float64)
    rate = rolling_success(outcomes, window)
    out: dict[str, float] = {}
    for level in LEVELS:
        # the window must be full: a first lucky episode is no 90% rolling success
        hit = np.flatnonzero((rate >= level - 1e-12) & (np.arange(len(rate)) >= window - 1))
        name = _level_name(level)
        reached = hit.size > 0
        out[f"steps_to_{name}"] = float(steps_a[hit[0]]) if reached else float(budget)
        out[f"seconds_to_{name}"] = float(seconds_a[hit[0]]) if reached else (float(seconds_a[-1]) if len(seconds_a)
                                                                               else math.nan)
        out[f"reached_{name}"] = float(reached)
    # area under the step curve of the rolling rate from 0 to the budget (0 before the first episode)
    edges = np.clip(np.concatenate((steps_a, [budget])), 0.0, budget)
    out["success_auc"] = float(np.sum(rate * np.diff(edges)) / budget) if len(rate) else 0.0
    return out


def read_run_efficiency(run_dir: str | Path, window: int = WINDOW) -> dict[str, float]:
    """:func:`run_efficiency` of a run dir: its ``monitor.csv`` and the ``n_timesteps`` of its ``config.yml``.

    :param run_dir: a trained run dir
    :param window: episodes of the rolling success rate
    :raises FileNotFoundError: without ``monitor.csv``
    """
    run_dir = Path(run_dir)
    rows = read_monitor_rows(run_dir / MONITOR_FILE).dicts()
    budget = float(read_run_config(run_dir).get("n_timesteps") or (float(rows[-1]["timesteps"]) if rows else 0.0))
    return run_efficiency([float(r["timesteps"]) for r in rows], [float(r["t"]) for r in rows],
                          [r["outcome"] for r in rows], budget, window)


EFFICIENCY_COLUMNS = ("config", "n_seeds", *(f"{f}{s}" for f in FIGURES for s in ("", "_lo", "_hi")),
                      *(f"reached_{_level_name(level)}" for level in LEVELS),
                      "p_auc_improvement", "p_auc_improvement_lo", "p_auc_improvement_hi")
"""Columns of ``efficiency.csv``: per figure its mean over seeds and interval, the seeds that
reached each level, and P(reference's area > config's)."""


def efficiency_rows(run_dirs: Iterable[str | Path], reference: str, reps: int = BOOTSTRAP_REPS,
                    seed: int = BOOTSTRAP_SEED) -> tuple[list[str], list[dict[str, Any]]]:
    """One row per config (first appearance first) of the runs that have a ``monitor.csv``.

    :param run_dirs: run dirs (seeds of a config are grouped by its ``name``)
    :param reference: the config whose P(larger area) over every other config is reported
    :param reps: bootstrap resamples
    :param seed: bootstrap seed
    :return: :data:`EFFICIENCY_COLUMNS` and the rows (none when no run has a monitor)
    """
    per_config: dict[str, list[dict[str, float]]] = {}
    for run_dir in unique_run_dirs(run_dirs):
        if (Path(run_dir) / MONITOR_FILE).is_file():
            per_config.setdefault(read_run_config(Path(run_dir))["name"], []).append(read_run_efficiency(run_dir))
    auc = {name: {(0, 0.0): [r["success_auc"] for r in runs]} for name, runs in per_config.items()}  # one cell
    rows = []
    for name, runs in per_config.items():
        est = seed_estimates({f: [r[f] for r in runs] for f in FIGURES}, reps, seed)
        row: dict[str, Any] = {"config": name, "n_seeds": len(runs)}
        for f in FIGURES:
            e = est.get(f, MISSING)
            row.update({f: e.mean, f"{f}_lo": e.lo, f"{f}_hi": e.hi})
        for level in LEVELS:
            row[f"reached_{_level_name(level)}"] = int(sum(r[f"reached_{_level_name(level)}"] for r in runs))
        p = (improvement_estimates(auc[reference], auc[name], reps, seed)[(0, 0.0)]
             if reference in auc and name != reference else (math.nan, math.nan, math.nan))
        row.update({"p_auc_improvement": p[0], "p_auc_improvement_lo": p[1], "p_auc_improvement_hi": p[2]})
        rows.append(row)
    return list(EFFICIENCY_COLUMNS), rows
