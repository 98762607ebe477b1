"""The run dir: the one owner of its file names, CSV columns, readers and writers.

A run dir written by ``gbsrl train`` and ``gbsrl evaluate`` holds::

    config.yml            the resolved configuration (gbsrl_sb3.run.config.TrainConfig)
    meta.json             per training segment: command, commit, versions, machine, times
    monitor.csv           one row per world episode (MONITOR_COLUMNS), after a '#{json}' line
    progress.csv          SB3's logger (a resumed run keeps the earlier one as progress.<k>.csv)
    checkpoints/          model_<timesteps>.zip
    model.zip             the final model; with reward scaling its statistics ride inside the zip
                          (REWARD_STATS_ENTRY, plain arrays), so a model and its statistics are
                          written, and lost, together
    eval.csv              one row per (N, arrival distance) (records.EVAL_COLUMNS)
    eval_episodes.csv     one row per evaluation trial (records.EPISODE_COLUMNS)
    eval_noscreen.csv     the policy alone, without its screen (`gbsrl evaluate --no-screen`)

The model files are :mod:`gbsrl_sb3.store.models`' and the ``config.yml`` of earlier versions
:mod:`gbsrl_sb3.store.runconfig`'s; the columns of the evaluation's CSVs are declared in
:mod:`gbsrl_sb3.store.records`.

Every writer here is atomic (a temporary file in the same folder, then a rename), so a reader
never sees half a file and an interrupted write leaves the old file or none; the temporaries a
killed process leaves are removed by :func:`gbsrl_sb3.store.models.clean_leftovers` when the
run dir is next opened. Nothing here imports
SB3 or torch: the report layer reads run dirs through this module alone.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import math
import os
import re
import tempfile
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.store.records import EPISODES, METRICS, RATE_COLUMNS, TABLED

CONFIG_FILE = "config.yml"
META_FILE = "meta.json"
MONITOR_FILE = "monitor.csv"
PROGRESS_FILE = "progress.csv"
CHECKPOINT_DIR = "checkpoints"
MODEL_FILE = "model.zip"
EVAL_FILE = "eval.csv"
EVAL_EPISODES_FILE = "eval_episodes.csv"
NO_SCREEN = "noscreen"
"""The file-name part of an evaluation of the policy alone, without its screen (``gbsrl evaluate --no-screen``)."""
SCREEN_VARIANT = "screen-"
"""The start of the file-name part of an evaluation with another screen than the run's
(``gbsrl evaluate --screen-set``: ``eval_screen-liveness-escape.csv``); the tables leave such files out."""
GUIDE_VARIANT = "guide-"
"""The start of the file-name part of an evaluation with the map-based guide (``gbsrl evaluate --guide map``:
``eval_guide-map.csv``); the tables leave such files out, as they leave out another screen's."""
BEYOND = "beyond"
"""The file-name suffix of the evaluations beyond the training n_max (``eval_random_beyond.csv``,
read by :mod:`gbsrl_sb3.report.beyond`; the generalisation matrix leaves them out)."""
EVAL_NOSCREEN_FILE = f"eval_{NO_SCREEN}.csv"
"""The run's own evaluation of its policy without the screen."""
LOCK_FILE = ".lock"

MONITOR_COLUMNS = ("timesteps", "r", "l", "t", "outcome", "min_separation", "intervention_rate", "unverified")
"""Columns of ``monitor.csv``: SB3 timesteps (agent-steps) at the episode's end, team return,
length in env steps, wall seconds since the start, outcome, the smallest centre distance
between two robots (nan with one robot), the screen's intervention rate over the episode
(:func:`gbsrl_sb3.run.monitor.intervention_rate`; nan without a screen) and its moving
robot-steps whose executed action had h < 0 (``info["cblf_unverified"]``; nan without a screen;
files of 0.2 have no such column)."""
EVAL_REQUIRED = ("config", "n_agents", "arrival_distance", *(m.column for m in TABLED))
"""The ``eval.csv`` columns a table needs; the others (:data:`~gbsrl_sb3.store.records.EVAL_COLUMNS`)
are read when present (``width``, ``height`` and ``scenario`` are missing from files of 0.2)."""
EVAL_METRICS = (*(m.column for m in METRICS), EPISODES)
"""Numeric ``eval.csv`` columns kept in :attr:`EvalRow.metrics`."""


def write_csv(path: str | Path, rows: Iterable[dict], columns: Iterable[str]) -> Path:
    """Write dict rows as CSV, atomically.

    :param path: destination
    :param rows: one mapping per row
    :param columns: the header, in order
    :return: the path
    """
    rows, columns = list(rows), list(columns)

    def write(f: Any) -> None:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)

    return atomic_write(path, write)


def check_writable(*paths: str | Path) -> None:
    """Check, before a long computation, that files can be written where they will be: each
    one's folder is created if missing and a temporary file is made and removed there.

    :param paths: the files to be written
    :raises PermissionError: naming the path, when a folder cannot be made or written into
    """
    for path in map(Path, paths):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            os.close(fd)
            os.unlink(tmp)
        except OSError as err:
            raise PermissionError(f"{path}: cannot be written ({err.strerror or err}); "
                                  "choose another output or fix the folder's permissions") from None
        if path.exists() and not os.access(path, os.W_OK):
            raise PermissionError(f"{path}: exists and is read-only; choose another output")


def write_json(path: str | Path, data: Any) -> Path:
    """Write JSON (indented), atomically."""
    return atomic_write(path, json.dumps(data, indent=2))


def mark_eval_stale(run_dir: str | Path) -> list[Path]:
    """Rename ``eval.csv`` and ``eval_episodes.csv`` to ``*.stale.csv``: they describe a model that is being replaced.

    :return: the new paths of the files that were there
    """
    moved = []
    for name in (EVAL_FILE, EVAL_EPISODES_FILE):
        path = Path(run_dir) / name
        if path.exists():
            stale = path.with_name(path.name.replace(".csv", ".stale.csv"))
            os.replace(path, stale)
            moved.append(stale)
    return moved


class RunDirBusy(FileExistsError):
    """Another process owns the run dir."""


class RunDirLock:
    """Exclusive ownership of a run dir by one process, as a context manager.

    An advisory ``flock`` on ``<run_dir>/.lock``: the operating system releases it when the
    process ends, however it ends (a crash or ``kill -9`` leaves no stuck lock). The file holds the
    owner's pid, for the message another process gets.

    :param run_dir: the run dir (created if missing)
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self._fd: int | None = None

    def __enter__(self) -> RunDirLock:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        path = self.run_dir / LOCK_FILE
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirBusy(f"--run-dir: {self.run_dir} is in use by another process (pid {owner}); "
                             "wait for it to finish or choose another --run-dir") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def read_csv(path: str | Path) -> list[dict]:
    """Rows of a plain CSV file as dicts of strings.

    :param path: the file
    :return: its rows
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def split_monitor(text: str, path: str | Path, strict: bool = True) -> tuple[dict[str, Any], str]:
    """Split the text of a ``monitor.csv`` into the JSON metadata of its ``#`` first line and the CSV after it.

    :param text: the whole file
    :param path: the file, for messages
    :param strict: a missing or unreadable metadata line is a ``ValueError``; when False, a
        missing line gives empty metadata, an unreadable one is dropped with a warning
    :return: the metadata (a mapping) and the CSV text (header, then one row per episode)
    """
    first, _, rest = text.partition("\n")
    if not first.startswith("#"):
        if strict:
            raise ValueError(f"{path}: the first line should be '#' followed by JSON metadata")
        return {}, text
    try:
        meta = json.loads(first[1:])
    except json.JSONDecodeError as err:
        meta, reason = None, f"not JSON ({err})"
    else:
        reason = f"JSON {type(meta).__name__}, not an object"
    if not isinstance(meta, dict):
        if strict:
            raise ValueError(f"{path}: the first line should be '#' followed by JSON metadata; it is {reason}")
        warnings.warn(f"{path}: first line is a comment but not JSON metadata; ignoring it")
        meta = {}
    return meta, rest


@dataclass
class MonitorRows:
    """The raw content of a ``monitor.csv``: metadata, header and complete rows (strings)."""

    path: Path
    """the file"""
    metadata: dict[str, Any]
    """the JSON of the ``#`` first line (empty when there is none and reading was lenient)"""
    header: list[str]
    """the CSV header"""
    rows: list[list[str]]
    """the complete rows, in file order; an incomplete last row (a kill, or training writing it) is dropped"""

    def dicts(self) -> list[dict[str, str]]:
        """The rows as mappings of column to text."""
        return [dict(zip(self.header, row)) for row in self.rows]


def _complete_rows(table: list[list[str]], path: Path) -> list[list[str]]:
    """The data rows of a CSV table with as many fields as its header; a short or long last row
    (a kill while it was written) is dropped with a warning, such a row anywhere else is an error."""
    header, rows = table[0], table[1:]
    for k, row in enumerate(rows):
        if len(row) != len(header):
            if k == len(rows) - 1:
                warnings.warn(f"{path}: dropping an incomplete last row ({len(row)} fields, header has {len(header)}); "
                              "was training killed or still writing it?")
                return rows[:-1]
            raise ValueError(f"{path}, data row {k + 1}: {len(row)} fields, header has {len(header)}")
    return rows


PROGRESS_TIMESTEPS = "time/total_timesteps"
"""The column of SB3's ``progress.csv`` that counts agent-steps."""


def progress_files(run_dir: str | Path) -> list[Path]:
    """SB3's logs of a run's training segments, oldest first: ``progress.1.csv``, ``progress.2.csv``, ..., ``progress.csv``."""
    run_dir = Path(run_dir)
    older = sorted((int(m.group(1)), p) for p in run_dir.glob("progress.*.csv")
                   if (m := re.fullmatch(r"progress\.(\d+)\.csv", p.name)))
    current = [run_dir / PROGRESS_FILE] if (run_dir / PROGRESS_FILE).is_file() else []
    return [p for _, p in older] + current


def read_progress(run_dir: str | Path) -> list[dict[str, str]]:
    """SB3's progress log of a run as one history: every segment's rows, oldest first.

    A resumed segment starts from a saved model, so the rows that the segment before it logged
    past that point describe updates that were thrown away; they are left out here (the files
    keep them). Resume points are read from ``meta.json``. A cut last row of a file is dropped
    with a warning.

    :param run_dir: a run dir
    :return: the rows, as mappings of column to text
    :raises FileNotFoundError: when the run dir has no ``progress.csv``
    """
    run_dir = Path(run_dir)
    files = progress_files(run_dir)
    if not files:
        raise FileNotFoundError(f"{run_dir}: no {PROGRESS_FILE} (written by `gbsrl train` once training starts)")
    meta = run_dir / META_FILE
    segments = json.loads(meta.read_text()).get("segments", []) if meta.is_file() else []
    starts = [s.get("resumed_from") for s in segments[1:]][-len(files) + 1:] if len(files) > 1 else []
    out: list[dict[str, str]] = []
    for k, path in enumerate(files):
        table = [row for row in csv.reader(io.StringIO(path.read_text())) if row]
        if not table:
            continue
        header = table[0]
        rows = [dict(zip(header, row)) for row in _complete_rows(table, path)]
        end = starts[k] if k < len(starts) and starts[k] is not None else None
        if end is not None and PROGRESS_TIMESTEPS in header:
            rows = [r for r in rows if r[PROGRESS_TIMESTEPS] == "" or float(r[PROGRESS_TIMESTEPS]) <= end]
        out += rows
    return out


def read_monitor_rows(path: str | Path, strict: bool = True) -> MonitorRows:
    """Read a ``monitor.csv`` written by :class:`gbsrl_sb3.run.monitor.WorldMonitor`: the one parser of the format.

    A last row with the wrong number of fields (cut short by a kill, or being written) is
    dropped with a warning; such a row anywhere else is an error.

    :param path: the file
    :param strict: the ``#{json}`` first line must be there (see :func:`split_monitor`)
    :return: metadata, header and complete rows
    :raises FileNotFoundError: when there is no such file
    :raises ValueError: for a missing header or a malformed row before the last
    """
    path = Path(path)
    if not path.is_file():
        where = f"{path.parent}: no such run dir" if not path.parent.is_dir() else f"{path.parent}: no {path.name}"
        raise FileNotFoundError(f"{where} (written by `gbsrl train` once training starts)")
    metadata, text = split_monitor(path.read_text(), path, strict=strict)
    table = [row for row in csv.reader(io.StringIO(text)) if row]
    if not table:
        raise ValueError(f"{path}: empty monitor (no CSV header, no episodes); has training started?")
    header = [c.strip() for c in table[0]]
    return MonitorRows(path, metadata, header, _complete_rows(table, path))


@dataclass
class Monitor:
    """A run's ``monitor.csv`` as typed columns: one entry per world episode, sorted by ``timesteps``."""

    run_dir: Path
    """the run dir it was read from"""
    metadata: dict[str, Any]
    """the JSON of the ``#`` comment line (empty when there is none)"""
    columns: dict[str, np.ndarray]
    """numeric columns as float arrays ``[E]``; ``outcome`` as a string array ``[E]``"""

    def __len__(self) -> int:
        return len(next(iter(self.columns.values())))


FINITE_MONITOR_COLUMNS = frozenset({"timesteps", "r"})
"""Monitor columns that must hold finite numbers (``min_separation`` may be inf, ``intervention_rate`` nan)."""


def read_monitor(run_dir: str | Path, columns: tuple[str, ...] = ("timesteps", "r", "outcome")) -> Monitor:
    """A run dir's ``monitor.csv`` as typed columns (for curves), read leniently
    (no metadata line needed; see :func:`read_monitor_rows`).

    :param run_dir: a run dir written by ``gbsrl train``
    :param columns: the columns that must be present; ``outcome`` is kept as strings, the others as floats
    :return: the episodes, sorted by ``timesteps`` (stable)
    :raises FileNotFoundError: when the run dir or its ``monitor.csv`` is missing
    :raises ValueError: when the file has no header, no episodes, misses a column or holds a bad value
    """
    run_dir = Path(run_dir)
    raw = read_monitor_rows(run_dir / MONITOR_FILE, strict=False)
    path = raw.path
    missing = [c for c in columns if c not in raw.header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(map(repr, missing))} (found: {', '.join(raw.header)})")
    if not raw.rows:
        raise ValueError(f"{path}: no episodes yet (header only); has training finished an episode?")
    arrays = {}
    for c in columns:
        i = raw.header.index(c)
        cells = [row[i].strip() for row in raw.rows]
        if c == "outcome":
            arrays[c] = np.asarray(cells, dtype=str)
            continue
        arrays[c] = np.asarray([_parse_float(x, f"{path}, data row {k + 1}", c) for k, x in enumerate(cells)])
    for column in FINITE_MONITOR_COLUMNS.intersection(arrays):
        bad = np.flatnonzero(~np.isfinite(arrays[column]))
        if bad.size:
            raise ValueError(f"{path}, data row {bad[0] + 1}: column {column!r} must be a finite number")
    if "timesteps" in arrays:
        order = np.argsort(arrays["timesteps"], kind="stable")
        arrays = {c: v[order] for c, v in arrays.items()}
    return Monitor(run_dir, raw.metadata, arrays)


@dataclass(frozen=True)
class EvalRow:
    """One row of a run's ``eval.csv``: the metrics at one (N, arrival distance)."""

    config: str
    """config name (``config`` column)"""
    seed: int | None
    """the training seed (``seed`` column; None when the file has none)"""
    n_agents: int
    """number of robots in the evaluation"""
    arrival_distance: float
    """arrival distance in metres (rounded to 6 decimals so equal values group together)"""
    metrics: dict[str, float]
    """``success_rate``, ``collision_rate``, ``timeout_rate``, ``avg_steps`` and those of the optional
    ``episodes``, ``min_separation``, ``intervention_rate`` that the file has"""
    scenario: str = ""
    """the scenario evaluated on (``scenario`` column; "" in files written before 0.3)"""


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
    """Convert and check one ``eval.csv`` row (a row with more or fewer fields than the header is an error)."""
    fields = sum(v is not None for k, v in row.items() if k is not None) + len(row.get(None) or ())
    if None in row or None in row.values():  # DictReader: extra fields under None, missing ones as None
        raise ValueError(f"{where}: {fields} fields, the header has {len(row) - (None in row)}: a cut or mangled row "
                         "(was the file copied while being written?); re-run `gbsrl evaluate` for it")
    row = dict(row)
    metrics = {column: _parse_float(row[column], where, column) for column in EVAL_METRICS if column in row}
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
    seed = _parse_float(row["seed"], where, "seed") if row.get("seed", "").strip() else None
    if seed is not None and not float(seed).is_integer():
        raise ValueError(f"{where}: column 'seed' must be an integer, got {row['seed']!r}")
    return EvalRow(config=row["config"].strip(), seed=None if seed is None else int(seed), n_agents=int(n),
                   arrival_distance=round(d, 6), metrics=metrics, scenario=row.get("scenario", "").strip())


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
    return read_eval_file(path)


def read_eval_file(path: str | Path) -> list[EvalRow]:
    """Read one file in the format of ``eval.csv`` (any ``eval_*.csv`` that ``gbsrl evaluate`` writes).

    :param path: the file
    :return: its rows, in file order
    :raises ValueError: for a missing column, a bad value, no rows, or a repeated (scenario, N, distance)
    """
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        columns = reader.fieldnames or []
        missing = [c for c in EVAL_REQUIRED if c not in columns]
        if missing:
            found = ", ".join(columns) or "none"
            raise ValueError(f"{path}: missing column(s) {', '.join(map(repr, missing))} (found: {found})")
        rows = [_parse_eval_row(row, f"{path}, line {reader.line_num}") for row in reader]
    if not rows:
        raise ValueError(f"{path}: no rows (the evaluation wrote a header only)")
    seen = set()
    for row in rows:
        key = (row.scenario, row.n_agents, row.arrival_distance)
        if key in seen:
            raise ValueError(f"{path}: two rows for n_agents={key[1]}, arrival_distance={key[2]}; expected one per pair")
        seen.add(key)
    return rows


def read_scenario_evals(run_dir: str | Path, unscreened: bool = False) -> list[EvalRow]:
    """Every row, of every scenario, of a run dir's evaluations on named scenarios: the files
    ``eval_<scenario>.csv`` that ``gbsrl evaluate --scenario`` writes (rows with a ``scenario``),
    the run's own ``eval.csv`` included when it names its scenario. Checkpoint, ir-sim, other-screen
    and guided evaluations are left out.

    :param run_dir: a run dir
    :param unscreened: read the evaluations of the policy without its screen (``--no-screen``:
        ``eval_<scenario>_noscreen.csv``, ``eval_noscreen.csv``) instead of the screened ones
    :return: the rows (empty when the run has none)
    """
    run_dir = Path(run_dir)
    rows, seen = [], set()
    for path in sorted(run_dir.glob("eval*.csv")):
        stem = path.stem
        if (stem.endswith("_episodes") or stem.endswith(f"_{NO_SCREEN}") != unscreened
                or "_model_" in f"_{stem}_" or "_irsim" in stem or f"_{SCREEN_VARIANT}" in stem or f"_{GUIDE_VARIANT}" in stem
                or stem.endswith(f"_{BEYOND}")):
            continue
        for row in read_eval_file(path):
            key = (row.scenario, row.n_agents, row.arrival_distance)
            if row.scenario and key not in seen:
                seen.add(key)
                rows.append(row)
    return rows
