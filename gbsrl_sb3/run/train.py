"""One-command training: env -> SuperSuit vector env -> screen -> WorldMonitor -> SB3.

``train(cfg, run_dir)`` fills a run dir (its files: :mod:`gbsrl_sb3.store.rundir`) with the
configuration, provenance (command, commit, versions, machine, times), SB3's progress log, the
per-world-episode monitor, a checkpoint every ``checkpoint_freq`` timesteps and the final model.
Every file is written atomically; one process owns a run dir at a time; ``resume=True``
continues from the newest saved state with the same timestep count (see :func:`train`).
The builders it uses are in :mod:`gbsrl_sb3.run.build`.

With ``eval_freq`` (``gbsrl train --eval-freq N``, RL Zoo's habit) the model is also validated
every ``eval_freq`` timesteps on :data:`VALIDATION_SEED_BASE` + k and the best one is kept as
``best_model.zip`` (:class:`ValidateAndKeepBest`).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger, make_output_format
from stable_baselines3.common.vec_env import VecEnv, VecNormalize, unwrap_vec_wrapper

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.run.build import build_vec_env, load_model, make_model
from gbsrl_sb3.run.config import TrainConfig, import_path, read_run_config_file
from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE, run_trials, summarise
from gbsrl_sb3.run.monitor import WorldMonitor
from gbsrl_sb3.run.progress import TrainingLog
from gbsrl_sb3.safety.wrappers import CBLFVecEnvWrapper
from gbsrl_sb3.store.diff import config_differences, show_differences
from gbsrl_sb3.store.models import (
    REWARD_STATS_ENTRY,
    checkpoint_path,
    clean_leftovers,
    holds_a_run,
    legacy_stats_path,
    read_reward_stats,
    save_model,
    saved_models,
)
from gbsrl_sb3.store.provenance import git_commit, versions
from gbsrl_sb3.store.runconfig import LOGGING_KEYS
from gbsrl_sb3.store.rundir import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    LOCK_FILE,
    META_FILE,
    MODEL_FILE,
    MONITOR_FILE,
    PROGRESS_FILE,
    RunDirLock,
    mark_eval_stale,
    read_csv,
    write_csv,
    write_json,
)

BEST_MODEL_FILE = "best_model.zip"
"""The best validated model of a run trained with ``eval_freq`` (``gbsrl evaluate RUN --checkpoint best``)."""
VALIDATION_FILE = "validation.csv"
"""One row per validation of a run trained with ``eval_freq`` (:data:`VALIDATION_COLUMNS`)."""
VALIDATION_COLUMNS = ("timesteps", "episodes", "success_rate", "collision_rate", "timeout_rate", "team_return", "best")
VALIDATION_SEED_BASE = 700_000
"""Seed of validation episode 0; episode k uses VALIDATION_SEED_BASE + k. A block of its own, apart from
the tuning seeds (500,000 + k, :data:`gbsrl_sb3.run.tune.TUNE_SEED_BASE`) and the evaluation
protocol's (1,000,000 + k, :data:`~gbsrl_sb3.run.evaluate.EVAL_SEED_BASE`), so that the model kept
as best is never chosen on the scenarios the results are reported on."""
MAX_VALIDATION_EPISODES = 100_000
"""At most this many validation episodes: VALIDATION_SEED_BASE + k stays below the evaluation's seeds."""
assert VALIDATION_SEED_BASE + MAX_VALIDATION_EPISODES < EVAL_SEED_BASE


class CheckpointAndLog(BaseCallback):
    """Saves a checkpoint every ``freq`` timesteps and records the screen's intervention rate
    per rollout as ``screen/intervention_rate``.

    A checkpoint is written only where every counted timestep has been trained on: at the start
    of a rollout, after the update on the one before (SB3 calls ``on_rollout_start`` after
    ``train``). :attr:`trained` is that count, for the final save of a run that stops mid-rollout.

    :param run_dir: the run dir
    :param freq: timesteps between checkpoints
    """

    def __init__(self, run_dir: Path, freq: int) -> None:
        super().__init__()
        self.run_dir, self.freq = run_dir, freq
        self._last = 0
        self._counts = (0, 0)
        self.trained = 0
        """timesteps the parameters have been updated on (at the last rollout's start)"""
        self.collected = 0
        """timesteps whose rollout was complete (SB3 then updates on it before the next rollout)"""

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps - self.num_timesteps % self.freq
        self.trained = self.collected = self.num_timesteps
        self._screen = unwrap_vec_wrapper(self.training_env, CBLFVecEnvWrapper)

    def _on_rollout_start(self) -> None:
        self.trained = self.num_timesteps
        self._checkpoint()

    def _on_training_end(self) -> None:
        if self.collected == self.num_timesteps:  # the loop ended after an update, not inside a stopped rollout
            self.trained = self.num_timesteps
            self._checkpoint()

    def _checkpoint(self) -> None:
        if self.num_timesteps - self._last >= self.freq:
            self._last = self.num_timesteps - self.num_timesteps % self.freq
            save_model(self.model, checkpoint_path(self.run_dir, self.num_timesteps), reward_stats(self.model))

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.collected = self.num_timesteps
        if self._screen is not None:
            n, k = self._screen.n_steps, self._screen.n_interventions
            dn, dk = n - self._counts[0], k - self._counts[1]
            self._counts = (n, k)
            if dn:
                self.logger.record("screen/intervention_rate", dk / dn)


def validation_seeds(episodes: int) -> list[int]:
    """The reset seeds of the validation episodes, the same at every validation of every run.

    :param episodes: episodes per validation, 1 .. :data:`MAX_VALIDATION_EPISODES`
    :raises ValueError: naming ``--eval-episodes`` when out of range
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= MAX_VALIDATION_EPISODES:
        raise ValueError(f"--eval-episodes: must be an integer in 1 .. {MAX_VALIDATION_EPISODES}, got {episodes!r}")
    return [VALIDATION_SEED_BASE + k for k in range(episodes)]


def _better(row: dict[str, float], best: dict[str, float] | None) -> bool:
    """Whether a validation beats the best so far: a higher team success rate, ties by a higher team return."""
    if best is None:
        return True
    key = [(r["success_rate"], r["team_return"]) for r in (row, best)]
    return key[0] > key[1]


class ValidateAndKeepBest(BaseCallback):
    """RL Zoo's evaluation during training: every ``freq`` timesteps, plays ``episodes`` validation
    episodes (:func:`validation_seeds`) with the model as deployed (deterministic policy, the run's
    screen: :func:`~gbsrl_sb3.run.evaluate.run_trials`) and keeps the best model so far as
    ``best_model.zip``: the highest team success rate (share of world episodes in which every robot
    arrived), ties broken by the higher mean team return. Every validation is a row of
    ``validation.csv``; a resumed run goes on from the best row of that file.

    Validations run between rollouts, where every counted timestep has been trained on (as
    checkpoints are written), and once more at the end of a training that finished its last
    rollout. They draw on no random generator the training uses.

    :param cfg: the run's configuration (its env and screen)
    :param run_dir: the run dir
    :param freq: timesteps between validations
    :param episodes: episodes per validation
    :param say: prints one line per validation
    """

    def __init__(self, cfg: TrainConfig, run_dir: Path, freq: int, episodes: int,
                 say: Callable[[str], None] = print) -> None:
        super().__init__()
        if isinstance(freq, bool) or not isinstance(freq, int) or freq < 1:
            raise ValueError(f"--eval-freq: must be an integer >= 1 (timesteps between validations), got {freq!r}")
        self.cfg, self.run_dir, self.freq, self.seeds, self.say = cfg, run_dir, freq, validation_seeds(episodes), say
        self.rows: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self._next = freq
        self._collected = -1

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.freq + 1) * self.freq
        path = self.run_dir / VALIDATION_FILE
        self.rows = [{k: float(v) for k, v in r.items()} for r in read_csv(path)] if path.is_file() else []
        kept = [r for r in self.rows if r["best"] and r["episodes"] == len(self.seeds)]
        self.best = kept[-1] if kept and (self.run_dir / BEST_MODEL_FILE).is_file() else None

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self._next:
            self._next = (self.num_timesteps // self.freq + 1) * self.freq
            self.validate()

    def _on_rollout_end(self) -> None:
        self._collected = self.num_timesteps

    def _on_training_end(self) -> None:
        done = self.rows[-1]["timesteps"] if self.rows else -1
        if self._collected == self.num_timesteps and done != self.num_timesteps:
            self.validate()

    def validate(self) -> dict[str, Any]:
        """Play the validation episodes now; save ``best_model.zip`` if they beat the best so far.

        :return: the ``validation.csv`` row
        """
        trials = run_trials(self.model, self.cfg, self.seeds, min(10, len(self.seeds)))
        figures = summarise(trials, self.cfg.screen is not None)
        row = {"timesteps": int(self.num_timesteps), "episodes": len(trials),
               **{k: figures[k] for k in ("success_rate", "collision_rate", "timeout_rate")},
               "team_return": float(np.mean([t.team_return for t in trials]))}
        row["best"] = int(_better(row, self.best))
        if row["best"]:
            save_model(self.model, self.run_dir / BEST_MODEL_FILE, reward_stats(self.model))
            self.best = row
        self.rows.append(row)
        write_csv(self.run_dir / VALIDATION_FILE, self.rows, VALIDATION_COLUMNS)
        for key in ("success_rate", "collision_rate", "team_return"):
            self.logger.record(f"eval/{key}", row[key])
        self.say(f"{self.cfg.name}  validation at {row['timesteps']:,} agent-steps: success {row['success_rate']:.0%}  "
                 f"collision {row['collision_rate']:.0%}  return {row['team_return']:.1f}  ({len(trials)} episodes)"
                 + (f"  new best: {BEST_MODEL_FILE}" if row["best"] else ""))
        return row


def reward_stats(model: Any) -> dict[str, Any] | None:
    """The reward-scaling statistics of a model's env as plain numbers, or None without reward scaling
    (:data:`~gbsrl_sb3.store.models.REWARD_STATS_KEYS`)."""
    norm = model.get_vec_normalize_env()
    if norm is None:
        return None
    rms = norm.ret_rms
    return dict(mean=rms.mean, var=rms.var, count=rms.count, gamma=norm.gamma, epsilon=norm.epsilon,
                clip_reward=norm.clip_reward)


def reward_scaling(venv: VecEnv, cfg: TrainConfig) -> VecNormalize:
    """A new run's reward scaling around ``venv`` (``scale_reward: true``): SB3's return-based
    reward normalisation at the run's discount, observations untouched."""
    return VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=cfg.hyperparams.get("gamma", 0.99))


def restore_reward_scaling(venv: VecEnv, model_path: Path, trust: bool) -> VecNormalize:
    """The reward scaling of a saved model around ``venv``: its statistics from inside the zip, or
    (a run dir of version 0.2) from the pickle beside it when ``trust``."""
    stats = read_reward_stats(model_path)
    if stats is None:
        legacy = legacy_stats_path(model_path)
        if not legacy.exists():
            raise FileNotFoundError(f"--resume: {model_path} holds no reward statistics ({REWARD_STATS_ENTRY}) and "
                                    f"{legacy.name} is missing; the model's reward statistics are needed")
        if not trust:
            raise ValueError(f"--resume: {legacy} is a pickle (written before version 0.3); unpickling it runs code "
                             "from the file. Pass --trust only for a run dir you made yourself")
        return VecNormalize.load(str(legacy), venv)
    norm = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=float(stats["gamma"]),
                        epsilon=float(stats["epsilon"]), clip_reward=float(stats["clip_reward"]))
    norm.ret_rms.mean, norm.ret_rms.var, norm.ret_rms.count = stats["mean"], stats["var"], float(stats["count"])
    return norm


def _finish(model: Any, final: Path, meta: dict, meta_path: Path, t0: float, interrupted: bool, trained: int) -> None:
    """Save the model as the run's final one, counting the timesteps it was trained on, and close
    the segment in ``meta.json``."""
    model.num_timesteps = trained  # a rollout cut short by Ctrl-C or a stopping callback was never trained on
    save_model(model, final, reward_stats(model))
    meta["segments"][-1].update(finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"), wall_seconds=round(time.time() - t0, 1),
                                timesteps=int(model.num_timesteps), interrupted=interrupted)
    write_json(meta_path, meta)


def _load_newest(cfg: TrainConfig, saved: list[tuple[int, Path]], world: Any, trust: bool) -> tuple[int, Path, Any]:
    """Load the newest saved model that loads; a corrupt one is skipped with a warning."""
    for k, (timesteps, path) in enumerate(saved):
        try:
            return timesteps, path, load_model(cfg, path, world, cfg.device, trust)
        except Exception as err:  # a truncated or corrupt zip fails in many ways inside SB3 / torch
            nxt = f"falling back to {saved[k + 1][1].name}" if k + 1 < len(saved) else "no older one is left"
            warnings.warn(f"--resume: {path} does not load ({type(err).__name__}: {err}); {nxt}")
    raise FileNotFoundError(f"--resume: no saved model of {saved[0][1].parent} loads")


def train(cfg: TrainConfig, run_dir: str | Path, resume: bool = False, progress_bar: bool = True,
          command: str | None = None, verbose: int = 1, log_every: float | None = 30.0, sb3_log: bool = False,
          callback: BaseCallback | list[BaseCallback] | None = None, trust: bool = False,
          eval_freq: int | None = None, eval_episodes: int = 20) -> Path:
    """Train one configuration into a run dir.

    One process owns a run dir at a time (:class:`~gbsrl_sb3.store.rundir.RunDirLock`); a second
    one gets :class:`~gbsrl_sb3.store.rundir.RunDirBusy`. Everything that can fail on a bad
    configuration is built before the run dir is touched.

    ``resume=True`` continues from the newest complete state, the final (or interrupted) model or
    the newest checkpoint, skipping one that does not load; it is a no-op when that state has
    reached ``n_timesteps`` already. An ``eval.csv`` of the model being replaced is renamed
    ``eval.stale.csv``. Ctrl-C (``KeyboardInterrupt``) saves the current model as ``model.zip``,
    marks the segment ``interrupted`` in ``meta.json`` and re-raises; ``--resume`` continues it.

    :param cfg: the configuration (see :func:`gbsrl_sb3.run.config.load_config`)
    :param run_dir: where everything is written
    :param resume: continue the run in ``run_dir``
    :param progress_bar: show SB3's progress bar
    :param command: the command line to record (default: this process's)
    :param verbose: 1 prints one line when resuming, skipping or interrupted; 0 prints nothing
    :param log_every: seconds between two training log lines (:mod:`gbsrl_sb3.run.progress`;
        0 = every rollout, None = none)
    :param sb3_log: also print SB3's own table of ``progress.csv`` entries (SB3's ``verbose=1``)
    :param callback: extra SB3 callbacks, run after the run's own; one returning False ends training
        early, and the model is saved as the final one (``gbsrl tune``'s pruning)
    :param trust: on resume, let SB3 unpickle what a model file holds beyond what ``config.yml``
        rebuilds, and read the reward statistics of a run dir of version 0.2 (a pickle); only for
        run dirs you made yourself
    :param eval_freq: validate every this many timesteps and keep the best model as
        ``best_model.zip`` (:class:`ValidateAndKeepBest`); None: no validation
    :param eval_episodes: validation episodes each time (seeds :data:`VALIDATION_SEED_BASE` + k)
    :return: the final model's path

    TensorBoard: with ``hyperparams.tensorboard_log=DIR`` the same entries as ``progress.csv``
    (success, collision, timeout and intervention rates included) go to ``DIR/<name>_seed<seed>``.
    """
    run_dir = Path(run_dir)
    say = print if verbose else (lambda *_: None)
    if eval_freq is not None:  # bad settings fail before the run dir is touched
        echo = (lambda line: print(line, flush=True)) if verbose else (lambda line: None)
        validation = ValidateAndKeepBest(cfg, run_dir, eval_freq, eval_episodes, echo)
        callback = [validation, *([] if callback is None else [callback] if isinstance(callback, BaseCallback)
                                  else callback)]
    created = not run_dir.exists()
    with RunDirLock(run_dir):
        try:
            return _train_locked(cfg, run_dir, resume, progress_bar, command, say,
                                 dict(log_every=log_every if verbose else None, sb3_log=sb3_log, callback=callback),
                                 trust)
        except OSError as err:
            if err.filename is None and err.errno is not None:  # a write inside SB3 or torch failed (a full disk)
                raise OSError(err.errno, f"{err.strerror or err} (writing into the run dir)", str(run_dir)) from err
            raise
        except BaseException:
            if created and {p.name for p in run_dir.iterdir()} <= {LOCK_FILE}:  # a bad config leaves nothing behind
                (run_dir / LOCK_FILE).unlink(missing_ok=True)
                run_dir.rmdir()
            raise


def _train_locked(cfg: TrainConfig, run_dir: Path, resume: bool, progress_bar: bool, command: str | None,
                  say: Any, log: dict, trust: bool) -> Path:
    """:func:`train` once the run dir's lock is held."""
    for path in clean_leftovers(run_dir):
        say(f"{run_dir}: removed {path.relative_to(run_dir)}, left by an interrupted write")
    saved = saved_models(run_dir)
    if resume and not saved and not (run_dir / CONFIG_FILE).exists():
        raise FileNotFoundError(f"--resume: {run_dir} has no checkpoint to resume from "
                                f"(looked in {run_dir / CHECKPOINT_DIR})")
    if not resume and holds_a_run(run_dir):
        raise FileExistsError(f"--run-dir: {run_dir} already holds a run; pass --resume to continue it "
                              "or choose another --run-dir")
    if resume:
        saved_cfg, now = read_run_config_file(run_dir / CONFIG_FILE).to_dict(), cfg.to_dict()
        changed = config_differences(saved_cfg, now, allow=("n_timesteps", *LOGGING_KEYS))
        if changed:
            raise ValueError(f"--resume: {show_differences(saved_cfg, now, changed)} differ from "
                             f"{run_dir / CONFIG_FILE}; only n_timesteps (and where it logs) may change")
        if saved and saved[0][0] >= cfg.n_timesteps:
            say(f"{run_dir}: already trained to {saved[0][0]} timesteps (n_timesteps={cfg.n_timesteps}); "
                "nothing to do (raise --timesteps to train further)")
            return saved[0][1]

    # everything that can fail on a bad config is built before anything is written
    algo = import_path(cfg.algo, "algo")
    venv, probe = build_vec_env(cfg, cfg.n_worlds, cfg.seed)
    start, from_path, model = 0, None, None
    if resume and saved:
        start, from_path, model = _load_newest(cfg, saved, probe, trust)
    monitor = venv = WorldMonitor(venv, probe.config.n_agents)
    if model is not None:
        if cfg.scale_reward:
            venv = restore_reward_scaling(venv, from_path, trust)
        model.set_env(venv)
        model.set_random_seed(cfg.seed + start)  # a resumed segment: fresh worlds (seed + start), not a replay
        if hasattr(model, "replay_buffer"):
            warnings.warn("--resume: SB3 does not save replay buffers; the buffer refills before updates resume")
            model.learning_starts = model.num_timesteps + cfg.hyperparams.get("learning_starts", 100)
        say(f"{run_dir}: resuming from {from_path.relative_to(run_dir)} at {start} timesteps")
    else:
        if cfg.scale_reward:
            venv = reward_scaling(venv, cfg)
        model = make_model(cfg, algo, venv, probe)
    return _train_segment(cfg, run_dir, model, venv, monitor, start, resume, progress_bar, command, say, log)


def make_logger(cfg: TrainConfig, run_dir: Path, sb3_log: bool = False) -> Logger:
    """SB3's logger of a run: ``progress.csv`` in the run dir, SB3's table on stdout if asked,
    TensorBoard under ``hyperparams.tensorboard_log`` if given.

    :param cfg: the configuration
    :param run_dir: the run dir
    :param sb3_log: print SB3's table
    :return: the logger
    """
    formats = [make_output_format("csv", str(run_dir))]
    if sb3_log:
        formats.append(make_output_format("stdout", str(run_dir)))
    tb_root = cfg.hyperparams.get("tensorboard_log")
    if tb_root:
        formats.append(make_output_format("tensorboard", str(Path(tb_root) / f"{cfg.name}_seed{cfg.seed}")))
    return Logger(str(run_dir), formats)


def _train_segment(cfg: TrainConfig, run_dir: Path, model: Any, venv: VecEnv, monitor: WorldMonitor, start: int,
                   resume: bool, progress_bar: bool, command: str | None, say: Any, log: dict) -> Path:
    """Write the run dir's provenance, learn, and save; the caller holds the run dir's lock."""
    for stale in mark_eval_stale(run_dir):
        say(f"{run_dir}: the model changes; the old evaluation is kept as {stale.name}")
    atomic_write(run_dir / CONFIG_FILE, yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    meta_path = run_dir / META_FILE
    meta = json.loads(meta_path.read_text()) if resume and meta_path.exists() else {}
    meta.setdefault("segments", []).append({
        "command": command or " ".join(sys.argv), "commit": git_commit(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "resumed_from": start if resume else None, "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "versions": versions(),
    })
    write_json(meta_path, meta)
    monitor.start_file(run_dir / MONITOR_FILE, start)
    if resume:
        for k in range(1, 1000):
            old = run_dir / PROGRESS_FILE.replace(".csv", f".{k}.csv")
            if not old.exists():
                if (run_dir / PROGRESS_FILE).exists():
                    os.replace(run_dir / PROGRESS_FILE, old)
                break
    model.set_logger(make_logger(cfg, run_dir, log["sb3_log"]))
    t0 = time.time()
    final = run_dir / MODEL_FILE
    extra = log["callback"]
    saver = CheckpointAndLog(run_dir, cfg.checkpoint_freq)
    callbacks = [saver,
                 TrainingLog(monitor, cfg.name, cfg.n_timesteps, every_s=log["log_every"]),
                 *([] if extra is None else [extra] if isinstance(extra, BaseCallback) else extra)]
    try:
        model.learn(cfg.n_timesteps - model.num_timesteps, callback=callbacks, progress_bar=progress_bar,
                    reset_num_timesteps=not resume)
    except KeyboardInterrupt:
        _finish(model, final, meta, meta_path, t0, True, saver.trained)  # the newest state, resumable
        raise
    finally:
        venv.close()
    _finish(model, final, meta, meta_path, t0, False, saver.trained)
    return final
