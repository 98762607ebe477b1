"""Hyperparameter tuning in the RL Zoo way: an Optuna study over one zoo configuration.

``tune("zoo/ours.yml", n_trials=20)`` runs trials; each one samples hyperparameters from a search
space (:mod:`gbsrl_sb3.run.tune_space`: a default per algorithm family, or a YAML file, format in
``docs/tuning.md``),
builds its configuration with :func:`~gbsrl_sb3.run.config.load_config` (the project's
validation), trains it into a normal run dir ``<out_dir>/<study>/trial_<k>``, evaluates the
success rate every ``eval_freq`` timesteps (the evaluation protocol's controller and
deterministic policy, on the fixed tuning seeds :data:`TUNE_SEED_BASE` + k), reports it to
Optuna and stops when the pruner says so. The objective is the success rate at the end of
training; among equal ones, the best trial is the one with fewer collisions (then the earlier).

The study lives in a database (SQLite ``<out_dir>/<study>.db`` by default, or any Optuna storage
URL, or an Optuna journal file ``*.log``), so several processes or machines add trials to one
study. After every trial ``trials.csv`` and ``best.yml`` (the best trial's configuration,
loadable by ``gbsrl train``) are rewritten atomically beside the trial dirs.
"""

from __future__ import annotations

import contextlib
import json
import random
import re
import socket
import sys
import time
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
import yaml
from optuna.trial import FrozenTrial, TrialState
from stable_baselines3.common.callbacks import BaseCallback

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.dataclass_io import suggest
from gbsrl_sb3.run.config import TrainConfig, load_config, override_name
from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE, run_trials, summarise
from gbsrl_sb3.run.train import train
from gbsrl_sb3.run.tune_space import assignments, check_space, read_space, space_yaml
from gbsrl_sb3.store.diff import config_differences, show_differences
from gbsrl_sb3.store.models import holds_a_run
from gbsrl_sb3.store.rundir import write_csv

TUNE_SEED_BASE = 500_000
"""Seed of tuning episode 0; episode k uses TUNE_SEED_BASE + k. A block of its own, far from the
training seeds and from the evaluation protocol's (:data:`~gbsrl_sb3.run.evaluate.EVAL_SEED_BASE`),
so that hyperparameters are not chosen on the scenarios the results are reported on."""
assert TUNE_SEED_BASE + 100_000 < EVAL_SEED_BASE

DEFAULT_OUT = Path("runs") / "tune"
"""Where studies go by default: ``<out>/<study>.db``, ``<out>/<study>/trial_<k>/``, ``best.yml``, ``trials.csv``."""
BEST_FILE = "best.yml"
TRIALS_FILE = "trials.csv"
TRIAL_COLUMNS = ("number", "state", "value", "collision_rate", "timeout_rate", "last_step", "duration_s", "host",
                 "run_dir")
"""The first columns of ``trials.csv``; one column per tuned key follows."""

SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "hyperband", "none")
OPEN_ATTEMPTS = 8
"""Attempts at opening a database storage whose tables another process is creating at the same moment."""


class TiedTrialsWarning(UserWarning):
    """Every finished trial of a study has the same success rate: the search has told nothing."""


# --- samplers, pruners, storage -------------------------------------------------------------------
def make_sampler(sampler: str | optuna.samplers.BaseSampler, n_startup_trials: int, seed: int | None
                 ) -> optuna.samplers.BaseSampler:
    """``tpe`` (RL Zoo's default: random for the first ``n_startup_trials``, then multivariate TPE) or ``random``."""
    if isinstance(sampler, optuna.samplers.BaseSampler):
        return sampler
    if sampler == "tpe":
        return optuna.samplers.TPESampler(n_startup_trials=n_startup_trials, seed=seed, multivariate=True)
    if sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"--sampler: {sampler!r} is not one of {', '.join(SAMPLERS)}{suggest(str(sampler), SAMPLERS)}")


def make_pruner(pruner: str | optuna.pruners.BasePruner, n_startup_trials: int, n_timesteps: int, eval_freq: int
                ) -> optuna.pruners.BasePruner:
    """``median`` (RL Zoo's default: after ``n_startup_trials`` finished trials, a trial whose success
    rate is below the median of the others' at the same timestep is stopped; never in the first third
    of the budget), ``halving`` (successive halving), ``hyperband`` or ``none``. Steps are timesteps."""
    if isinstance(pruner, optuna.pruners.BasePruner):
        return pruner
    if pruner == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=n_timesteps // 3)
    if pruner == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=eval_freq)
    if pruner == "hyperband":
        return optuna.pruners.HyperbandPruner(min_resource=eval_freq, max_resource=n_timesteps)
    if pruner == "none":
        return optuna.pruners.NopPruner()
    raise ValueError(f"--pruner: {pruner!r} is not one of {', '.join(PRUNERS)}{suggest(str(pruner), PRUNERS)}")


def storage_url(storage: str | Path) -> str:
    """The database URL of a ``--storage`` argument: a URL as it is, a ``*.db`` file as SQLite's, a
    ``*.log`` file (Optuna's journal) as its path."""
    text = str(storage)
    if "://" in text or Path(text).suffix == ".log":
        return text
    if Path(text).suffix not in (".db", ".sqlite", ".sqlite3"):
        raise ValueError(f"--storage: {text!r} is neither a database URL (sqlite:///file.db, postgresql://...) "
                         "nor a .db (SQLite) or .log (journal) file")
    return f"sqlite:///{text}"


def _sqlite_file(url: str) -> Path | None:
    """The file of a SQLite URL; None for another storage or an in-memory database."""
    file = url.removeprefix("sqlite:///").split("?", 1)[0] if url.startswith("sqlite:///") else ""
    return Path(file) if file and file != ":memory:" else None


def open_storage(storage: str | Path) -> optuna.storages.BaseStorage:
    """An Optuna storage: a database URL (``sqlite:///file.db``, ``postgresql://...``), a ``*.db`` file
    (SQLite) or a ``*.log`` file (Optuna's journal, safe on a network file system).

    A database whose tables another process is creating at the same moment (two processes
    starting one new study) is opened again, up to :data:`OPEN_ATTEMPTS` times.
    """
    text = storage_url(storage)
    if "://" not in text:
        try:
            from optuna.storages.journal import JournalFileBackend, JournalStorage
        except ImportError:  # optuna < 4
            from optuna.storages import JournalFileStorage as JournalFileBackend
            from optuna.storages import JournalStorage

        Path(text).parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(text))
    kwargs: dict[str, Any] = {}
    if text.startswith("sqlite:///"):
        file = _sqlite_file(text)
        if file is not None:
            file.parent.mkdir(parents=True, exist_ok=True)
        kwargs["engine_kwargs"] = {"connect_args": {"timeout": 60}}  # several processes wait for each other's writes
    attempt = 0
    while True:
        attempt += 1
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            try:  # a trial of a killed process is marked failed once its heartbeat is 2 min old
                return optuna.storages.RDBStorage(text, heartbeat_interval=60, grace_period=120, **kwargs)
            except (ImportError, ModuleNotFoundError) as err:
                raise ValueError(f"--storage: {text}: the database driver is not installed ({err})") from None
            except Exception as err:  # sqlalchemy's errors for a bad URL or an unreachable server
                if attempt < OPEN_ATTEMPTS and _creation_race(err):
                    time.sleep(random.uniform(0.05, 0.2) * attempt)
                    continue
                raise ValueError(f"--storage: {text}: cannot open ({type(err).__name__}: {err})") from None


def _creation_race(err: Exception) -> bool:
    """Whether an error opening a database is another process creating its tables at the same moment
    (a table or the schema's version row written twice), which the next attempt gets past."""
    text = str(err).lower()
    return type(err).__name__ == "IntegrityError" or "already exists" in text or "duplicate" in text


@contextlib.contextmanager
def storage_lock(storage: str | Path) -> Iterator[None]:
    """Hold an exclusive lock on ``<file>.lock`` beside a SQLite study database while the block runs.

    Processes that open one study at the same moment then create its tables, the study and its
    recorded configuration one after the other. Other storages are not locked here: a journal
    file locks itself, and a database server is shared by machines that a file lock does not
    reach (:func:`open_storage` gets past the race there by opening again).
    """
    file = _sqlite_file(storage_url(storage))
    try:
        import fcntl
    except ImportError:  # not POSIX: open_storage's retries alone
        fcntl = None
    if file is None or fcntl is None:
        yield
        return
    file.parent.mkdir(parents=True, exist_ok=True)
    with open(f"{file}.lock", "a") as lock:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock.fileno(), fcntl.LOCK_UN)


# --- one trial ------------------------------------------------------------------------------------
def tuning_seeds(episodes: int) -> list[int]:
    """The reset seeds of the tuning episodes, shared by every trial."""
    return [TUNE_SEED_BASE + k for k in range(episodes)]


class TrialEval(BaseCallback):
    """Every ``freq`` timesteps, plays the tuning episodes with the model as deployed
    (:func:`~gbsrl_sb3.run.evaluate.run_trials`: deterministic policy, the config's screen),
    reports the success rate to the trial and stops training when the pruner says so. At the
    end of an unpruned training it evaluates once more (the objective's value).

    :param trial: the Optuna trial
    :param cfg: the trial's configuration
    :param freq: timesteps between evaluations
    :param episodes: tuning episodes per evaluation
    """

    def __init__(self, trial: optuna.Trial, cfg: TrainConfig, freq: int, episodes: int) -> None:
        super().__init__()
        self.trial, self.cfg, self.freq, self.seeds = trial, cfg, freq, tuning_seeds(episodes)
        self.pruned = False
        self.last_step: int | None = None
        self.last: dict[str, float] | None = None
        self._next = freq

    def _on_training_start(self) -> None:
        self._next = self.num_timesteps - self.num_timesteps % self.freq + self.freq

    def evaluate(self) -> dict[str, float]:
        """Play the tuning episodes now and report the success rate at the current timestep."""
        self.last = summarise(run_trials(self.model, self.cfg, self.seeds, min(10, len(self.seeds))),
                              self.cfg.screen is not None)
        self.last_step = int(self.num_timesteps)
        self.trial.report(self.last["success_rate"], self.last_step)
        return self.last

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next:
            return True
        self._next = self.num_timesteps - self.num_timesteps % self.freq + self.freq
        self.evaluate()
        self.pruned = self.trial.should_prune()
        return not self.pruned

    def _on_training_end(self) -> None:
        if not self.pruned and self.last_step != self.num_timesteps:
            self.evaluate()


def train_with_callback(cfg: TrainConfig, run_dir: Path, callback: BaseCallback, command: str) -> Path:
    """Train a configuration into a new run dir with an extra SB3 callback (one returning False ends it early).

    The run dir holds what every ``gbsrl train`` run holds: ``config.yml``, ``meta.json``,
    ``monitor.csv``, ``progress.csv``, checkpoints and ``model.zip``.
    """
    return train(cfg, run_dir, progress_bar=False, command=command, verbose=0, callback=callback)


# --- the study ------------------------------------------------------------------------------------
@dataclass
class TuneResult:
    """What :func:`tune` returns."""

    study: optuna.Study
    """The study (all its trials, from every process)."""
    best: FrozenTrial
    """The best trial (:func:`choose_best`)."""
    best_config: Path
    """``best.yml``: the configuration with the best trial's values."""
    trials_csv: Path
    """``trials.csv``: one row per trial of the study."""


def choose_best(trials: Iterable[FrozenTrial]) -> FrozenTrial | None:
    """The best finished trial: the highest success rate, then the fewest collisions, then the earliest."""
    done = [t for t in trials if t.state == TrialState.COMPLETE and t.value is not None]
    return max(done, key=lambda t: (t.value, -t.user_attrs.get("collision_rate", 1.0), -t.number), default=None)


def _check_same_study(study: optuna.Study, identity: dict, label: str) -> None:
    """A study compares trials of one configuration and one objective; a second process must agree."""
    stored = study.user_attrs.get("identity")
    if stored is None:
        study.set_user_attr("identity", identity)
        return
    changed = config_differences(stored, identity)
    if changed:
        shown = show_differences(stored, identity, changed, fmt="{key} ({saved!r} there, {now!r} here)", limit=5)
        raise ValueError(f"study {study.study_name!r} in {label} tunes another configuration or objective: {shown}"
                         "; use the same config, --set, --timesteps, "
                         "--eval-freq and --eval-episodes, or another --study-name")


def write_results(study: optuna.Study, study_dir: Path, config_path: str | Path, overrides: Sequence[str],
                  name: str, label: str) -> FrozenTrial | None:
    """Rewrite ``trials.csv`` and ``best.yml`` (when a trial has finished) from the study's storage, atomically.

    :param study: the study
    :param study_dir: where they go
    :param config_path: the zoo config
    :param overrides: the study's overrides, without the tuning budget (``best.yml`` keeps the config's own)
    :param name: the ``name`` of the configuration in ``best.yml``
    :param label: the storage, for best.yml's header
    :return: the best trial, or None
    """
    trials = study.get_trials(deepcopy=False)
    keys = sorted({k for t in trials for k in t.params})
    rows = []
    for t in trials:
        steps = t.intermediate_values
        rows.append({"number": t.number, "state": t.state.name, "value": t.value, "last_step": max(steps, default=""),
                     "duration_s": round(t.duration.total_seconds(), 1) if t.duration else "",
                     **{k: t.user_attrs.get(k, "") for k in ("collision_rate", "timeout_rate", "host", "run_dir")},
                     **t.params})
    write_csv(study_dir / TRIALS_FILE, rows, [*TRIAL_COLUMNS, *keys])
    best = choose_best(trials)
    if best is None:
        return None
    cfg = load_config(config_path, [*overrides, *best.user_attrs["overrides"], *assignments({"name": name})])
    tuned = ", ".join(best.user_attrs["overrides"])
    header = (f"# Best trial of the Optuna study {study.study_name!r} ({label}): trial {best.number},\n"
              f"# success rate {best.value:.3f}, collision rate {best.user_attrs.get('collision_rate', float('nan')):.3f}"
              f" on {best.user_attrs.get('episodes', '?')} tuning episodes; run dir {best.user_attrs.get('run_dir')}.\n"
              f"# Tuned: {tuned}\n"
              f"# n_timesteps is the configuration's own budget. Train it: gbsrl train {study_dir / BEST_FILE}\n")
    atomic_write(study_dir / BEST_FILE, header + yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    return best


def tune(config_path: str | Path, n_trials: int, overrides: Sequence[str] = (), *,
         space: str | Path | Mapping | None = None, storage: str | Path | None = None, study_name: str | None = None,
         n_timesteps: int | None = None, eval_freq: int | None = None, eval_episodes: int = 20,
         sampler: str | optuna.samplers.BaseSampler = "tpe", pruner: str | optuna.pruners.BasePruner = "median",
         n_startup_trials: int = 5, sampler_seed: int | None = None, out_dir: str | Path = DEFAULT_OUT,
         timeout: float | None = None, command: str | None = None) -> TuneResult:
    """Run ``n_trials`` trials of an Optuna study over a zoo configuration's hyperparameters.

    The study is created, or loaded when it exists (another process may be adding trials to it at
    the same time); its configuration and objective must then be the same as this call's.

    :param config_path: a zoo YAML file
    :param n_trials: trials this call runs (a shared study grows by this many per call)
    :param overrides: ``key=value`` assignments for every trial (as ``gbsrl train --set``)
    :param space: a space file (YAML), a mapping in its format, or None for :func:`default_space`
    :param storage: Optuna storage URL, ``*.db`` or ``*.log`` file (default ``sqlite:///<out_dir>/<study>.db``)
    :param study_name: default: the configuration's name with the overrides, as ``gbsrl train`` names runs
        (``ours+env.n_agents=6``); trials are named ``<study>+trial<k>``, ``best.yml`` ``<study>+tuned``
    :param n_timesteps: each trial's training budget (default: the configuration's ``n_timesteps``)
    :param eval_freq: timesteps between evaluations (default: a fifth of the budget)
    :param eval_episodes: tuning episodes per evaluation
    :param sampler: ``tpe``, ``random`` or an Optuna sampler
    :param pruner: ``median``, ``halving``, ``hyperband``, ``none`` or an Optuna pruner
    :param n_startup_trials: trials sampled at random, and finished before any pruning
    :param sampler_seed: seed of the sampler, offset by the number of trials the study has already
        (the trials all train with the configuration's ``seed``)
    :param out_dir: where the database (by default) and ``<study>/`` go
    :param timeout: stop starting trials after this many seconds
    :param command: the command line recorded in the trials' ``meta.json``
    :return: the study, its best trial, and the paths of ``best.yml`` and ``trials.csv``
    """
    checks = {"--trials": (n_trials, 1), "--eval-episodes": (eval_episodes, 1), "--n-startup-trials": (n_startup_trials, 0)}
    if eval_freq is not None:
        checks["--eval-freq"] = (eval_freq, 1)
    if n_timesteps is not None:
        checks["--timesteps"] = (n_timesteps, 1)
    for flag, (value, low) in checks.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{flag}: must be an integer >= {low}, got {value!r}")
    if timeout is not None and not timeout > 0:
        raise ValueError(f"--timeout: must be > 0 seconds, got {timeout!r}")
    overrides = list(overrides)
    budget = [*overrides, *([f"n_timesteps={n_timesteps}"] if n_timesteps is not None else [])]
    cfg = load_config(config_path, budget)
    study_name = study_name or override_name(cfg.name, overrides)  # as `gbsrl train` names such a run
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.=,+-]*", study_name):
        raise ValueError(f"--study-name: {study_name!r}: use letters, digits and _ . = , + - (it names files)")
    params, where = read_space(space, cfg)
    check_space(params, config_path, budget, where)
    eval_freq = eval_freq or max(1, cfg.n_timesteps // 5)
    sampler_name = sampler
    make_sampler(sampler, n_startup_trials, sampler_seed)  # a bad name fails before the database is made
    pruner = make_pruner(pruner, n_startup_trials, cfg.n_timesteps, eval_freq)
    out_dir = Path(out_dir)
    study_dir = out_dir / study_name
    storage = storage if storage is not None else out_dir / f"{study_name}.db"
    label = str(storage)
    identity = json.loads(json.dumps({"config": cfg.to_dict(), "eval_episodes": eval_episodes, "eval_freq": eval_freq,
                                      "seed_base": TUNE_SEED_BASE}, default=str))
    with storage_lock(storage):  # processes starting one new study at once make it one after the other
        study = optuna.create_study(storage=open_storage(storage), pruner=pruner, study_name=study_name,
                                    direction="maximize", load_if_exists=True)
        _check_same_study(study, identity, label)
    # a second call with the same seed must not replay the first one's samples: offset by the trials so far
    study.sampler = make_sampler(sampler_name, n_startup_trials,
                                 None if sampler_seed is None else sampler_seed + len(study.trials))
    command = command or " ".join(sys.argv)

    def objective(trial: optuna.Trial) -> float:
        values = {key: p.suggest(trial) for key, p in params.items()}
        run_dir = study_dir / f"trial_{trial.number}"
        trial.set_user_attr("overrides", assignments(values))
        trial.set_user_attr("run_dir", str(run_dir))
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("episodes", eval_episodes)
        if holds_a_run(run_dir):
            raise FileExistsError(f"{run_dir}: already holds a run, but it is trial {trial.number} of study "
                                  f"{study_name!r} in {label} now: was the database replaced? Move the old trial "
                                  "dirs away or choose another --study-name / --out-dir")
        named = {**values, "name": f"{study_name}+trial{trial.number}"}
        trial_cfg = load_config(config_path, [*budget, *assignments(named)])
        evaluator = TrialEval(trial, trial_cfg, eval_freq, eval_episodes)
        train_with_callback(trial_cfg, run_dir, evaluator, f"{command}  # study {study_name}, trial {trial.number}")
        for key in ("collision_rate", "timeout_rate"):
            trial.set_user_attr(key, evaluator.last[key])
        if evaluator.pruned:
            raise optuna.TrialPruned(f"success rate {evaluator.last['success_rate']:.2f} at {evaluator.last_step} "
                                     "timesteps")
        return evaluator.last["success_rate"]

    def save(study: optuna.Study, _trial: FrozenTrial) -> None:
        write_results(study, study_dir, config_path, overrides, f"{study_name}+tuned", label)

    try:  # a config that fails to build or NaN losses fail one trial (as in RL Zoo), not the study
        study.optimize(objective, n_trials=n_trials, timeout=timeout, catch=(ValueError, AssertionError),
                       callbacks=[save], gc_after_trial=True)
    finally:
        best = write_results(study, study_dir, config_path, overrides, f"{study_name}+tuned", label)
    if best is None:
        counts = {s.name.lower(): sum(t.state == s for t in study.trials) for s in TrialState}
        raise ValueError(f"study {study_name!r}: no trial has finished yet "
                         f"({', '.join(f'{n} {s}' for s, n in counts.items() if n)}); see {study_dir / TRIALS_FILE}")
    tie = tied_trials(study.trials, best)
    if tie:
        warnings.warn(TiedTrialsWarning(f"study {study_name!r}: {tie}"), stacklevel=2)
    return TuneResult(study, best, study_dir / BEST_FILE, study_dir / TRIALS_FILE)


def tied_trials(trials: Iterable[FrozenTrial], best: FrozenTrial) -> str | None:
    """What to say when every finished trial of a study has the same success rate (None otherwise).

    :param trials: the study's trials
    :param best: the best one (:func:`choose_best`)
    """
    done = [t for t in trials if t.state == TrialState.COMPLETE and t.value is not None]
    if len(done) < 2 or len({t.value for t in done}) > 1:
        return None
    collisions = {t.user_attrs.get("collision_rate") for t in done}
    why = "by fewer collisions" if len(collisions) > 1 else "as the earliest"
    return (f"all {len(done)} finished trials have the same success rate ({best.value:.0%}), so the search has "
            f"told nothing about the hyperparameters; best.yml is trial {best.number} only {why}. Give the trials "
            "a budget (--timesteps) at which the success rate varies, and more --eval-episodes (docs/tuning.md)")


def show_space(config_path: str | Path, overrides: Sequence[str] = (), space: str | Path | None = None) -> str:
    """The search space a study of this configuration would use, in the ``--space`` file format."""
    params, _ = read_space(space, load_config(config_path, list(overrides)))
    return space_yaml(params)
