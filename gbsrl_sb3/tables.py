"""The paper's result tables (Table I and Table II) as CSV and Markdown, from run dirs' ``eval.csv``.

``build_tables(run_dirs, "results/table1.csv")`` reads every run's ``eval.csv`` (written by
``gbsrl evaluate``: one row per (n_agents, arrival_distance)) and its ``config.yml``, averages
the runs of one config (same ``config`` name) over seeds, and writes

- ``table1.csv`` (Table I): one row per config at its *training* N (``env.n_agents`` in its
  ``config.yml``); columns ``config, n_agents, n_seeds`` then, for every arrival distance
  present (largest first), ``success@D, collisions@D, steps@D``;
- ``table1_scalability.csv`` (Table II): one row per (config, N) for every N evaluated, at
  arrival distance 1.0 where the config has it (else its largest); columns ``config, n_agents,
  arrival_distance, n_seeds, success, collisions, timeouts``;
- ``table1.md``: both tables rendered like the paper (``99%``, steps rounded).

Rates are fractions in [0, 1] in the CSVs and percentages in the Markdown. Aggregation over
seeds is the plain mean over the runs of a config that have the cell; ``steps`` (mean length of
*successful* episodes) ignores runs without any success (``nan``), and is ``nan`` when no run of
the config has one. Every file is written atomically (temporary file, then rename), and all
three are computed before the first is written, so a bad input leaves nothing behind.

The run-dir helpers :func:`read_run_config` and :func:`unique_run_dirs` are shared with
:mod:`gbsrl_sb3.plotting`; files are written with :func:`gbsrl_sb3.results.atomic_write`.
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

from gbsrl_sb3.dataclass_io import read_yaml_mapping
from gbsrl_sb3.results import atomic_write

EVAL_FILE = "eval.csv"
CONFIG_FILE = "config.yml"
#: eval.csv columns the tables need; ``seed``, ``episodes``, ``min_separation`` and
#: ``intervention_rate`` are read when present but not required.
EVAL_COLUMNS = ("config", "n_agents", "arrival_distance", "success_rate", "collision_rate", "timeout_rate", "avg_steps")
#: Table I metrics: (column prefix, eval.csv column, Markdown header)
TABLE1_METRICS = (("success", "success_rate", "Success ↑"), ("collisions", "collision_rate", "Collisions ↓"),
                  ("steps", "avg_steps", "Steps ↓"))
#: Table II metrics: (column, eval.csv column, Markdown header)
TABLE2_METRICS = (("success", "success_rate", "Success ↑"), ("collisions", "collision_rate", "Collisions ↓"),
                  ("timeouts", "timeout_rate", "Timeouts ↓"))
RATE_COLUMNS = ("success_rate", "collision_rate", "timeout_rate")
#: numeric eval.csv columns kept in :attr:`EvalRow.metrics` (other columns are ignored)
METRIC_COLUMNS = (*RATE_COLUMNS, "avg_steps", "episodes", "min_separation", "intervention_rate")
#: Table II is reported at this arrival distance when a config was evaluated there (paper: 1 m).
SCALABILITY_DISTANCE = 1.0


# --- run-dir helpers (shared with plotting) ---------------------------------------------------
def read_run_config(run_dir: str | Path) -> dict[str, Any]:
    """Read a run dir's ``config.yml`` and check that it names its config.

    :param run_dir: a run dir written by ``gbsrl train``
    :return: the resolved training config (a mapping with at least ``name``)
    :raises FileNotFoundError: when the run dir or its ``config.yml`` is missing
    :raises ValueError: when the file is not a YAML mapping with a string ``name``
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run dir")
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: no {CONFIG_FILE} (is this a run dir written by `gbsrl train`?)")
    data = read_yaml_mapping(path, CONFIG_FILE)
    if not isinstance(data.get("name"), str) or not data["name"]:
        raise ValueError(f"{path}: key 'name' must be a non-empty string (the config name), got {data.get('name')!r}")
    return data


def training_n_agents(config: dict[str, Any], run_dir: str | Path) -> int:
    """The number of robots a run was trained with (``env.n_agents`` of its ``config.yml``).

    :param config: the mapping returned by :func:`read_run_config`
    :param run_dir: the run dir, for the message
    :return: N at training time
    :raises ValueError: when ``env.n_agents`` is missing or not a positive integer
    """
    env = config.get("env")
    n = env.get("n_agents") if isinstance(env, dict) else None
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"{Path(run_dir) / CONFIG_FILE}: key 'env.n_agents' must be a positive integer, got {n!r}")
    return n


def unique_run_dirs(run_dirs: Iterable[str | Path]) -> list[Path]:
    """The run dirs in the given order, without repeats (a repeat is warned about and dropped).

    :param run_dirs: run dirs as given on the command line
    :return: distinct paths, first occurrence kept
    :raises ValueError: when no run dir is given
    """
    if isinstance(run_dirs, (str, Path)):
        run_dirs = [run_dirs]
    seen: dict[Path, Path] = {}
    for run_dir in map(Path, run_dirs):
        key = run_dir.resolve()
        if key in seen:
            warnings.warn(f"{run_dir}: run dir given twice; using it once")
            continue
        seen[key] = run_dir
    if not seen:
        raise ValueError("no run dirs given; pass at least one run dir written by `gbsrl train`")
    return list(seen.values())


# --- reading eval.csv --------------------------------------------------------------------------
@dataclass(frozen=True)
class EvalRow:
    """One row of a run's ``eval.csv``: the metrics at one (N, arrival distance)."""

    config: str
    """config name (``config`` column)"""
    n_agents: int
    """number of robots in the evaluation"""
    arrival_distance: float
    """arrival distance in metres (rounded to 6 decimals so equal values group together)"""
    metrics: dict[str, float]
    """``success_rate``, ``collision_rate``, ``timeout_rate``, ``avg_steps`` and those of the optional
    ``episodes``, ``min_separation``, ``intervention_rate`` that the file has"""


def _parse_float(text: str, where: str, column: str) -> float:
    """A float from a CSV cell (empty means nan), with an error naming file, line and column."""
    text = text.strip()
    if text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{where}: column {column!r}: expected a number, got {text!r}") from None


def _parse_eval_row(row: dict[str, str], where: str) -> EvalRow:
    """Convert and check one ``eval.csv`` row."""
    row = {column: text or "" for column, text in row.items() if column is not None}  # short rows: None cells
    metrics = {column: _parse_float(row[column], where, column) for column in METRIC_COLUMNS if column in row}
    for column in RATE_COLUMNS:
        value = metrics[column]
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{where}: column {column!r} must be a fraction in [0, 1], got {row[column]!r}")
    n = _parse_float(row["n_agents"], where, "n_agents")
    if not (n >= 1 and float(n).is_integer()):
        raise ValueError(f"{where}: column 'n_agents' must be a positive integer, got {row['n_agents']!r}")
    d = _parse_float(row["arrival_distance"], where, "arrival_distance")
    if not d > 0:
        raise ValueError(f"{where}: column 'arrival_distance' must be a positive number, got {row['arrival_distance']!r}")
    if not row["config"].strip():
        raise ValueError(f"{where}: column 'config' is empty")
    return EvalRow(config=row["config"].strip(), n_agents=int(n), arrival_distance=round(d, 6), metrics=metrics)


def read_eval(run_dir: str | Path) -> list[EvalRow]:
    """Read a run dir's ``eval.csv``.

    :param run_dir: a run dir evaluated by ``gbsrl evaluate``
    :return: its rows, in file order
    :raises FileNotFoundError: when ``eval.csv`` is missing
    :raises ValueError: for a missing column, a bad value, no rows, or a repeated (N, distance)
    """
    run_dir = Path(run_dir)
    path = run_dir / EVAL_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: no {EVAL_FILE} (run `gbsrl evaluate {run_dir}` first)")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        columns = reader.fieldnames or []
        missing = [c for c in EVAL_COLUMNS if c not in columns]
        if missing:
            found = ", ".join(columns) or "none"
            raise ValueError(f"{path}: missing column(s) {', '.join(map(repr, missing))} (found: {found})")
        rows = [_parse_eval_row(row, f"{path}, line {reader.line_num}") for row in reader]
    if not rows:
        raise ValueError(f"{path}: no rows (the evaluation wrote a header only)")
    seen = set()
    for row in rows:
        key = (row.n_agents, row.arrival_distance)
        if key in seen:
            raise ValueError(f"{path}: two rows for n_agents={key[0]}, arrival_distance={key[1]}; expected one per pair")
        seen.add(key)
    return rows


@dataclass
class EvaluatedRun:
    """One run dir's evaluation with what the tables need from its ``config.yml``."""

    run_dir: Path
    """the run dir"""
    name: str
    """config name used for grouping (``config`` column of ``eval.csv``)"""
    train_n: int
    """N at training time (``env.n_agents``)"""
    cells: dict[tuple[int, float], dict[str, float]]
    """metrics per (n_agents, arrival_distance)"""


def load_run(run_dir: str | Path) -> EvaluatedRun:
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
        warnings.warn(f"{run_dir}: {EVAL_FILE} says config {name!r} but {CONFIG_FILE} says {config['name']!r}; using {name!r}")
    return EvaluatedRun(run_dir, name, train_n, {(r.n_agents, r.arrival_distance): r.metrics for r in rows})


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

    :param runs: evaluated runs (see :func:`load_run`)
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

    :param runs: evaluated runs (see :func:`load_run`)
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


def output_paths(out: str | Path) -> dict[str, Path]:
    """Where :func:`build_tables` writes, given the Table I path.

    :param out: the Table I CSV path, e.g. ``results/table1.csv``
    :return: ``{"table1": .../table1.csv, "scalability": .../table1_scalability.csv, "markdown": .../table1.md}``
    :raises ValueError: when ``out`` does not end in ``.csv``
    """
    out = Path(out)
    if out.suffix.lower() != ".csv":
        raise ValueError(f"output {out}: expected a .csv file name (e.g. results/table1.csv)")
    return {"table1": out, "scalability": out.with_name(f"{out.stem}_scalability.csv"), "markdown": out.with_suffix(".md")}


def build_tables(run_dirs: Iterable[str | Path], out: str | Path) -> dict[str, Path]:
    """Build the paper's Table I and Table II from evaluated run dirs.

    :param run_dirs: run dirs, each with ``config.yml`` and ``eval.csv``; their order is the row order
    :param out: Table I CSV path; Table II goes to ``<stem>_scalability.csv`` and the Markdown of
        both to ``<stem>.md`` beside it
    :return: the written paths, keyed ``table1``, ``scalability``, ``markdown``
    :raises FileNotFoundError: when a run dir, its ``config.yml`` or its ``eval.csv`` is missing
    :raises ValueError: for a missing column or a bad value (the message names the file)
    """
    paths = output_paths(out)
    runs = [load_run(run_dir) for run_dir in unique_run_dirs(run_dirs)]
    table1, table2 = table1_rows(runs), table2_rows(runs)
    texts = {
        "table1": to_csv(*table1),
        "scalability": to_csv(*table2),
        "markdown": to_markdown(table1, table2, [run.run_dir for run in runs]),
    }
    return {key: atomic_write(paths[key], text) for key, text in texts.items()}
