"""Sweeps: every (config, seed) trained, evaluated and tabled as one Ray task each.

``sweep(SweepSpec([Path("zoo/ours.yml"), Path("zoo/mappo.yml")], seeds=[0, 1, 2]))`` runs each
(config, seed) as a Ray remote task on a local Ray instance (started here, one CPU slot per core)
or, with ``address``, on an existing cluster. A task trains into the run dir ``gbsrl train`` would
use (``<runs_root>/<name>/seed<seed>``, the name carrying the ``--set`` overrides, see
:func:`gbsrl_sb3.run.config.override_name`), then evaluates it with the evaluation protocol
(:func:`gbsrl_sb3.run.evaluate.evaluate_run`, the same shared trial seeds as ``gbsrl evaluate``).
Tasks write into their own run dir only; the driver waits with ``ray.wait``, reports each task
as it starts (``on_start``: the tasks tell a small Ray actor, :class:`StartLog`) and as it ends
(``progress``), says every ``status_every`` seconds what is done, running and waiting
(``on_status``, :class:`SweepStatus`), and at the end builds the tables of the evaluated runs (``make_tables``, e.g.
:func:`gbsrl_sb3.report.tables.build_tables`, given by the caller because the report layer sits
above this one) and writes ``sweep.csv`` (one row per task) beside them.

Resume semantics (a sweep is meant to be run again until it has nothing left to do):

- a run dir whose ``model.zip`` has reached ``n_timesteps`` and whose ``config.yml`` equals the
  requested configuration is *skipped*; its evaluation is skipped too when ``eval.csv`` is newer
  than the model and holds exactly the requested cells and episodes;
- a run dir with checkpoints (or an interrupted ``model.zip``) and no finished model is
  *resumed* from its newest loadable state (``train(..., resume=True)``); so is a finished run
  whose requested ``n_timesteps`` is larger;
- a run dir whose ``config.yml`` differs from the requested one in anything else (or asks for a
  smaller budget) is left untouched and its task *failed*, naming the keys; so is a run dir
  another process owns (:class:`~gbsrl_sb3.store.rundir.RunDirBusy`). Neither is retried;
- any other exception in a task, and a worker process that dies (killed, out of memory, a lost
  node), is retried by Ray up to ``max_retries`` times (``retry_exceptions=True``); the retry
  finds the checkpoints and resumes. A task still failing after its retries is reported as
  *failed* with its error; the other tasks go on, and :attr:`SweepResult.failed` (the CLI's exit
  status) says failures happened;
- a config that does not load (a bad key, a missing file) is a failed task of its own, reported
  before any training starts; it never reaches Ray.

Threads: each task sets ``torch.set_num_threads(threads_per_task)`` (and ``OMP_NUM_THREADS`` /
``MKL_NUM_THREADS``) before it trains, and reserves ``cpus_per_task`` Ray CPUs (default: as many
as its threads), so a local sweep runs ``cores // cpus_per_task`` tasks at once. The default,
:data:`DEFAULT_THREADS_PER_TASK` = 1 (two one-thread tasks side by side rather than one task with
two threads), is what ``results/sweep_threads.md`` measured on the project's 2-core machine.

Ray's lifetime: when the sweep starts Ray itself (``ray.is_initialized()`` was False) it shuts
it down at the end, whatever happened, so a command-line sweep leaves no Ray processes behind
(on a cluster this only disconnects the driver). When Ray was already initialised (a notebook,
the tests) the caller's instance is used as it is and left running. A cluster address where
nothing accepts a connection within :data:`~gbsrl_sb3.run.ray_cluster.CONNECT_TIMEOUT_S` seconds is a
``ConnectionError`` naming it (:func:`~gbsrl_sb3.run.ray_cluster.wait_for_address`), before ``ray.init`` is asked.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gbsrl_sb3.run.config import TrainConfig, load_config, override_name, read_run_config_file
from gbsrl_sb3.run.ray_cluster import connect_ray
from gbsrl_sb3.store.diff import config_differences, show_differences
from gbsrl_sb3.store.models import holds_a_run, model_timesteps
from gbsrl_sb3.store.runconfig import LOGGING_KEYS
from gbsrl_sb3.store.rundir import CONFIG_FILE, EVAL_FILE, META_FILE, MODEL_FILE, RunDirBusy, read_eval_file, write_csv

DEFAULT_THREADS_PER_TASK = 1
"""Torch threads per task by default: measured on 2 cores in ``results/sweep_threads.md``."""

SKIPPED, TRAINED, RESUMED, FAILED = "skipped", "trained", "resumed", "failed"
"""A task's status: its run was finished already / trained from scratch / continued from a
checkpoint (or a larger budget) / failed (see :attr:`TaskResult.error`)."""
EVALUATED, EVAL_UP_TO_DATE, EVAL_OFF = "evaluated", "up to date", "off"
"""A task's evaluation: written now / ``eval.csv`` already held the requested protocol / not asked for."""

SUMMARY_FILE = "sweep.csv"
"""The sweep's summary, one row per task, written beside the tables."""
SUMMARY_COLUMNS = ("config", "name", "seed", "status", "evaluation", "timesteps", "resumed_from",
                   "learn_steps_per_s", "train_s", "eval_s", "wall_s", "host", "run_dir", "error")
OLD_SUMMARY_COLUMNS = {"steps_per_s": "learn_steps_per_s"}
"""Columns that earlier versions wrote into ``sweep.csv`` under another name (:func:`read_summary` renames them)."""
STATUS_EVERY_S = 60.0
"""Seconds between two status lines of a sweep (:class:`SweepStatus`) by default."""

MakeTables = Callable[[list[Path], Path], dict[str, Path]]
"""Builds tables from evaluated run dirs into a folder (:func:`gbsrl_sb3.report.tables.build_tables`)."""
CallbackFactory = Callable[[TrainConfig, Path], Any]
"""Builds extra SB3 callbacks of a task's training from its config and run dir (run in the worker)."""


class RunDirConflict(ValueError):
    """A run dir holds a run of another configuration than the sweep asks for; nothing is overwritten."""


# --- specifications ------------------------------------------------------------------------------
@dataclass
class EvalSpec:
    """The evaluation protocol of a sweep's runs (:func:`gbsrl_sb3.run.evaluate.evaluate_run`)."""

    episodes: int = 100
    """trials per (N, arrival distance), on the shared seeds ``EVAL_SEED_BASE + k``"""
    arrivals: tuple[float, ...] = (1.0, 0.8, 0.3)
    """arrival distances in metres"""
    n_agents: tuple[int, ...] | None = None
    """robot counts; None = each run's training N"""
    scenarios: tuple[str, ...] = ()
    """scenarios to evaluate every run on as well, each into ``eval_<scenario>.csv`` at its own N
    (``gbsrl evaluate --scenario``): the generalisation matrix of ``gbsrl table``"""

    def __post_init__(self) -> None:
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or self.episodes < 1:
            raise ValueError(f"--episodes: must be an integer >= 1, got {self.episodes!r}")
        self.arrivals = tuple(float(d) for d in self.arrivals)
        if not self.arrivals or not all(math.isfinite(d) and d > 0 for d in self.arrivals):
            raise ValueError(f"--arrival: expected one or more distances > 0 (metres), got {list(self.arrivals)}")
        if self.n_agents is not None:
            self.n_agents = tuple(int(n) for n in self.n_agents)
            if not self.n_agents or min(self.n_agents) < 1:
                raise ValueError(f"--n-agents: expected one or more robot counts >= 1, got {list(self.n_agents)}")
        self.scenarios = tuple(str(s) for s in self.scenarios)


@dataclass
class SweepSpec:
    """What a sweep runs: every config with every seed, and what it does with the runs."""

    configs: list[Path]
    """zoo config files"""
    seeds: list[int]
    """training seeds (:func:`parse_seeds` reads ``0-4``, ``0,2,5``, ``3``)"""
    runs_root: Path = Path("runs")
    """run dirs go to ``<runs_root>/<name>/seed<seed>``, as ``gbsrl train`` names them"""
    sets: list[str] = field(default_factory=list)
    """``KEY=VALUE`` overrides of every config (they enter the run's name, as with ``gbsrl train --set``)"""
    timesteps: int | None = None
    """override ``n_timesteps`` of every config (not in the name)"""
    threads_per_task: int = DEFAULT_THREADS_PER_TASK
    """torch (OMP / MKL) threads of each task"""
    cpus_per_task: float | None = None
    """Ray CPUs each task reserves; None = ``threads_per_task``"""
    gpus_per_task: float = 0.0
    """Ray GPUs each task reserves (for configs with ``device: cuda``)"""
    max_retries: int = 2
    """Ray retries of a task that raised or whose worker died"""
    evaluate: EvalSpec | None = field(default_factory=EvalSpec)
    """the evaluation after training; None = train only (then no tables)"""
    tables_out: Path | None = None
    """folder of the tables and ``sweep.csv``; None = neither"""

    def __post_init__(self) -> None:
        self.configs = [Path(c) for c in self.configs]
        self.seeds = [int(s) for s in self.seeds]
        self.runs_root = Path(self.runs_root)
        self.sets = list(self.sets)
        if self.tables_out is not None:
            self.tables_out = Path(self.tables_out)
        if not self.configs:
            raise ValueError("configs: give at least one zoo config file, e.g. zoo/ours.yml")
        if not self.seeds:
            raise ValueError("--seeds: give at least one seed, e.g. 0-4")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"--seeds: a seed is repeated in {self.seeds}")
        if self.timesteps is not None and self.timesteps < 1:
            raise ValueError(f"--timesteps: must be >= 1, got {self.timesteps}")
        if self.threads_per_task < 1:
            raise ValueError(f"--threads-per-task: must be >= 1, got {self.threads_per_task}")
        if self.cpus_per_task is not None and not self.cpus_per_task > 0:
            raise ValueError(f"--cpus-per-task: must be > 0, got {self.cpus_per_task}")
        if self.gpus_per_task < 0:
            raise ValueError(f"--gpus-per-task: must be >= 0, got {self.gpus_per_task}")
        if self.max_retries < 0:
            raise ValueError(f"--max-retries: must be >= 0, got {self.max_retries}")

    @property
    def cpus(self) -> float:
        """The Ray CPUs each task reserves."""
        return float(self.threads_per_task if self.cpus_per_task is None else self.cpus_per_task)


def parse_seeds(text: str) -> list[int]:
    """The seeds of ``--seeds``: ``3``, ``0-4`` (both ends included), ``0,2,5``, or a mix (``0-2,7``).

    :param text: the argument
    :return: the seeds, in the order given
    :raises ValueError: naming the argument and the accepted forms
    """
    forms = "expected seeds like 3, 0-4 or 0,2,5 (integers >= 0)"
    seeds: list[int] = []
    for part in str(text).split(","):
        low, dash, high = part.strip().partition("-")
        if not low.isdigit() or (dash and not high.isdigit()):
            raise ValueError(f"--seeds {text!r}: {part.strip()!r} is not a seed or a range; {forms}")
        first, last = int(low), int(high) if dash else int(low)
        if last < first:
            raise ValueError(f"--seeds {text!r}: range {part.strip()!r} ends before it starts; write {last}-{first}")
        seeds += range(first, last + 1)
    repeated = sorted({s for s in seeds if seeds.count(s) > 1})
    if repeated:
        raise ValueError(f"--seeds {text!r}: seed(s) {repeated} given twice")
    return seeds


# --- tasks and their results ---------------------------------------------------------------------
@dataclass
class TaskSpec:
    """One (config, seed) of a sweep, as a worker receives it."""

    config: str
    """the config file as given"""
    seed: int
    """the training seed"""
    cfg: TrainConfig
    """the configuration, loaded and validated by the driver (named as ``gbsrl train`` names it)"""
    run_dir: Path
    """its run dir (absolute: workers may run elsewhere)"""
    threads: int = DEFAULT_THREADS_PER_TASK
    """torch threads"""
    evaluate: EvalSpec | None = None
    """the evaluation after training"""
    command: str = ""
    """recorded in ``meta.json``"""
    callback: CallbackFactory | None = None
    """extra SB3 callbacks of the training (tests inject failures with it)"""


@dataclass
class TaskResult:
    """What happened to one (config, seed)."""

    config: str
    """the config file as given"""
    name: str
    """the run's name (the config's file stem when the config did not load)"""
    seed: int
    """the training seed"""
    run_dir: Path | None
    """its run dir (None when the config did not load)"""
    status: str
    """:data:`SKIPPED`, :data:`TRAINED`, :data:`RESUMED` or :data:`FAILED`"""
    evaluation: str | None = None
    """:data:`EVALUATED`, :data:`EVAL_UP_TO_DATE` or :data:`EVAL_OFF` (None when failed)"""
    timesteps: int | None = None
    """timesteps of the final model"""
    resumed_from: int | None = None
    """the timesteps training continued from (a resumed task)"""
    learn_steps_per_s: float | None = None
    """agent-steps per second of SB3's ``learn`` in this task: the timesteps trained in its last
    segment over that segment's ``wall_seconds`` in ``meta.json`` (rollouts, updates and
    checkpoints; not building the env and model, nor the evaluation, which ``train_s`` and
    ``wall_s`` include), so not ``timesteps / train_s``. None when nothing was trained"""
    train_s: float = 0.0
    """seconds in ``train()`` (the last attempt): building the env and model, then learning"""
    eval_s: float = 0.0
    """seconds evaluating"""
    wall_s: float | None = None
    """seconds of the task's last attempt in its worker; for a failed task, seconds from the sweep's start"""
    host: str = ""
    """the machine that ran it"""
    error: str | None = None
    """why it failed"""

    @property
    def steps_per_s(self) -> float | None:
        """The old name of :attr:`learn_steps_per_s`."""
        return self.learn_steps_per_s

    def row(self) -> dict[str, Any]:
        """The task as a ``sweep.csv`` row."""
        return {**dataclasses.asdict(self), "run_dir": str(self.run_dir or ""), "error": self.error or ""}


def read_summary(path: str | Path) -> list[dict[str, str]]:
    """The rows of a ``sweep.csv``, columns of older versions under their current names
    (:data:`OLD_SUMMARY_COLUMNS`: ``steps_per_s`` is ``learn_steps_per_s``).

    :param path: the file
    :raises FileNotFoundError: when it does not exist
    """
    from gbsrl_sb3.store.rundir import read_csv

    return [{OLD_SUMMARY_COLUMNS.get(k, k): v for k, v in row.items()} for row in read_csv(path)]


@dataclass
class SweepStatus:
    """Where a sweep stands, for its periodic status line."""

    total: int
    """tasks of the sweep"""
    done: int
    """tasks ended (failed ones included)"""
    failed: int
    """tasks ended as failed"""
    running: list[tuple[str, float]]
    """``name seed S`` and seconds since it started, of every task running"""
    waiting: int
    """tasks not started yet (as far as the driver has heard)"""
    elapsed_s: float
    """seconds since the sweep started"""


@dataclass
class SweepResult:
    """The outcome of a sweep."""

    tasks: list[TaskResult]
    """one per (config, seed), in the order they ended"""
    tables: dict[str, Path] = field(default_factory=dict)
    """the files ``make_tables`` wrote"""
    tables_error: str | None = None
    """why the tables could not be built"""
    summary: Path | None = None
    """``sweep.csv``"""
    wall_s: float = 0.0
    """seconds of the whole sweep"""

    @property
    def failed(self) -> list[TaskResult]:
        """The failed tasks."""
        return [t for t in self.tasks if t.status == FAILED]

    @property
    def ok(self) -> bool:
        """Every task succeeded and the tables (if asked for) were built."""
        return not self.failed and self.tables_error is None


def load_tasks(spec: SweepSpec, command: str = "", callback: CallbackFactory | None = None
               ) -> tuple[list[TaskSpec], list[TaskResult]]:
    """Load every (config, seed) of a sweep, as ``gbsrl train CONFIG --seed S --set ...`` would.

    :param spec: the sweep
    :param command: the sweep's command line, recorded in each run's ``meta.json``
    :param callback: extra SB3 callbacks of every training
    :return: the tasks to run, and the failed results of those whose config does not load
    :raises ValueError: when two (config, seed) would share a run dir
    """
    tasks, failed, owners = [], [], {}
    for config in spec.configs:
        for seed in spec.seeds:
            try:
                task = _load_task(spec, config, seed, command, callback)
            except (ValueError, TypeError, FileNotFoundError) as err:
                failed.append(TaskResult(str(config), config.stem, seed, None, FAILED, error=f"{type(err).__name__}: {err}"))
                continue
            other = owners.setdefault(task.run_dir, task)
            if other is not task:
                raise ValueError(f"{other.config} and {task.config} both train {task.run_dir} (name {task.cfg.name!r}, "
                                 f"seed {seed}); give one of them another name (name: in the file)")
            tasks.append(task)
    return tasks, failed


def _load_task(spec: SweepSpec, config: Path, seed: int, command: str, callback: CallbackFactory | None) -> TaskSpec:
    """One (config, seed) loaded and named."""
    overrides = [*spec.sets, *([f"n_timesteps={spec.timesteps}"] if spec.timesteps else []), f"seed={seed}"]
    cfg = load_config(config, overrides)
    if cfg.device.startswith("cuda") and not spec.gpus_per_task:
        raise ValueError(f"{config}: device: {cfg.device!r} trains on a GPU, but the sweep's tasks reserve none "
                         "(Ray would place them on any node and not count the GPU); pass --gpus-per-task 1 (or a "
                         "fraction to share one), or --set device=auto")
    name = override_name(cfg.name, spec.sets)
    cfg = dataclasses.replace(cfg, name=name)
    run_dir = (spec.runs_root / name / f"seed{seed}").resolve()
    what = f"{command or ' '.join(sys.argv)} [task {config} seed {seed}]"
    return TaskSpec(str(config), seed, cfg, run_dir, spec.threads_per_task, spec.evaluate, what, callback)


# --- the worker side -----------------------------------------------------------------------------
def run_state(cfg: TrainConfig, run_dir: Path) -> str:
    """What a task has to do with its run dir: ``"new"``, ``"resume"`` or ``"finished"``.

    :param cfg: the requested configuration
    :param run_dir: the run dir
    :return: the state
    :raises RunDirConflict: when the run dir holds a run of another configuration (keys named)
    """
    if not holds_a_run(run_dir):
        return "new"
    if not (run_dir / CONFIG_FILE).is_file():
        raise RunDirConflict(f"{run_dir}: holds checkpoints or a model but no {CONFIG_FILE}; cannot tell whether it "
                             "is this configuration's run; move it away or choose another --runs-root")
    saved, now = read_run_config_file(run_dir / CONFIG_FILE).to_dict(), cfg.to_dict()
    changed = config_differences(saved, now, allow=("n_timesteps", *LOGGING_KEYS))
    if changed:
        raise RunDirConflict(f"{run_dir}: holds a run of another configuration: {show_differences(saved, now, changed)}"
                             "; left untouched. Move it away, or give the sweep "
                             "another --runs-root or the config another name")
    if now["n_timesteps"] < saved["n_timesteps"]:
        raise RunDirConflict(f"{run_dir}: trained with n_timesteps={saved['n_timesteps']}, the sweep asks for "
                             f"{now['n_timesteps']}; left untouched (a sweep never shortens a run)")
    final = run_dir / MODEL_FILE
    if final.is_file() and now["n_timesteps"] == saved["n_timesteps"] and _timesteps(final) >= cfg.n_timesteps:
        return "finished"
    return "resume"


def _timesteps(path: Path) -> int:
    """A model's timesteps, -1 for an unreadable one (it is then resumed, from its checkpoints)."""
    try:
        return model_timesteps(path)
    except ValueError:
        return -1


def set_threads(threads: int) -> None:
    """Limit torch, OpenMP and MKL to ``threads`` threads in this process.

    :param threads: the thread count
    """
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(threads)
    import torch

    torch.set_num_threads(threads)


def run_task(task: TaskSpec) -> TaskResult:
    """A sweep task (the body of the Ray task; callable without Ray): train or resume or skip, then evaluate.

    A run dir of another configuration or owned by another process gives a failed result (not an
    exception: retrying would not help); anything else raises, and Ray retries the task.

    :param task: the task
    :return: its result
    """
    t0 = time.time()
    set_threads(task.threads)
    result = TaskResult(task.config, task.cfg.name, task.seed, task.run_dir, FAILED, host=socket.gethostname())
    try:
        state = run_state(task.cfg, task.run_dir)
        if state == "finished":
            result.status = SKIPPED
        else:
            _train(task, state == "resume", result)
    except (RunDirConflict, RunDirBusy) as err:
        result.error, result.wall_s = f"{type(err).__name__}: {err}", round(time.time() - t0, 1)
        return result
    result.timesteps = model_timesteps(task.run_dir / MODEL_FILE)
    result.evaluation = _evaluate(task, result)
    result.wall_s = round(time.time() - t0, 1)
    return result


def _train(task: TaskSpec, resume: bool, result: TaskResult) -> None:
    """Train the task's run (from scratch or resumed) and fill the result's training fields."""
    from gbsrl_sb3.run.train import train

    t0 = time.time()
    callback = task.callback(task.cfg, task.run_dir) if task.callback is not None else None
    train(task.cfg, task.run_dir, resume=resume, progress_bar=False, command=task.command, log_every=60.0,
          callback=callback)
    result.train_s = round(time.time() - t0, 1)
    segment = json.loads((task.run_dir / META_FILE).read_text())["segments"][-1]
    start = segment.get("resumed_from") or 0
    result.status = RESUMED if start else TRAINED
    result.resumed_from = start or None
    if segment.get("wall_seconds"):
        result.learn_steps_per_s = round((segment["timesteps"] - start) / segment["wall_seconds"], 1)


def _holds_protocol(path: Path, model: Path, spec: EvalSpec, counts: Sequence[int] | None) -> bool:
    """Whether an ``eval*.csv`` is newer than the model and holds exactly the requested cells and trials.

    :param path: the evaluation file
    :param model: the run's final model
    :param spec: the evaluation asked for
    :param counts: the robot counts asked for; None: those the file has (a scenario's own N)
    """
    if not path.is_file() or path.stat().st_mtime < model.stat().st_mtime:
        return False
    try:
        rows = read_eval_file(path)
    except ValueError:
        return False
    counts = {r.n_agents for r in rows} if counts is None else counts
    wanted = {(n, round(d, 6)) for n in counts for d in spec.arrivals}
    have = {(r.n_agents, r.arrival_distance) for r in rows}
    return have == wanted and all(r.metrics.get("episodes") == spec.episodes for r in rows)


def eval_is_current(run_dir: Path, spec: EvalSpec, cfg: TrainConfig) -> bool:
    """Whether the run's ``eval.csv`` is newer than its model and holds exactly the requested protocol.

    :param run_dir: a finished run dir
    :param spec: the evaluation asked for
    :param cfg: the run's configuration (the N of the world its own evaluation plays, its training
        world or the one that names as ``evaluate_on``, is the default robot count)
    """
    if spec.n_agents is None:
        from gbsrl_sb3.run.evaluate import eval_config, own_evaluation, world_config

        counts: Sequence[int] = (world_config(eval_config(cfg, own_evaluation(cfg))).n_agents,)
    else:
        counts = spec.n_agents
    return _holds_protocol(run_dir / EVAL_FILE, run_dir / MODEL_FILE, spec, counts)


def scenario_eval_is_current(run_dir: Path, spec: EvalSpec, scenario: str) -> bool:
    """Whether the run's ``eval_<scenario>.csv`` is newer than its model and holds the requested
    arrival distances and trials (its N is the scenario's own, or ``spec.n_agents``).

    :param run_dir: a finished run dir
    :param spec: the evaluation asked for
    :param scenario: one of ``spec.scenarios``
    """
    from gbsrl_sb3.run.evaluate import default_out

    return _holds_protocol(default_out(run_dir, None, "builtin", scenario), run_dir / MODEL_FILE, spec, spec.n_agents)


def _evaluate(task: TaskSpec, result: TaskResult) -> str:
    """Evaluate the task's run (and on ``evaluate.scenarios``) where the files are not current;
    the evaluation's status."""
    spec = task.evaluate
    if spec is None:
        return EVAL_OFF
    todo = [None] if not eval_is_current(task.run_dir, spec, task.cfg) else []
    todo += [s for s in spec.scenarios if not scenario_eval_is_current(task.run_dir, spec, s)]
    if not todo:
        return EVAL_UP_TO_DATE
    from gbsrl_sb3.run.evaluate import evaluate_run

    t0 = time.time()
    for scenario in todo:
        try:
            evaluate_run(task.run_dir, episodes=spec.episodes, arrivals=spec.arrivals, n_agents=spec.n_agents,
                         scenario=scenario)
        except Exception as err:  # whatever the evaluation raises: say which stage failed; Ray retries it
            where = f" on {scenario}" if scenario else ""
            raise RuntimeError(f"evaluation of {task.run_dir}{where} failed: {type(err).__name__}: {err}") from err
    result.eval_s = round(time.time() - t0, 1)
    return EVALUATED


class StartLog:
    """A Ray actor that the tasks tell when an attempt starts: the driver learns which tasks run
    (``ray.wait`` only says when they end). Holds no CPU (``num_cpus=0``)."""

    def __init__(self) -> None:
        self._events: list[tuple[int, str]] = []

    def started(self, index: int, host: str) -> None:
        """An attempt of task ``index`` started on ``host``."""
        self._events.append((index, host))

    def take(self) -> list[tuple[int, str]]:
        """The start events since the last call, oldest first."""
        events, self._events = self._events, []
        return events


def tracked_task(task: TaskSpec, index: int, log: Any | None) -> TaskResult:
    """The body of a sweep's Ray task: tell the driver's :class:`StartLog` this attempt started, then
    :func:`run_task`.

    :param task: the task
    :param index: its number in the sweep (the driver's key)
    :param log: a :class:`StartLog` actor handle, or None
    """
    if log is not None:
        log.started.remote(index, socket.gethostname())
    return run_task(task)


@dataclass
class _Watch:
    """The driver's view of the tasks between their ends: start events, the tasks running, the status line."""

    log: Any
    """the :class:`StartLog` actor"""
    tasks: dict[int, TaskSpec]
    total: int
    """tasks of the sweep (those whose config did not load included)"""
    ended_before: int
    """tasks ended before Ray was asked (configs that did not load)"""
    on_start: Callable[[TaskSpec, str, int], None] | None
    on_status: Callable[[SweepStatus], None] | None
    every: float
    t0: float
    running: dict[int, float] = field(default_factory=dict)
    attempts: dict[int, int] = field(default_factory=dict)
    ended: set[int] = field(default_factory=set)
    failed: int = 0
    last_status: float = field(default_factory=time.time)

    @property
    def poll_s(self) -> float:
        """How long the driver waits for a task's end before it looks at the start events again."""
        return max(0.5, min(5.0, self.every))

    def poll(self) -> None:
        """Report the start events that arrived, and the status when it is due."""
        import ray

        try:
            events = ray.get(self.log.take.remote(), timeout=30)
        except Exception:  # a lost actor (its node died): no start lines from now on; the tasks go on
            events = []
        for index, host in events:
            if index in self.ended:
                continue  # it ended before its start was heard of
            self.attempts[index] = self.attempts.get(index, 0) + 1
            self.running[index] = time.time()
            if self.on_start is not None:
                self.on_start(self.tasks[index], host, self.attempts[index])
        now = time.time()
        if self.on_status is not None and now - self.last_status >= self.every:
            self.last_status = now
            self.on_status(self.status(now))

    def status(self, now: float) -> SweepStatus:
        """Where the sweep stands now."""
        running = [(f"{self.tasks[i].cfg.name} seed {self.tasks[i].seed}", now - t) for i, t in sorted(self.running.items())]
        done = self.ended_before + len(self.ended)
        return SweepStatus(self.total, done, self.failed, running, self.total - done - len(running), now - self.t0)

    def end(self, index: int, result: TaskResult) -> None:
        """Task ``index`` ended with ``result``."""
        self.running.pop(index, None)
        self.ended.add(index)
        self.failed += result.status == FAILED


def _failure(task: TaskSpec, err: Exception, retries: int, since: float) -> TaskResult:
    """The result of a task whose last attempt raised or died."""
    import ray

    if isinstance(err, ray.exceptions.RayTaskError):
        cause = getattr(err, "cause", None) or err
        text = f"{type(cause).__name__}: {cause}"
    else:
        lines = str(err).strip().splitlines()
        text = type(err).__name__ + (f": {lines[0]}" if lines else "")
    if retries and not isinstance(err, ray.exceptions.TaskCancelledError):
        text += f" (failed on all {retries + 1} attempts)"
    return TaskResult(task.config, task.cfg.name, task.seed, task.run_dir, FAILED, wall_s=round(time.time() - since, 1),
                      error=text)


def sweep(spec: SweepSpec, address: str | None = None, num_cpus: int | None = None, log_to_driver: bool = False,
          progress: Callable[[TaskResult], None] | None = None, make_tables: MakeTables | None = None,
          callback: CallbackFactory | None = None, command: str = "",
          on_start: Callable[[TaskSpec, str, int], None] | None = None,
          on_status: Callable[[SweepStatus], None] | None = None, status_every: float = STATUS_EVERY_S) -> SweepResult:
    """Run a sweep: every (config, seed) of ``spec`` as one Ray task, then the tables.

    See the module's docstring for resume, retry and Ray's lifetime.

    :param spec: what to run
    :param address: a Ray cluster's address; None = a local Ray on this machine
    :param num_cpus: CPUs of the local Ray (default: the machine's cores)
    :param log_to_driver: print the workers' training log lines here
    :param progress: called with each task's result as soon as it ends (failed loads first)
    :param make_tables: builds the tables of the evaluated runs into ``spec.tables_out``
        (:func:`gbsrl_sb3.report.tables.build_tables`); None = no tables
    :param callback: extra SB3 callbacks of every training, built in the worker from (config, run dir)
    :param command: the command line, recorded in each run's ``meta.json``
    :param on_start: called with (task, host, attempt) when an attempt of a task starts in its
        worker (attempt 2 and on: Ray's retries); heard of within a few seconds
    :param on_status: called every ``status_every`` seconds with where the sweep stands
        (:class:`SweepStatus`) while tasks run
    :param status_every: seconds between two ``on_status`` calls
    :return: every task's result, the tables and ``sweep.csv``
    """
    if make_tables is not None and spec.evaluate is None:
        raise ValueError("tables need evaluated runs; give an evaluation (EvalSpec) or no make_tables")
    if not status_every > 0:
        raise ValueError(f"--status-every: must be > 0 seconds, got {status_every}")
    t0 = time.time()
    tasks, results = load_tasks(spec, command, callback)
    for failed in results:
        _report(progress, failed)
    if tasks:
        watch = None
        if on_start is not None or on_status is not None:
            watch = _Watch(None, dict(enumerate(tasks)), len(tasks) + len(results), len(results), on_start, on_status,
                           status_every, t0)
        results += _run_all(spec, tasks, address, num_cpus, log_to_driver, progress, t0, watch)
    out = SweepResult(results)
    if spec.tables_out is not None:
        if make_tables is not None:
            out.tables, out.tables_error = _tables(results, spec.tables_out, make_tables)
        out.summary = write_csv(spec.tables_out / SUMMARY_FILE, [r.row() for r in results], SUMMARY_COLUMNS)
    out.wall_s = round(time.time() - t0, 1)
    return out


def _report(progress: Callable[[TaskResult], None] | None, result: TaskResult) -> None:
    if progress is not None:
        progress(result)


def _run_all(spec: SweepSpec, tasks: list[TaskSpec], address: str | None, num_cpus: int | None, log_to_driver: bool,
             progress: Callable[[TaskResult], None] | None, t0: float, watch: _Watch | None = None) -> list[TaskResult]:
    """Submit every task to Ray and collect the results as they come (the driver's loop)."""
    import ray

    started = connect_ray(address, num_cpus, log_to_driver)
    try:
        if watch is not None:
            watch.log = ray.remote(num_cpus=0)(StartLog).remote()
        remote = ray.remote(tracked_task)
        pending = {}
        for index, task in enumerate(tasks):
            options = dict(num_cpus=spec.cpus, num_gpus=spec.gpus_per_task, max_retries=spec.max_retries,
                           retry_exceptions=True, name=f"{task.cfg.name}/seed{task.seed}")
            pending[remote.options(**options).remote(task, index, None if watch is None else watch.log)] = (index, task)
        return _collect(pending, spec.max_retries, progress, t0, watch)
    finally:
        if started:
            ray.shutdown()


def _collect(pending: dict[Any, tuple[int, TaskSpec]], retries: int, progress: Callable[[TaskResult], None] | None,
             t0: float, watch: _Watch | None = None) -> list[TaskResult]:
    """Wait for the tasks one at a time (looking at ``watch``'s start events every few seconds);
    Ctrl-C cancels those left (training saves an interrupted model)."""
    import ray

    results = []
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=None if watch is None else watch.poll_s)
            if watch is not None:
                watch.poll()
            if not ready:
                continue
            index, task = pending.pop(ready[0])
            try:
                result = ray.get(ready[0])
            except ray.exceptions.RayError as err:
                result = _failure(task, err, retries, t0)
            results.append(result)
            if watch is not None:
                watch.end(index, result)
            _report(progress, result)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref)  # a KeyboardInterrupt in the task: train() saves model.zip, --resume continues it
        ray.wait(list(pending), num_returns=len(pending), timeout=60)
        raise
    return results


def _tables(results: list[TaskResult], out: Path, make_tables: MakeTables) -> tuple[dict[str, Path], str | None]:
    """Build the tables of the evaluated runs; (files, None) or ({}, the reason)."""
    runs = [r.run_dir for r in results if r.status != FAILED and r.evaluation in (EVALUATED, EVAL_UP_TO_DATE)]
    if not runs:
        return {}, "no run was evaluated"
    try:
        return make_tables(runs, out), None
    except (ValueError, FileNotFoundError) as err:
        return {}, f"{type(err).__name__}: {err}"
