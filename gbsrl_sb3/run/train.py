"""One-command training: env -> SuperSuit vector env -> screen -> WorldMonitor -> SB3.

``train(cfg, run_dir)`` fills a run dir (its files: :mod:`gbsrl_sb3.store.rundir`) with the
configuration, provenance (command, commit, versions, machine, times), SB3's progress log, the
per-world-episode monitor, a checkpoint every ``checkpoint_freq`` timesteps and the final model.
Every file is written atomically; one process owns a run dir at a time; ``resume=True``
continues from the newest saved state with the same timestep count (see :func:`train`).
The builders it uses are in :mod:`gbsrl_sb3.run.build`.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger, make_output_format
from stable_baselines3.common.vec_env import VecEnv, VecNormalize, unwrap_vec_wrapper

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.run.build import build_vec_env, load_model, make_model
from gbsrl_sb3.run.config import TrainConfig, import_path, read_run_config_file
from gbsrl_sb3.run.monitor import WorldMonitor
from gbsrl_sb3.run.progress import TrainingLog
from gbsrl_sb3.safety.wrappers import CBLFVecEnvWrapper
from gbsrl_sb3.store.diff import config_differences, show_differences
from gbsrl_sb3.store.provenance import git_commit, versions
from gbsrl_sb3.store.rundir import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    LOCK_FILE,
    META_FILE,
    MODEL_FILE,
    MONITOR_FILE,
    PROGRESS_FILE,
    RunDirLock,
    checkpoint_path,
    holds_a_run,
    mark_eval_stale,
    save_model,
    saved_models,
    vecnormalize_path,
    write_json,
)


class CheckpointAndLog(BaseCallback):
    """Saves a checkpoint every ``freq`` timesteps (atomically, with the VecNormalize stats)
    and records the screen's intervention rate per rollout as ``screen/intervention_rate``.

    :param run_dir: the run dir
    :param freq: timesteps between checkpoints
    """

    def __init__(self, run_dir: Path, freq: int) -> None:
        super().__init__()
        self.run_dir, self.freq = run_dir, freq
        self._last = 0
        self._counts = (0, 0)

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps - self.num_timesteps % self.freq
        self._screen = unwrap_vec_wrapper(self.training_env, CBLFVecEnvWrapper)

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.freq:
            self._last = self.num_timesteps - self.num_timesteps % self.freq
            save_model(self.model, checkpoint_path(self.run_dir, self.num_timesteps))
        return True

    def _on_rollout_end(self) -> None:
        if self._screen is not None:
            n, k = self._screen.n_steps, self._screen.n_interventions
            dn, dk = n - self._counts[0], k - self._counts[1]
            self._counts = (n, k)
            if dn:
                self.logger.record("screen/intervention_rate", dk / dn)


def _finish(model: Any, final: Path, meta: dict, meta_path: Path, t0: float, interrupted: bool) -> None:
    """Save the model as the run's final one and close the segment in ``meta.json``."""
    save_model(model, final)
    meta["segments"][-1].update(finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"), wall_seconds=round(time.time() - t0, 1),
                                timesteps=int(model.num_timesteps), interrupted=interrupted)
    write_json(meta_path, meta)


def _load_newest(algo: type, saved: list[tuple[int, Path]], device: str) -> tuple[int, Path, Any]:
    """Load the newest saved model that loads; a corrupt one is skipped with a warning."""
    for k, (timesteps, path) in enumerate(saved):
        try:
            return timesteps, path, load_model(algo, path, device)
        except Exception as err:  # a truncated or corrupt zip fails in many ways inside SB3 / torch
            nxt = f"falling back to {saved[k + 1][1].name}" if k + 1 < len(saved) else "no older one is left"
            warnings.warn(f"--resume: {path} does not load ({type(err).__name__}: {err}); {nxt}")
    raise FileNotFoundError(f"--resume: no saved model of {saved[0][1].parent} loads")


def train(cfg: TrainConfig, run_dir: str | Path, resume: bool = False, progress_bar: bool = True,
          command: str | None = None, verbose: int = 1, log_every: float | None = 30.0, sb3_log: bool = False,
          callback: BaseCallback | list[BaseCallback] | None = None) -> Path:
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
    :return: the final model's path

    TensorBoard: with ``hyperparams.tensorboard_log=DIR`` the same entries as ``progress.csv``
    (success, collision, timeout and intervention rates included) go to ``DIR/<name>_seed<seed>``.
    """
    run_dir = Path(run_dir)
    say = print if verbose else (lambda *_: None)
    created = not run_dir.exists()
    with RunDirLock(run_dir):
        try:
            return _train_locked(cfg, run_dir, resume, progress_bar, command, say,
                                 dict(log_every=log_every if verbose else None, sb3_log=sb3_log, callback=callback))
        except BaseException:
            if created and {p.name for p in run_dir.iterdir()} <= {LOCK_FILE}:  # a bad config leaves nothing behind
                (run_dir / LOCK_FILE).unlink(missing_ok=True)
                run_dir.rmdir()
            raise


def _train_locked(cfg: TrainConfig, run_dir: Path, resume: bool, progress_bar: bool, command: str | None,
                  say: Any, log: dict) -> Path:
    """:func:`train` once the run dir's lock is held."""
    saved = saved_models(run_dir)
    if resume and not saved and not (run_dir / CONFIG_FILE).exists():
        raise FileNotFoundError(f"--resume: {run_dir} has no checkpoint to resume from "
                                f"(looked in {run_dir / CHECKPOINT_DIR})")
    if not resume and holds_a_run(run_dir):
        raise FileExistsError(f"--run-dir: {run_dir} already holds a run; pass --resume to continue it "
                              "or choose another --run-dir")
    if resume:
        saved_cfg, now = read_run_config_file(run_dir / CONFIG_FILE).to_dict(), cfg.to_dict()
        changed = config_differences(saved_cfg, now, allow=("n_timesteps",))
        if changed:
            raise ValueError(f"--resume: {show_differences(saved_cfg, now, changed)} differ from "
                             f"{run_dir / CONFIG_FILE}; only n_timesteps may change")
        if saved and saved[0][0] >= cfg.n_timesteps:
            say(f"{run_dir}: already trained to {saved[0][0]} timesteps (n_timesteps={cfg.n_timesteps}); "
                "nothing to do (raise --timesteps to train further)")
            return saved[0][1]

    # everything that can fail on a bad config is built before anything is written
    algo = import_path(cfg.algo, "algo")
    start, from_path, model = 0, None, None
    if resume and saved:
        start, from_path, model = _load_newest(algo, saved, cfg.device)
    venv, probe = build_vec_env(cfg, cfg.n_worlds, cfg.seed + start)  # a resumed segment: fresh worlds, not a replay
    monitor = venv = WorldMonitor(venv, probe.config.n_agents)
    if model is not None:
        if cfg.scale_reward:
            stats = vecnormalize_path(from_path)
            if not stats.exists():
                raise FileNotFoundError(f"--resume: {stats} is missing; the model's reward statistics are needed")
            venv = VecNormalize.load(str(stats), venv)
        model.set_env(venv)
        model.set_random_seed(cfg.seed + start)
        if hasattr(model, "replay_buffer"):
            warnings.warn("--resume: SB3 does not save replay buffers; the buffer refills before updates resume")
            model.learning_starts = model.num_timesteps + cfg.hyperparams.get("learning_starts", 100)
        say(f"{run_dir}: resuming from {from_path.relative_to(run_dir)} at {start} timesteps")
    else:
        if cfg.scale_reward:
            venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=cfg.hyperparams.get("gamma", 0.99))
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
    callbacks = [CheckpointAndLog(run_dir, cfg.checkpoint_freq),
                 TrainingLog(monitor, cfg.name, cfg.n_timesteps, every_s=log["log_every"]),
                 *([] if extra is None else [extra] if isinstance(extra, BaseCallback) else extra)]
    try:
        model.learn(cfg.n_timesteps - model.num_timesteps, callback=callbacks, progress_bar=progress_bar,
                    reset_num_timesteps=not resume)
    except KeyboardInterrupt:
        _finish(model, final, meta, meta_path, t0, interrupted=True)  # the newest state, resumable
        raise
    finally:
        venv.close()
    _finish(model, final, meta, meta_path, t0, interrupted=False)
    return final
