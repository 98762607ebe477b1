"""One-command training: env -> SuperSuit vector env -> CBLF screen -> WorldMonitor -> SB3.

``train(cfg, run_dir)`` writes into the run dir::

    config.yml        the resolved configuration
    meta.json         command, git commit, versions, machine, start / end times
    monitor.csv       one row per world episode (gbsrl_sb3.monitor)
    progress.csv      SB3's logger (a resumed run keeps the earlier one as progress.<k>.csv)
    checkpoints/      model_<timesteps>.zip every checkpoint_freq timesteps (+ vecnormalize)
    model.zip         the final model (+ model_vecnormalize.pkl when rewards are normalised)

Every file is written atomically; ``resume=True`` continues from the last checkpoint with
the same timestep count.
"""

from __future__ import annotations

import json
import os
import platform
import re
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize

from envs import coop_nav_v0
from gbsrl_sb3.config import TrainConfig, import_path, resolve_policy_kwargs
from gbsrl_sb3.dataclass_io import read_yaml_mapping
from gbsrl_sb3.monitor import WorldMonitor
from gbsrl_sb3.results import atomic_write
from gbsrl_sb3.vec_env import make_vec_env

CKPT_RE = re.compile(r"model_(\d+)\.zip$")


def make_env_fn(cfg: TrainConfig, **overrides: Any):
    """A builder of one world of the configuration's env (``overrides`` win).

    :param cfg: the configuration
    :param overrides: scenario keys, e.g. ``arrival_distance=1.0``
    :return: a zero-argument function returning the ParallelEnv
    """
    kwargs = {**cfg.env, **overrides}
    scenario = kwargs.pop("scenario")
    return lambda: coop_nav_v0.parallel_env(scenario, **kwargs)


def screen_config(cfg: TrainConfig, probe: Any):
    """The :class:`gbsrl_sb3.cblf.CBLFConfig` of a configuration, or None without screen.

    :param cfg: the configuration
    :param probe: one world of its env (for the robot, LiDAR and dt)
    """
    if cfg.screen is None:
        return None
    from gbsrl_sb3.cblf import CBLFConfig

    return CBLFConfig.from_specs(probe.robot, probe.lidar, probe.dt, **cfg.screen)


def build_vec_env(cfg: TrainConfig, n_worlds: int, seed: int | None, **overrides: Any) -> tuple[VecEnv, Any]:
    """The shared-parameter vector env of a configuration, screened if it has a screen.

    :param cfg: the configuration
    :param n_worlds: worlds to stack
    :param seed: seed of the first reset
    :param overrides: scenario keys
    :return: the VecEnv and one probe world (specs, layout)
    """
    env_fn = make_env_fn(cfg, **overrides)
    probe = env_fn()
    venv: VecEnv = make_vec_env(env_fn, n_worlds, seed=seed)
    screen = screen_config(cfg, probe)
    if screen is not None:
        from gbsrl_sb3.wrappers import CBLFVecEnvWrapper, coop_nav_defaults

        venv = CBLFVecEnvWrapper(venv, screen, *coop_nav_defaults(probe.layout, probe.robot, probe.lidar))
    return venv, probe


def find_wrapper(venv: VecEnv, cls: type) -> Any:
    """The first wrapper of type ``cls`` in a VecEnv chain, or None."""
    while isinstance(venv, VecEnvWrapper):
        if isinstance(venv, cls):
            return venv
        venv = venv.venv
    return venv if isinstance(venv, cls) else None


def checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """Checkpoints of a run dir, oldest first, as (timesteps, path)."""
    found = [(int(m.group(1)), p) for p in (run_dir / "checkpoints").glob("model_*.zip") if (m := CKPT_RE.search(p.name))]
    return sorted(found)


class CheckpointAndLog(BaseCallback):
    """Saves a checkpoint every ``freq`` timesteps (atomically, with the VecNormalize stats)
    and records the screen's intervention rate per rollout as ``screen/intervention_rate``.

    :param run_dir: the run dir
    :param freq: timesteps between checkpoints
    """

    def __init__(self, run_dir: Path, freq: int) -> None:
        super().__init__()
        self.dir, self.freq = run_dir / "checkpoints", freq
        self._last = 0
        self._counts = (0, 0)

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps - self.num_timesteps % self.freq
        self._screen = None
        try:
            from gbsrl_sb3.wrappers import CBLFVecEnvWrapper

            self._screen = find_wrapper(self.training_env, CBLFVecEnvWrapper)
        except ImportError:
            pass

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.freq:
            self._last = self.num_timesteps - self.num_timesteps % self.freq
            save_model(self.model, self.dir / f"model_{self.num_timesteps}.zip")
        return True

    def _on_rollout_end(self) -> None:
        if self._screen is not None:
            n, k = self._screen.n_steps, self._screen.n_interventions
            dn, dk = n - self._counts[0], k - self._counts[1]
            self._counts = (n, k)
            if dn:
                self.logger.record("screen/intervention_rate", dk / dn)


def vecnormalize_path(model_path: Path) -> Path:
    """Where the VecNormalize statistics of a saved model lie: ``<stem>_vecnormalize.pkl``."""
    return model_path.with_name(f"{model_path.stem}_vecnormalize.pkl")


def save_model(model: Any, path: Path) -> None:
    """Save a model (and its VecNormalize stats beside it) atomically; the stats are written
    first, so a model zip on disk always has its stats."""
    path.parent.mkdir(parents=True, exist_ok=True)
    norm = model.get_vec_normalize_env()
    if norm is not None:
        tmp_pkl = path.with_name(f".{path.stem}.tmp.pkl")
        norm.save(tmp_pkl)
        os.replace(tmp_pkl, vecnormalize_path(path))
    tmp = path.with_name(f".{path.stem}.tmp.zip")
    model.save(tmp)
    os.replace(tmp, path)


def git_commit() -> str:
    """The current git commit of the project (with ``-dirty`` if the tree has changes)."""
    root = Path(__file__).resolve().parents[1]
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


def make_model(cfg: TrainConfig, algo: type, venv: VecEnv, probe: Any) -> Any:
    """A new SB3 model of a configuration (graph policies get the env's layout).

    :param cfg: the configuration
    :param algo: its algorithm class
    :param venv: the training env
    :param probe: one world of the env
    :return: the model
    """
    policy = import_path(cfg.policy, "policy") if "." in cfg.policy else cfg.policy
    extra = {}
    if cfg.action_noise_std is not None:
        from stable_baselines3.common.noise import NormalActionNoise

        dim = venv.action_space.shape[0]
        extra["action_noise"] = NormalActionNoise(np.zeros(dim), np.full(dim, cfg.action_noise_std))
    policy_kwargs = resolve_policy_kwargs(cfg.policy_kwargs)
    from gbsrl_sb3.policies import GraphActorCriticPolicy

    if isinstance(policy, type) and issubclass(policy, GraphActorCriticPolicy):
        policy_kwargs.setdefault("layout", probe.layout)  # the env's layout, whatever its beam count
    return algo(policy, venv, seed=cfg.seed, device=cfg.device, verbose=0, policy_kwargs=policy_kwargs,
                **cfg.hyperparams, **extra)


def train(cfg: TrainConfig, run_dir: str | Path, resume: bool = False, progress_bar: bool = True,
          command: str | None = None) -> Path:
    """Train one configuration into a run dir.

    :param cfg: the configuration (see :func:`gbsrl_sb3.config.load_config`)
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
    if not resume and (found or (run_dir / "model.zip").exists()):
        raise FileExistsError(f"--run-dir: {run_dir} already holds a run; pass --resume to continue it "
                              "or choose another --run-dir")
    if resume:
        saved, now = read_yaml_mapping(run_dir / "config.yml", "config file"), cfg.to_dict()
        changed = sorted(k for k in set(saved) | set(now) if k != "n_timesteps" and saved.get(k) != now.get(k))
        if changed:
            raise ValueError(f"--resume: {', '.join(changed)} differ from {run_dir / 'config.yml'}; "
                             "only n_timesteps may change")
    # everything that can fail on a bad config is built before the run dir is touched
    start = found[-1][0] if resume else 0
    seed = cfg.seed + start  # a resumed segment continues with fresh worlds and noise, not a replay
    venv, probe = build_vec_env(cfg, cfg.n_envs, seed)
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
    atomic_write(run_dir / "config.yml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    meta_path = run_dir / "meta.json"
    meta = json.loads(meta_path.read_text()) if resume and meta_path.exists() else {}
    meta.setdefault("segments", []).append({
        "command": command or " ".join(sys.argv), "commit": git_commit(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "resumed_from": start if resume else None, "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "versions": versions(),
    })
    atomic_write(meta_path, json.dumps(meta, indent=2))
    monitor.start_file(run_dir / "monitor.csv", start)
    if resume:
        for k in range(1, 1000):
            old = run_dir / f"progress.{k}.csv"
            if not old.exists():
                if (run_dir / "progress.csv").exists():
                    os.replace(run_dir / "progress.csv", old)
                break
    model.set_logger(configure(str(run_dir), ["csv"]))
    t0 = time.time()
    try:
        model.learn(cfg.n_timesteps - model.num_timesteps, callback=CheckpointAndLog(run_dir, cfg.checkpoint_freq),
                    progress_bar=progress_bar, reset_num_timesteps=not resume)
    finally:
        venv.close()
    final = run_dir / "model.zip"
    save_model(model, final)
    meta["segments"][-1].update(finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"), wall_seconds=round(time.time() - t0, 1),
                                timesteps=int(model.num_timesteps))
    atomic_write(meta_path, json.dumps(meta, indent=2))
    return final
