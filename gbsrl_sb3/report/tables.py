"""The paper's result tables (Table I and Table II) as CSV and Markdown, from run dirs' ``eval.csv``.

``build_tables(run_dirs, "results")`` reads every run's ``eval.csv`` (written by
``gbsrl evaluate``: one row per (n_agents, arrival_distance)) and its ``config.yml``, averages
the runs of one config (same ``config`` name) over seeds (refusing, with the keys that differ,
runs of one name whose configs differ in more than the seed), and writes

- ``table1.csv`` (Table I): one row per config at its *training* N (``env.n_agents`` in its
  ``config.yml``); columns ``config, n_agents, n_seeds`` then, for every arrival distance
  present (largest first), ``success@D, collisions@D, steps@D``;
- ``table2.csv`` (Table II): one row per (config, N) for every N evaluated, at
  arrival distance 1.0 where the config has it (else its largest); columns ``config, n_agents,
  arrival_distance, n_seeds, success, collisions, timeouts``;
- ``tables.md``: both tables rendered like the paper (``99%``, steps rounded).

Rates are fractions in [0, 1] in the CSVs and percentages in the Markdown. Aggregation over
seeds is the plain mean over the runs of a config that have the cell; ``steps`` (mean length of
*successful* episodes) ignores runs without any success (``nan``), and is ``nan`` when no run of
the config has one. Every file is written atomically (temporary file, then rename), and all
three are computed before the first is written, so a bad input leaves nothing behind.

Run dirs are read, and files written, through :mod:`gbsrl_sb3.run.rundir`.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.run.rundir import (
    CONFIG_FILE,
    EVAL_FILE,
    check_seed_group,
    read_eval,
    read_run_config,
    training_n_agents,
    unique_run_dirs,
)

#: Table I metrics: (column prefix, eval.csv column, Markdown header)
TABLE1_METRICS = (("success", "success_rate", "Success ↑"), ("collisions", "collision_rate", "Collisions ↓"),
                  ("steps", "avg_steps", "Steps ↓"))
#: Table II metrics: (column, eval.csv column, Markdown header)
TABLE2_METRICS = (("success", "success_rate", "Success ↑"), ("collisions", "collision_rate", "Collisions ↓"),
                  ("timeouts", "timeout_rate", "Timeouts ↓"))
#: Table II is reported at this arrival distance when a config was evaluated there (paper: 1 m).
SCALABILITY_DISTANCE = 1.0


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


def read_evaluated_run(run_dir: str | Path) -> EvaluatedRun:
    """Read a run's ``config.yml`` and ``eval.csv``.

    :param run_dir: a trained and evaluated run dir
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
    return EvaluatedRun(run_dir, name, config.get("seed"), train_n,
                        {(r.n_agents, r.arrival_distance): r.metrics for r in rows}, config)


def drop_duplicate_runs(runs: Sequence[EvaluatedRun]) -> list[EvaluatedRun]:
    """One run per (config, seed): a copy of a run dir is not a second seed.

    :param runs: evaluated runs
    :return: the runs, a repeat with identical evaluation dropped with a warning
    :raises ValueError: when two runs claim the same config and seed but were evaluated differently
    """
    kept: dict[tuple[str, Any], EvaluatedRun] = {}
    for run in runs:
        key = (run.name, run.seed)
        if key not in kept:
            kept[key] = run
        elif kept[key].cells == run.cells:
            warnings.warn(f"{run.run_dir}: same config {run.name!r} and seed {run.seed} as {kept[key].run_dir} with the "
                          "same evaluation: a copy; counted once")
        else:
            raise ValueError(f"{run.run_dir} and {kept[key].run_dir}: both config {run.name!r} seed {run.seed} but their "
                             "evaluations differ; one seed cannot count twice (give each run its own seed)")
    return list(kept.values())


# --- aggregation -------------------------------------------------------------------------------
def _mean(values: Sequence[float]) -> float:
    """Mean of the non-nan values; nan when there are none."""
    finite = [v for v in values if not math.isnan(v)]
    return sum(finite) / len(finite) if finite else math.nan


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


def _aggregate(group: Sequence[EvaluatedRun], key: tuple[int, float], metrics: Iterable[tuple[str, str, str]]) -> dict:
    """Mean over the runs that have ``key`` of each metric, and how many runs that was."""
    having = [run for run in group if key in run.cells]
    out: dict[str, Any] = {column: _mean([run.cells[key][source] for run in having]) for column, source, _ in metrics}
    out["n_seeds"] = len(having)
    return out


def _distance_label(d: float) -> str:
    """``1.0``, ``0.8``, ``0.3``: the distance as written in column names."""
    return str(float(d))


def table1_rows(runs: Sequence[EvaluatedRun]) -> tuple[list[str], list[dict[str, Any]]]:
    """Table I: one row per config at its training N, metric columns per arrival distance.

    :param runs: evaluated runs (see :func:`read_evaluated_run`)
    :return: the column names and the rows (missing cells are nan)
    """
    distances = sorted({d for run in runs for (n, d) in run.cells if n == run.train_n}, reverse=True)
    columns = ["config", "n_agents", "n_seeds"]
    columns += [f"{prefix}@{_distance_label(d)}" for d in distances for prefix, _, _ in TABLE1_METRICS]
    rows = []
    for name, group in _group(runs).items():
        trained = [run for run in group if any(n == run.train_n for n, _ in run.cells)]
        for run in group:
            if run not in trained:
                warnings.warn(f"{run.run_dir}: {EVAL_FILE} has no rows at the training N={run.train_n}; "
                              "left out of table I (run `gbsrl evaluate` at that N)")
        if not trained:
            continue
        row: dict[str, Any] = {"config": name, "n_agents": trained[0].train_n, "n_seeds": len(trained)}
        for d in distances:
            cell = {}
            for column, source, _ in TABLE1_METRICS:
                values = [run.cells[(run.train_n, d)][source] for run in trained if (run.train_n, d) in run.cells]
                cell[f"{column}@{_distance_label(d)}"] = _mean(values)
            if 0 < sum((run.train_n, d) in run.cells for run in trained) < len(trained):
                warnings.warn(f"config {name!r}: not every seed was evaluated at arrival distance {d}; "
                              "that cell averages the seeds that were")
            row.update(cell)
        rows.append(row)
    return columns, rows


def table2_rows(runs: Sequence[EvaluatedRun]) -> tuple[list[str], list[dict[str, Any]]]:
    """Table II: one row per (config, N) at arrival distance 1.0 (or the config's largest).

    :param runs: evaluated runs (see :func:`read_evaluated_run`)
    :return: the column names and the rows, configs in input order, N ascending
    """
    columns = ["config", "n_agents", "arrival_distance", "n_seeds"] + [column for column, _, _ in TABLE2_METRICS]
    rows = []
    for name, group in _group(runs).items():
        distances = {d for run in group for _, d in run.cells}
        d = SCALABILITY_DISTANCE if SCALABILITY_DISTANCE in distances else max(distances)
        for n in sorted({n for run in group for n, dd in run.cells if dd == d}):
            rows.append({"config": name, "n_agents": n, "arrival_distance": d, **_aggregate(group, (n, d), TABLE2_METRICS)})
    return columns, rows


# --- output ------------------------------------------------------------------------------------
def _csv_cell(value: Any) -> str:
    """A CSV cell: floats to 10 significant digits (no ``0.9800000000000001``), nan as ``nan`` (like ``eval.csv``)."""
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.10g}"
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


def _percent(value: float) -> str:
    """``0.99`` -> ``99%`` (``-`` for nan)."""
    return "-" if math.isnan(value) else f"{100 * value:.0f}%"


def _steps(value: float) -> str:
    """``125.4`` -> ``125`` (``-`` for nan)."""
    return "-" if math.isnan(value) else f"{value:.0f}"


def _md_table(header: Sequence[str], body: Iterable[Sequence[str]]) -> list[str]:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return lines


def to_markdown(table1: tuple[list[str], list[dict]], table2: tuple[list[str], list[dict]], run_dirs: Sequence[Path]) -> str:
    """Render both tables like the paper: rates as ``99%``, steps rounded.

    :param table1: columns and rows from :func:`table1_rows`
    :param table2: columns and rows from :func:`table2_rows`
    :param run_dirs: the run dirs they were built from (listed at the end)
    :return: the Markdown text
    """
    columns1, rows1 = table1
    metric_columns = columns1[3:]
    titles = {prefix: title for prefix, _, title in TABLE1_METRICS}
    header1 = ["Config", "N", "Seeds"] + [f"{titles[c.split('@')[0]]} @ {c.split('@')[1]} m" for c in metric_columns]
    body1 = [[row["config"], str(row["n_agents"]), str(row["n_seeds"])]
             + [_steps(row[c]) if c.startswith("steps@") else _percent(row[c]) for c in metric_columns] for row in rows1]
    _, rows2 = table2
    header2 = ["Config", "N", "Arrival distance", "Seeds"] + [h for _, _, h in TABLE2_METRICS]
    body2 = [[row["config"], str(row["n_agents"]), f"{row['arrival_distance']:g} m", str(row["n_seeds"])]
             + [_percent(row[c]) for c, _, _ in TABLE2_METRICS] for row in rows2]
    lines = ["# Results", "",
             "## Table I: success, collisions and steps per arrival distance (training N, mean over seeds)", ""]
    lines += [*_md_table(header1, body1), "", "Steps: mean length of successful episodes.", ""]
    lines += ["## Table II: scalability in the number of robots N", ""]
    lines += [*_md_table(header2, body2), "", "Built by `gbsrl table` from: " + ", ".join(f"`{p}`" for p in run_dirs), ""]
    return "\n".join(lines)


TABLE_FILES = {"table1": "table1.csv", "table2": "table2.csv", "markdown": "tables.md"}
"""What :func:`build_tables` writes into its output folder."""


def output_paths(out_dir: str | Path) -> dict[str, Path]:
    """Where :func:`build_tables` writes, given the output folder.

    :param out_dir: a folder, e.g. ``results``
    :return: ``{"table1": out_dir/table1.csv, "table2": out_dir/table2.csv, "markdown": out_dir/tables.md}``
    :raises ValueError: when ``out_dir`` is an existing file
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--output {out_dir}: expected a folder for table1.csv, table2.csv and tables.md, got a file")
    return {key: out_dir / name for key, name in TABLE_FILES.items()}


def build_tables(run_dirs: Iterable[str | Path], out_dir: str | Path) -> dict[str, Path]:
    """Build the paper's Table I and Table II from evaluated run dirs.

    :param run_dirs: run dirs, each with ``config.yml`` and ``eval.csv``; their order is the row order
    :param out_dir: the folder for ``table1.csv``, ``table2.csv`` and ``tables.md`` (both tables in Markdown)
    :return: the written paths, keyed ``table1``, ``table2``, ``markdown``
    :raises FileNotFoundError: when a run dir, its ``config.yml`` or its ``eval.csv`` is missing
    :raises ValueError: for a missing column or a bad value (the message names the file)
    """
    paths = output_paths(out_dir)
    runs = drop_duplicate_runs([read_evaluated_run(run_dir) for run_dir in unique_run_dirs(run_dirs)])
    groups: dict[str, list[tuple[Path, dict]]] = {}
    for run in runs:
        groups.setdefault(run.name, []).append((run.run_dir, run.config))
    for group in groups.values():
        check_seed_group(group)  # only seeds of one configuration are averaged
    table1, table2 = table1_rows(runs), table2_rows(runs)
    texts = {
        "table1": to_csv(*table1),
        "table2": to_csv(*table2),
        "markdown": to_markdown(table1, table2, [run.run_dir for run in runs]),
    }
    return {key: atomic_write(paths[key], text) for key, text in texts.items()}
