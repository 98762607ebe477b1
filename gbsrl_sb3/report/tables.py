"""The paper's result tables (Table I and Table II) as CSV and Markdown, from run dirs' ``eval.csv``,
with 95% intervals over seeds and the probability of improvement of a reference config.

``build_tables(run_dirs, "results")`` reads every run's ``eval.csv`` (written by
``gbsrl evaluate``: one row per (n_agents, arrival_distance)) and its ``config.yml``, groups the
runs of one config (same ``config`` name) as its seeds (refusing, with the keys that differ,
runs of one name whose configs differ in more than the seed), and writes

- ``table1.csv`` (Table I): one row per config at its *training* N (``env.n_agents`` in its
  ``config.yml``); columns ``config, n_agents, n_seeds``, then, for every arrival distance
  present (largest first), ``success@D, collisions@D, steps@D``, then for every distance the
  intervals ``success_lo@D, success_hi@D``, the interquartile mean ``success_iqm@D,
  success_iqm_lo@D, success_iqm_hi@D`` and ``collisions_lo@D, collisions_hi@D, steps_lo@D,
  steps_hi@D``;
- ``table2.csv`` (Table II): one row per (config, N) for every N evaluated, at
  arrival distance 1.0 where the config has it (else its largest); columns ``config, n_agents,
  arrival_distance, n_seeds, success, collisions, timeouts``, then ``success_lo, success_hi,
  success_iqm, success_iqm_lo, success_iqm_hi, collisions_lo, collisions_hi, timeouts_lo,
  timeouts_hi``;
- ``improvement.csv``: the probability of improvement of the reference config (``ours`` by
  default) over every other config in success rate, one row per (config, N, arrival distance)
  that both have: ``reference, config, n_agents, arrival_distance, n_seeds_reference, n_seeds,
  probability_of_improvement, probability_of_improvement_lo, probability_of_improvement_hi``;
- ``tables.md``: the tables rendered like the paper (``99%``, steps rounded), each cell
  ``mean [lo, hi]``, with the success IQM and the probability of improvement as sections
  (:mod:`gbsrl_sb3.report.markdown`).

Statistics: :mod:`gbsrl_sb3.report.stats` (and docs/evaluation.md, "Statistics"). The score of
a seed (run) in a cell (N, arrival distance) is its figure in ``eval.csv``; ``steps``, the mean
length of *successful* episodes, is averaged over the seeds with a success (``nan`` otherwise).
All cells of a config go to one seeded bootstrap (:data:`~gbsrl_sb3.report.stats.BOOTSTRAP_SEED`),
so the same run dirs give the same tables. With fewer than two seeds there is no interval:
``nan`` in the CSVs, and the Markdown says how many seeds there were. The metrics, their columns
and headers are declared once, in :mod:`gbsrl_sb3.store.records`.

Every file is written atomically (temporary file, then rename), and all files are computed
before the first is written, so a bad input leaves nothing behind. Run dirs are read, and files
written, through :mod:`gbsrl_sb3.store.rundir`.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.report.efficiency import WINDOW, efficiency_rows
from gbsrl_sb3.report.markdown import (
    distance_label,
    efficiency_markdown,
    generalisation_markdown,
    improvement_markdown,
    table1_markdown,
    table2_markdown,
)
from gbsrl_sb3.report.stats import (
    BOOTSTRAP_REPS,
    BOOTSTRAP_SEED,
    CONFIDENCE,
    MISSING,
    Estimate,
    check_reps,
    improvement_estimates,
    seed_estimates,
)
from gbsrl_sb3.store.records import (
    AVG_STEPS,
    COLLISION_RATE,
    LEARNED_SAFETY,
    SCREEN_NEED,
    SUCCESS_RATE,
    TABLED,
    TIMEOUT_RATE,
    UNSCREENED_COLLISIONS,
    Metric,
)
from gbsrl_sb3.store.runconfig import check_seed_group, read_run_config, training_n_agents, unique_run_dirs
from gbsrl_sb3.store.rundir import CONFIG_FILE, EVAL_FILE, EVAL_NOSCREEN_FILE, read_eval, read_eval_file, read_scenario_evals

TABLE1_METRICS = (SUCCESS_RATE, COLLISION_RATE, AVG_STEPS)
"""Table I's metrics, at every arrival distance."""
TABLE2_METRICS = (SUCCESS_RATE, COLLISION_RATE, TIMEOUT_RATE)
"""Table II's metrics."""
SOURCES = tuple(m.column for m in TABLED)
"""The eval.csv columns the tables estimate per cell (their order is the order of the bootstrap's tasks)."""
IQM_METRIC = SUCCESS_RATE
"""The metric whose IQM and probability of improvement are reported."""
SCALABILITY_DISTANCE = 1.0
"""Table II is reported at this arrival distance when a config was evaluated there (paper: 1 m)."""
REFERENCE = "ours"
"""The default reference config of the probability of improvement."""


@dataclass
class EvaluatedRun:
    """One run dir's evaluation with what the tables need from its ``config.yml``."""

    run_dir: Path
    """the run dir"""
    name: str
    """config name used for grouping (``config`` column of ``eval.csv``)"""
    seed: Any
    """``seed`` of its ``config.yml``"""
    train_n: int
    """N at training time (``env.n_agents``)"""
    cells: dict[tuple[int, float], dict[str, float]]
    """metrics per (n_agents, arrival_distance)"""
    config: dict[str, Any]
    """its ``config.yml``"""
    unscreened: dict[tuple[int, float], dict[str, float]] = field(default_factory=dict)
    """metrics of ``eval_noscreen.csv`` (the policy without its screen) per cell; empty when there is none"""


def read_evaluated_run(run_dir: str | Path, varying: bool = False) -> EvaluatedRun:
    """Read a run's ``config.yml`` and ``eval.csv``.

    :param run_dir: a trained and evaluated run dir
    :param varying: the run was trained on episodes that draw their robot count
        (``n_agents_choices``): it has no one training N, and Table I reports it at the smallest N
        its ``eval.csv`` holds (the protocol's N = 4 of ``gbsrl sweep --n-agents 4``)
    :return: the run's evaluation, keyed by (N, arrival distance)
    :raises FileNotFoundError: when a file is missing
    :raises ValueError: for bad content (see :func:`read_eval`)
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    train_n = training_n_agents(config, run_dir)
    rows = read_eval(run_dir)
    names = {row.config for row in rows}
    if len(names) > 1:
        raise ValueError(f"{run_dir / EVAL_FILE}: column 'config' holds several names {sorted(names)}; expected one per run")
    name = names.pop()
    if name != config["name"]:
        raise ValueError(f"{run_dir}: {EVAL_FILE} says config {name!r} but {CONFIG_FILE} says {config['name']!r}; "
                         f"was eval.csv copied from another run? Re-run `gbsrl evaluate {run_dir}`")
    seeds = {row.seed for row in rows if row.seed is not None}
    if seeds and seeds != {config.get("seed")}:
        raise ValueError(f"{run_dir}: {EVAL_FILE} is of seed(s) {sorted(seeds)} but {CONFIG_FILE} says seed "
                         f"{config.get('seed')!r}; re-run `gbsrl evaluate {run_dir}`")
    unscreened = {}
    if (run_dir / EVAL_NOSCREEN_FILE).is_file():
        alone = read_eval_file(run_dir / EVAL_NOSCREEN_FILE)
        if {row.config for row in alone} != {name}:
            raise ValueError(f"{run_dir / EVAL_NOSCREEN_FILE}: not of config {name!r}; re-run `gbsrl evaluate "
                             f"{run_dir} --no-screen`")
        unscreened = {(r.n_agents, r.arrival_distance): r.metrics for r in alone}
    if varying and rows:
        train_n = min(row.n_agents for row in rows)
    return EvaluatedRun(run_dir, name, config.get("seed"), train_n,
                        {(r.n_agents, r.arrival_distance): r.metrics for r in rows}, config, unscreened)


def drop_duplicate_runs(runs: Sequence[EvaluatedRun]) -> list[EvaluatedRun]:
    """One run per (config, seed): a copy of a run dir is not a second seed.

    :param runs: evaluated runs
    :return: the runs, a repeat with identical config and evaluation dropped with a warning
    :raises ValueError: when two runs claim the same config name and seed but their configs differ
        (e.g. the screen of ``gbsrl evaluate --screen-set`` into a folder) or they were evaluated differently
    """
    kept: dict[tuple[str, Any], EvaluatedRun] = {}
    for run in runs:
        key = (run.name, run.seed)
        if key not in kept:
            kept[key] = run
            continue
        check_seed_group([(kept[key].run_dir, kept[key].config), (run.run_dir, run.config)])  # not even a copy
        if kept[key].cells == run.cells:
            warnings.warn(f"{run.run_dir}: same config {run.name!r} and seed {run.seed} as {kept[key].run_dir} with the "
                          "same evaluation: a copy; counted once")
        else:
            raise ValueError(f"{run.run_dir} and {kept[key].run_dir}: both config {run.name!r} seed {run.seed} but their "
                             "evaluations differ; one seed cannot count twice (give each run its own seed)")
    return list(kept.values())


# --- aggregation -------------------------------------------------------------------------------
def _group(runs: Sequence[EvaluatedRun]) -> dict[str, list[EvaluatedRun]]:
    """Runs by config name, configs in order of first appearance."""
    groups: dict[str, list[EvaluatedRun]] = {}
    for run in runs:
        groups.setdefault(run.name, []).append(run)
    for name, group in groups.items():
        if len({run.train_n for run in group}) > 1:
            warnings.warn(f"config {name!r}: runs trained with different N {sorted({r.train_n for r in group})}; "
                          "table I averages each run at its own training N")
    return groups


TRAINING_N = "training N"
"""The N of a Table I cell of a config whose runs were trained with different N (each at its own)."""


def _table1_n(group: Sequence[EvaluatedRun]) -> Any:
    """The N key of the group's Table I cells: the training N, or :data:`TRAINING_N` when the runs differ."""
    ns = {run.train_n for run in group}
    return ns.pop() if len(ns) == 1 else TRAINING_N


def _cell_samples(group: Sequence[EvaluatedRun]) -> dict[tuple[str, Any, float], list[float]]:
    """The seeds' values per (eval.csv column, N, arrival distance) of one config."""
    samples: dict[tuple[str, Any, float], list[float]] = {}
    for run in group:
        for (n, d), metrics in run.cells.items():
            for source in SOURCES:
                samples.setdefault((source, n, d), []).append(metrics[source])
    if _table1_n(group) == TRAINING_N:  # table I pools each run at its own training N
        for run in group:
            for (n, d), metrics in run.cells.items():
                if n == run.train_n:
                    for source in SOURCES:
                        samples.setdefault((source, TRAINING_N, d), []).append(metrics[source])
    return samples


CellEstimates = dict[str, dict[tuple[str, Any, float], Estimate]]
"""Estimates by config name, then by (eval.csv column, N, arrival distance)."""


def cell_estimates(runs: Sequence[EvaluatedRun], reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED) -> CellEstimates:
    """Mean, IQM and intervals over seeds of every cell of every config (one bootstrap per config).

    :param runs: evaluated runs (see :func:`read_evaluated_run`)
    :param reps: bootstrap resamples
    :param seed: seed of each config's resampling
    :return: estimates by config, then by ``(column, N, arrival distance)``
    """
    check_reps(reps)
    return {name: seed_estimates(_cell_samples(group), reps, seed) for name, group in _group(runs).items()}


def table1_metrics(runs: Sequence[EvaluatedRun]) -> tuple[Metric, ...]:
    """Table I's metrics: success, collisions and steps, and the learned safety (interventions,
    collisions without the screen) when a run was also evaluated without its screen."""
    return TABLE1_METRICS + (LEARNED_SAFETY if any(run.unscreened for run in runs) else ())


def safety_estimates(runs: Sequence[EvaluatedRun], reps: int = BOOTSTRAP_REPS,
                     seed: int = BOOTSTRAP_SEED) -> CellEstimates:
    """Estimates over seeds of the learned-safety metrics (:data:`~gbsrl_sb3.store.records.LEARNED_SAFETY`),
    by config, then by ``(metric name, N, arrival distance)``: the intervention rate of the screened
    evaluation and the collision rate without the screen. A bootstrap of its own, so that Table I's
    other cells are the same with or without it.

    :param runs: evaluated runs
    :param reps: bootstrap resamples
    :param seed: seed of each config's resampling
    """
    out: CellEstimates = {}
    for name, group in _group(runs).items():
        samples: dict[tuple[str, Any, float], list[float]] = {}
        for run in group:
            if not run.unscreened:
                continue  # a config without a --no-screen evaluation has no learned-safety cells
            n_key = _table1_n(group)
            for (n, d), metrics in run.cells.items():
                if n == run.train_n and (n, d) in run.unscreened:
                    samples.setdefault((SCREEN_NEED.name, n_key, d), []).append(metrics.get(SCREEN_NEED.column, math.nan))
                    samples.setdefault((UNSCREENED_COLLISIONS.name, n_key, d), []).append(
                        run.unscreened[(n, d)][UNSCREENED_COLLISIONS.column])
        out[name] = seed_estimates(samples, reps, seed) if samples else {}
    return out


def _interval_columns(prefix: str, suffix: str, estimate: Estimate, iqm: bool) -> dict[str, float]:
    """``{prefix}_lo{suffix}``, ``{prefix}_hi{suffix}`` (and the IQM's) of one cell."""
    out = {f"{prefix}_lo{suffix}": estimate.lo, f"{prefix}_hi{suffix}": estimate.hi}
    if iqm:
        out |= {f"{prefix}_iqm{suffix}": estimate.iqm, f"{prefix}_iqm_lo{suffix}": estimate.iqm_lo,
                f"{prefix}_iqm_hi{suffix}": estimate.iqm_hi}
    return out


def interval_column_names(metrics: Iterable[Metric], suffix: str = "") -> list[str]:
    """The interval (and success IQM) columns appended to a table, for one cell.

    :param metrics: :data:`TABLE1_METRICS` or :data:`TABLE2_METRICS`
    :param suffix: ``"@1.0"`` in Table I, empty in Table II
    :return: e.g. ``success_lo@1.0, success_hi@1.0, success_iqm@1.0, ...``
    """
    return [c for m in metrics for c in _interval_columns(m.name, suffix, MISSING, m == IQM_METRIC)]


def table1_rows(runs: Sequence[EvaluatedRun], estimates: CellEstimates | None = None, reps: int = BOOTSTRAP_REPS,
                seed: int = BOOTSTRAP_SEED) -> tuple[list[str], list[dict[str, Any]]]:
    """Table I: one row per config at its training N, metric columns per arrival distance.

    :param runs: evaluated runs (see :func:`read_evaluated_run`)
    :param estimates: from :func:`cell_estimates` (computed when None)
    :param reps: bootstrap resamples (when ``estimates`` is None)
    :param seed: seed of the resampling (when ``estimates`` is None)
    :return: the column names and the rows (missing cells are nan); each row also holds the
        cell estimates under ``"_estimates"`` (by column prefix and distance, for the Markdown)
    """
    estimates = cell_estimates(runs, reps, seed) if estimates is None else estimates
    metrics = table1_metrics(runs)
    safety = safety_estimates(runs, reps, seed) if metrics != TABLE1_METRICS else {}
    distances = sorted({d for run in runs for (n, d) in run.cells if n == run.train_n}, reverse=True)
    columns = ["config", "n_agents", "n_seeds"]
    columns += [f"{m.name}@{distance_label(d)}" for d in distances for m in metrics]
    columns += [c for d in distances for c in interval_column_names(metrics, f"@{distance_label(d)}")]
    rows = []
    for name, group in _group(runs).items():
        trained = [run for run in group if any(n == run.train_n for n, _ in run.cells)]
        for run in group:
            if run not in trained:
                warnings.warn(f"{run.run_dir}: {EVAL_FILE} has no rows at the training N={run.train_n}; "
                              "left out of table I (run `gbsrl evaluate` at that N)")
        if not trained:
            continue
        n_key = _table1_n(trained)
        row: dict[str, Any] = {"config": name, "n_agents": trained[0].train_n, "n_seeds": len(trained),
                               "_estimates": {}}
        for d in distances:
            label = distance_label(d)
            for m in metrics:
                source = safety.get(name, {}) if m in LEARNED_SAFETY else estimates[name]
                estimate = source.get((m.name, n_key, d) if m in LEARNED_SAFETY else (m.column, n_key, d), MISSING)
                row[f"{m.name}@{label}"] = estimate.mean
                row |= _interval_columns(m.name, f"@{label}", estimate, m == IQM_METRIC)
                row["_estimates"][(m.name, d)] = estimate
            if 0 < sum((run.train_n, d) in run.cells for run in trained) < len(trained):
                warnings.warn(f"config {name!r}: not every seed was evaluated at arrival distance {d}; "
                              "that cell averages the seeds that were")
        rows.append(row)
    return columns, rows


def table2_rows(runs: Sequence[EvaluatedRun], estimates: CellEstimates | None = None, reps: int = BOOTSTRAP_REPS,
                seed: int = BOOTSTRAP_SEED) -> tuple[list[str], list[dict[str, Any]]]:
    """Table II: one row per (config, N) at arrival distance 1.0 (or the config's largest).

    :param runs: evaluated runs (see :func:`read_evaluated_run`)
    :param estimates: from :func:`cell_estimates` (computed when None)
    :param reps: bootstrap resamples (when ``estimates`` is None)
    :param seed: seed of the resampling (when ``estimates`` is None)
    :return: the column names and the rows, configs in input order, N ascending (estimates
        under ``"_estimates"`` as in :func:`table1_rows`)
    """
    estimates = cell_estimates(runs, reps, seed) if estimates is None else estimates
    columns = ["config", "n_agents", "arrival_distance", "n_seeds"] + [m.name for m in TABLE2_METRICS]
    columns += interval_column_names(TABLE2_METRICS)
    rows = []
    for name, group in _group(runs).items():
        distances = {d for run in group for _, d in run.cells}
        d = SCALABILITY_DISTANCE if SCALABILITY_DISTANCE in distances else max(distances)
        for n in sorted({n for run in group for n, dd in run.cells if dd == d}):
            row: dict[str, Any] = {"config": name, "n_agents": n, "arrival_distance": d,
                                   "n_seeds": sum((n, d) in run.cells for run in group), "_estimates": {}}
            for m in TABLE2_METRICS:
                estimate = estimates[name].get((m.column, n, d), MISSING)
                row[m.name] = estimate.mean
                row |= _interval_columns(m.name, "", estimate, m == IQM_METRIC)
                row["_estimates"][m.name] = estimate
            rows.append(row)
    return columns, rows


IMPROVEMENT_COLUMNS = ["reference", "config", "n_agents", "arrival_distance", "n_seeds_reference", "n_seeds",
                       "probability_of_improvement", "probability_of_improvement_lo", "probability_of_improvement_hi"]
"""Columns of ``improvement.csv``."""


def _success_by_cell(group: Sequence[EvaluatedRun]) -> dict[tuple[int, float], list[float]]:
    """The seeds' success rates per (N, arrival distance) of one config."""
    out: dict[tuple[int, float], list[float]] = {}
    for run in group:
        for key, metrics in run.cells.items():
            out.setdefault(key, []).append(metrics[IQM_METRIC.column])
    return out


def improvement_rows(runs: Sequence[EvaluatedRun], reference: str = REFERENCE, reps: int = BOOTSTRAP_REPS,
                     seed: int = BOOTSTRAP_SEED) -> tuple[list[str], list[dict[str, Any]]]:
    """Probability of improvement of ``reference`` over every other config in success rate, per cell.

    :param runs: evaluated runs (see :func:`read_evaluated_run`)
    :param reference: the config compared with all others (its ``name``)
    :param reps: bootstrap resamples
    :param seed: seed of each comparison's resampling
    :return: :data:`IMPROVEMENT_COLUMNS` and one row per (config, N, arrival distance) both
        configs have (none, with a warning, when no run is of ``reference``)
    """
    check_reps(reps)
    groups = _group(runs)
    if reference not in groups:
        warnings.warn(f"reference config {reference!r}: no run of that name among {sorted(groups)}; "
                      "improvement.csv has no rows (pick the reference with `reference=`)")
        return list(IMPROVEMENT_COLUMNS), []
    ref = _success_by_cell(groups[reference])
    rows = []
    for name, group in groups.items():
        if name == reference:
            continue
        other = _success_by_cell(group)
        for (n, d), (p, lo, hi) in improvement_estimates(ref, other, reps, seed).items():
            rows.append({"reference": reference, "config": name, "n_agents": n, "arrival_distance": d,
                         "n_seeds_reference": len(ref[(n, d)]), "n_seeds": len(other[(n, d)]),
                         "probability_of_improvement": p, "probability_of_improvement_lo": lo,
                         "probability_of_improvement_hi": hi})
    return list(IMPROVEMENT_COLUMNS), rows


# --- output ------------------------------------------------------------------------------------
def _csv_cell(value: Any) -> str:
    """A CSV cell: floats to 10 significant digits (no ``0.9800000000000001``), nan as ``nan`` (like ``eval.csv``)."""
    if isinstance(value, (float, np.floating)):
        return "nan" if math.isnan(value) else f"{float(value):.10g}"
    return str(value)


def to_csv(columns: Sequence[str], rows: Iterable[dict[str, Any]]) -> str:
    """Render rows as CSV text.

    :param columns: header, in order
    :param rows: mappings with (at least) those keys
    :return: the CSV text
    """
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_csv_cell(row[c]) for c in columns])
    return buffer.getvalue()


def to_markdown(table1: tuple[list[str], list[dict]], table2: tuple[list[str], list[dict]], run_dirs: Sequence[Path],
                improvement: tuple[list[str], list[dict]] | None = None, reference: str = REFERENCE,
                reps: int = BOOTSTRAP_REPS, names: Sequence[str] | None = None,
                efficiency: Sequence[dict] = ()) -> str:
    """Render the tables like the paper: rates as ``99%``, steps rounded, each ``mean [lo, hi]``.

    :param table1: columns and rows from :func:`table1_rows`
    :param table2: columns and rows from :func:`table2_rows`
    :param run_dirs: the run dirs they were built from (listed at the end)
    :param improvement: columns and rows from :func:`improvement_rows` (no section when None)
    :param reference: the reference config of ``improvement``
    :param reps: the bootstrap resamples (stated in the text)
    :param names: every config name (default: those of Table II)
    :param efficiency: rows of :func:`~gbsrl_sb3.report.efficiency.efficiency_rows` (no section when empty)
    :return: the Markdown text
    """
    names = list(names) if names is not None else list(dict.fromkeys(row["config"] for row in table2[1]))
    lines = ["# Results", "",
             f"Each cell: mean over seeds [{CONFIDENCE:.0%} stratified-bootstrap interval over seeds] (rliable, "
             f"percentile method, {reps} resamples, seed {BOOTSTRAP_SEED}); a cell has no interval with 1 seed, "
             "and names its seeds where they are fewer than the row's.", ""]
    metrics = TABLE1_METRICS + (LEARNED_SAFETY if f"{LEARNED_SAFETY[0].name}@" in " ".join(table1[0]) else ())
    lines += table1_markdown(table1[1], metrics, IQM_METRIC) + table2_markdown(table2[1], TABLE2_METRICS)
    if improvement is not None:
        lines += improvement_markdown(*improvement, reference, names)
    lines += efficiency_markdown(efficiency, reference, WINDOW)
    lines += ["Built by `gbsrl table` from: " + ", ".join(f"`{p}`" for p in run_dirs), ""]
    return "\n".join(lines)


TABLE_FILES = {"table1": "table1.csv", "table2": "table2.csv", "improvement": "improvement.csv",
               "efficiency": "efficiency.csv", "markdown": "tables.md"}
"""What :func:`build_tables` writes into its output folder."""


def output_paths(out_dir: str | Path) -> dict[str, Path]:
    """Where :func:`build_tables` writes, given the output folder.

    :param out_dir: a folder, e.g. ``results``
    :return: ``{"table1": out_dir/table1.csv, "table2": out_dir/table2.csv, "improvement":
        out_dir/improvement.csv, "efficiency": out_dir/efficiency.csv, "markdown": out_dir/tables.md}``
    :raises ValueError: when ``out_dir`` is an existing file
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--output {out_dir}: expected a folder for {', '.join(TABLE_FILES.values())}, got a file")
    return {key: out_dir / name for key, name in TABLE_FILES.items()}


def build_tables(run_dirs: Iterable[str | Path], out_dir: str | Path, reference: str = REFERENCE,
                 reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED,
                 varying: Iterable[str | Path] = ()) -> dict[str, Path]:
    """Build the paper's Table I and Table II, with intervals over seeds, from evaluated run dirs.

    :param run_dirs: run dirs, each with ``config.yml`` and ``eval.csv``; their order is the row order
    :param out_dir: the folder for ``table1.csv``, ``table2.csv``, ``improvement.csv``, ``efficiency.csv``
        (sample efficiency from the runs' ``monitor.csv``, :mod:`gbsrl_sb3.report.efficiency`) and ``tables.md``
    :param reference: the config whose probability of improvement over every other config is reported
    :param reps: bootstrap resamples per interval
    :param seed: seed of the bootstrap (the same run dirs and seed give the same tables)
    :param varying: the run dirs trained on varying N (see :func:`read_evaluated_run`)
    :return: the written paths, keyed ``table1``, ``table2``, ``improvement``, ``efficiency``, ``markdown``
    :raises FileNotFoundError: when a run dir, its ``config.yml`` or its ``eval.csv`` is missing
    :raises ValueError: for a missing column or a bad value (the message names the file), or bad ``reps``
    """
    check_reps(reps)
    paths = output_paths(out_dir)
    drawn = {Path(d).resolve() for d in varying}
    runs = drop_duplicate_runs([read_evaluated_run(run_dir, run_dir.resolve() in drawn)
                                for run_dir in unique_run_dirs(run_dirs)])
    groups: dict[str, list[tuple[Path, dict]]] = {}
    for run in runs:
        groups.setdefault(run.name, []).append((run.run_dir, run.config))
    for group in groups.values():
        check_seed_group(group)  # only seeds of one configuration are averaged
    estimates = cell_estimates(runs, reps, seed)
    table1, table2 = table1_rows(runs, estimates), table2_rows(runs, estimates)
    improvement = improvement_rows(runs, reference, reps, seed)
    efficiency = efficiency_rows([run.run_dir for run in runs], reference, reps, seed)
    texts = {
        "table1": to_csv(*table1),
        "table2": to_csv(*table2),
        "improvement": to_csv(*improvement),
        "efficiency": to_csv(*efficiency),
        "markdown": to_markdown(table1, table2, [run.run_dir for run in runs], improvement, reference, reps,
                                list(groups), efficiency[1]),
    }
    return {key: atomic_write(paths[key], text) for key, text in texts.items()}


# --- the generalisation matrix -------------------------------------------------------------------
GENERALISATION_FILES = {"csv": "generalisation.csv", "markdown": "generalisation.md"}
"""What :func:`build_generalisation` writes into the output folder."""


def _one_n_per_scenario(rows: Sequence[Any], train_n: int) -> list[Any]:
    """The rows of one N per scenario: ``train_n`` where a scenario has it, else its smallest N."""
    counts: dict[str, set[int]] = {}
    for r in rows:
        counts.setdefault(r.scenario, set()).add(r.n_agents)
    keep = {s: train_n if train_n in ns else min(ns) for s, ns in counts.items()}
    return [r for r in rows if r.n_agents == keep[r.scenario]]


GENERALISATION_METRICS = (SUCCESS_RATE, COLLISION_RATE, SCREEN_NEED, AVG_STEPS)
"""The figures of the generalisation matrix from the screened evaluations: the success rate and
the steps of the successful episodes with their intervals, the means of the collision and
intervention rates."""


@dataclass
class _ScenarioScores:
    """One config's seeds on every scenario it was evaluated on."""

    train: str
    """the scenario it was trained on"""
    seeds: set = field(default_factory=set)
    """the seeds with evaluations"""
    scores: dict[str, dict[str, list[float]]] = field(default_factory=lambda: {m.column: {} for m in
                                                                               GENERALISATION_METRICS})
    """the seeds' figures by eval.csv column, then by scenario"""
    unscreened: dict[str, list[float]] = field(default_factory=dict)
    """the seeds' collision rates without the screen (``--no-screen``), by scenario"""


def _scenario_scores(run_dirs: Iterable[str | Path], arrival: float) -> tuple[dict[str, _ScenarioScores], list[str]]:
    """Every config's figures per evaluation scenario, at one arrival distance and one N per scenario.

    :param run_dirs: run dirs
    :param arrival: the arrival distance
    :return: the scores by config name (first appearance first), and the scenarios, sorted
    """
    per_config: dict[str, _ScenarioScores] = {}
    scenarios: set[str] = set()
    for run_dir in unique_run_dirs(run_dirs):
        config = read_run_config(Path(run_dir))
        rows = _one_n_per_scenario([r for r in read_scenario_evals(run_dir) if math.isclose(r.arrival_distance, arrival)],
                                   training_n_agents(config, run_dir))
        if not rows:
            continue
        entry = per_config.setdefault(config["name"], _ScenarioScores(Path(str(config["env"]["scenario"])).stem))
        entry.seeds.add(config.get("seed"))
        for r in rows:
            scenarios.add(r.scenario)
            for m in GENERALISATION_METRICS:
                entry.scores[m.column].setdefault(r.scenario, []).append(r.metrics[m.column])
        screened = {(r.scenario, r.n_agents) for r in rows}
        for r in read_scenario_evals(run_dir, unscreened=True):
            if math.isclose(r.arrival_distance, arrival) and (r.scenario, r.n_agents) in screened:
                entry.unscreened.setdefault(r.scenario, []).append(r.metrics[UNSCREENED_COLLISIONS.column])
    return per_config, sorted(scenarios)


def generalisation_rows(run_dirs: Iterable[str | Path], arrival: float = SCALABILITY_DISTANCE,
                        reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED) -> tuple[list[str], list[dict], list[str]]:
    """Train scenario x evaluation scenario: every config's success and collision rates on every
    scenario it was evaluated on (``gbsrl evaluate RUN --scenario ...``), mean over seeds with 95%
    intervals, at one arrival distance and one N per scenario: the training N where the run was
    evaluated at it (its own scenario next to the N of Table II), else the scenario's smallest N.
    The mean steps of the successful episodes with their interval (over the seeds with a success).
    Its learned safety beside them: the screen's intervention rate (nan without a screen) and,
    where the runs were also evaluated with ``--no-screen`` on that scenario, the collision rate
    of the policy alone (mean over the seeds that have it; nan where none has).

    :param run_dirs: run dirs (seeds of a config are grouped by config name)
    :param arrival: the arrival distance of the matrix
    :param reps: bootstrap resamples
    :param seed: bootstrap seed
    :return: ``(columns, rows, scenarios)``, scenarios in alphabetical order; no rows when no run
        has such evaluations
    """
    check_reps(reps)
    per_config, scenarios = _scenario_scores(run_dirs, arrival)
    success, collisions = SUCCESS_RATE.name, COLLISION_RATE.name
    need, alone, steps = SCREEN_NEED.name, UNSCREENED_COLLISIONS.name, AVG_STEPS.name
    columns = ["config", "train_scenario", "n_seeds", "arrival_distance"]
    for s in scenarios:
        columns += [f"{success}@{s}", f"{success}_lo@{s}", f"{success}_hi@{s}", f"{collisions}@{s}", f"{need}@{s}",
                    f"{alone}@{s}", f"{steps}@{s}", f"{steps}_lo@{s}", f"{steps}_hi@{s}", f"{steps}_seeds@{s}"]
    out = []
    for name, entry in per_config.items():
        est = {m: seed_estimates(entry.scores[m.column], reps, seed) for m in GENERALISATION_METRICS}
        row: dict[str, Any] = {"config": name, "train_scenario": entry.train, "n_seeds": len(entry.seeds),
                               "arrival_distance": arrival}
        for s in scenarios:
            ok, length = est[SUCCESS_RATE].get(s, MISSING), est[AVG_STEPS].get(s, MISSING)
            unscreened = entry.unscreened.get(s)
            row.update({f"{success}@{s}": ok.mean, f"{success}_lo@{s}": ok.lo, f"{success}_hi@{s}": ok.hi,
                        f"{collisions}@{s}": est[COLLISION_RATE].get(s, MISSING).mean,
                        f"{need}@{s}": est[SCREEN_NEED].get(s, MISSING).mean,
                        f"{alone}@{s}": float(np.mean(unscreened)) if unscreened else math.nan,
                        f"{steps}@{s}": length.mean, f"{steps}_lo@{s}": length.lo, f"{steps}_hi@{s}": length.hi,
                        f"{steps}_seeds@{s}": length.n_seeds})
        out.append(row)
    return columns, out, scenarios


def build_generalisation(run_dirs: Iterable[str | Path], out_dir: str | Path, arrival: float = SCALABILITY_DISTANCE,
                         reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED) -> dict[str, Path]:
    """Write ``generalisation.csv`` and ``generalisation.md`` (see :func:`generalisation_rows`).

    :param run_dirs: run dirs, some with evaluations on named scenarios (``eval_<scenario>.csv``)
    :param out_dir: the output folder
    :param arrival: the arrival distance of the matrix
    :param reps: bootstrap resamples
    :param seed: bootstrap seed
    :return: the written paths, or ``{}`` when no run dir has evaluations on named scenarios
    """
    columns, rows, scenarios = generalisation_rows(run_dirs, arrival, reps, seed)
    if not rows:
        return {}
    texts = {"csv": to_csv(columns, rows),
             "markdown": generalisation_markdown(rows, scenarios, arrival, SUCCESS_RATE.name, COLLISION_RATE.name,
                                                 SCREEN_NEED.name, UNSCREENED_COLLISIONS.name, AVG_STEPS.name)}
    return {key: atomic_write(Path(out_dir) / GENERALISATION_FILES[key], text) for key, text in texts.items()}
