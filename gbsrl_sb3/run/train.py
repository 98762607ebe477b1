"""One-command training: env -> SuperSuit vector env -> screen -> WorldMonitor -> SB3.

``train(cfg, run_dir)`` fills a run dir (its files: :mod:`gbsrl_sb3.run.rundir`) with the
configuration, provenance (command, commit, versions, machine, times), SB3's progress log, the
per-world-episode monitor, a checkpoint every ``checkpoint_freq`` timesteps and the final model.
Every file is written atomically; ``resume=True`` continues from the last checkpoint with the
same timestep count. The builders it uses are in :mod:`gbsrl_sb3.run.build`.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.run.build import build_vec_env, make_model
from gbsrl_sb3.run.config import TrainConfig, import_path, read_run_config_file
from gbsrl_sb3.run.monitor import WorldMonitor
from gbsrl_sb3.run.rundir import (
    CONFIG_FILE,
    META_FILE,
    MODEL_FILE,
    MONITOR_FILE,
    PROGRESS_FILE,
    checkpoint_path,
    checkpoints,
    save_model,
    vecnormalize_path,
    write_json,
)


def find_wrapper(venv: VecEnv, cls: type) -> Any:
    """The first wrapper of type ``cls`` in a VecEnv chain, or None."""
    while isinstance(venv, VecEnvWrapper):
        if isinstance(venv, cls):
            return venv
        venv = venv.venv
    return venv if isinstance(venv, cls) else None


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
        self._screen = None
        try:
            from gbsrl_sb3.safety.wrappers import CBLFVecEnvWrapper

            self._screen = find_wrapper(self.training_env, CBLFVecEnvWrapper)
        except ImportError:
            pass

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


def git_commit() -> str:
    """The current git commit of the project (with ``-dirty`` if the tree has changes)."""
    root = Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True,
                               text=True, check=True).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def versions() -> dict[str, str]:
    """Versions of Python and of the libraries a result depends on."""
    import gymnasium
    import numpy
    import pettingzoo
    import stable_baselines3
    import supersuit
    import torch

    mods = (gymnasium, numpy, pettingzoo, stable_baselines3, supersuit, torch)
    return {"python": platform.python_version(), **{m.__name__: m.__version__ for m in mods}}


def train(cfg: TrainConfig, run_dir: str | Path, resume: bool = False, progress_bar: bool = True,
          command: str | None = None) -> Path:
    """Train one configuration into a run dir.

    :param cfg: the configuration (see :func:`gbsrl_sb3.run.config.load_config`)
    :param run_dir: where everything is written
    :param resume: continue from the run dir's last checkpoint
    :param progress_bar: show SB3's progress bar
    :param command: the command line to record (default: this process's)
    :return: the final model's path
    """
    run_dir = Path(run_dir)
    found = checkpoints(run_dir)
    if resume and not found:
        raise FileNotFoundError(f"--resume: {run_dir} has no checkpoint to resume from (looked in {run_dir / 'checkpoints'})")
    if not resume and (found or (run_dir / MODEL_FILE).exists()):
        raise FileExistsError(f"--run-dir: {run_dir} already holds a run; pass --resume to continue it "
                              "or choose another --run-dir")
    if resume:
        saved, now = read_run_config_file(run_dir / CONFIG_FILE).to_dict(), cfg.to_dict()
        changed = sorted(k for k in set(saved) | set(now) if k != "n_timesteps" and saved.get(k) != now.get(k))
        if changed:
            raise ValueError(f"--resume: {', '.join(changed)} differ from {run_dir / CONFIG_FILE}; "
                             "only n_timesteps may change")
    # everything that can fail on a bad config is built before the run dir is touched
    start = found[-1][0] if resume else 0
    seed = cfg.seed + start  # a resumed segment continues with fresh worlds and noise, not a replay
    venv, probe = build_vec_env(cfg, cfg.n_worlds, seed)
    monitor = venv = WorldMonitor(venv, probe.config.n_agents)
    algo = import_path(cfg.algo, "algo")
    if cfg.normalize_reward:
        stats = vecnormalize_path(found[-1][1]) if resume else None
        if stats is not None and not stats.exists():
            raise FileNotFoundError(f"--resume: {stats} is missing; the checkpoint's reward statistics are needed")
        venv = (VecNormalize.load(str(stats), venv) if stats is not None
                else VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=cfg.hyperparams.get("gamma", 0.99)))
    if resume:
        model = algo.load(found[-1][1], env=venv, device=cfg.device)
        model.set_random_seed(seed)
        if hasattr(model, "replay_buffer"):
            warnings.warn("--resume: SB3 does not save replay buffers; the buffer refills before updates resume")
            model.learning_starts = model.num_timesteps + cfg.hyperparams.get("learning_starts", 100)
    else:
        model = make_model(cfg, algo, venv, probe)

    run_dir.mkdir(parents=True, exist_ok=True)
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
    model.set_logger(configure(str(run_dir), ["csv"]))
    t0 = time.time()
    try:
        model.learn(cfg.n_timesteps - model.num_timesteps, callback=CheckpointAndLog(run_dir, cfg.checkpoint_freq),
                    progress_bar=progress_bar, reset_num_timesteps=not resume)
    finally:
        venv.close()
    final = run_dir / MODEL_FILE
    save_model(model, final)
    meta["segments"][-1].update(finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"), wall_seconds=round(time.time() - t0, 1),
                                timesteps=int(model.num_timesteps))
    write_json(meta_path, meta)
    return final
