"""Builders shared by training, evaluation and rendering: a configuration's env, vector env,
screen, model, and the trained controller of a run dir.

Everything that turns a :class:`~gbsrl_sb3.run.config.TrainConfig` into objects lives here, so
that :mod:`gbsrl_sb3.run.train` keeps only the training loop and :mod:`gbsrl_sb3.run.evaluate`
only the protocol.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from envs import coop_nav_v0
from gbsrl_sb3.run.config import TrainConfig, import_path, read_run_config_file, resolve_policy_kwargs
from gbsrl_sb3.store.rundir import CONFIG_FILE, MODEL_FILE
from gbsrl_sb3.safety.adapter import ScreenAdapter
from gbsrl_sb3.safety.cblf import CBLFConfig
from gbsrl_sb3.vec_env import make_vec_env

Controller = Callable[[np.ndarray], tuple[np.ndarray, "np.ndarray | None"]]
"""``act(rows [R, obs]) -> (executed actions [R, 2], intervened [R] or None without a screen)``."""


def make_env_fn(cfg: TrainConfig, **overrides: Any) -> Callable[[], Any]:
    """A builder of one world of the configuration's env (``overrides`` win).

    :param cfg: the configuration
    :param overrides: scenario keys, e.g. ``arrival_distance=1.0``
    :return: a zero-argument function returning the ParallelEnv
    """
    kwargs = {**cfg.env, **overrides}
    scenario = kwargs.pop("scenario")
    return lambda: coop_nav_v0.parallel_env(scenario, **kwargs)


def screen_config(cfg: TrainConfig, world: Any) -> CBLFConfig | None:
    """The screen's :class:`~gbsrl_sb3.safety.cblf.CBLFConfig` of a configuration, or None without screen.

    :param cfg: the configuration
    :param world: one world of its env (it offers the robot, LiDAR and dt)
    """
    return None if cfg.screen is None else CBLFConfig.from_env(world, **cfg.screen)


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
    config = screen_config(cfg, probe)
    if config is not None:
        from gbsrl_sb3.safety.wrappers import CBLFVecEnvWrapper

        venv = CBLFVecEnvWrapper(venv, config)  # the maps come from the specs the worlds offer
    return venv, probe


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
    if isinstance(policy, type) and "layout" in inspect.signature(policy).parameters:
        policy_kwargs.setdefault("layout", probe.layout)  # graph policies: the env's layout, whatever its beam count
    return algo(policy, venv, seed=cfg.seed, device=cfg.device, verbose=0, policy_kwargs=policy_kwargs,
                **cfg.hyperparams, **extra)


def load_trained(run_dir: str | Path, model_path: str | Path | None = None) -> tuple[TrainConfig, Any]:
    """The configuration and a trained model of a run dir.

    :param run_dir: a dir written by ``gbsrl train``
    :param model_path: the model to load (default: the run's final ``model.zip``)
    :return: (config, model)
    """
    run_dir = Path(run_dir)
    model_path = Path(model_path) if model_path is not None else run_dir / MODEL_FILE
    for path in (run_dir / CONFIG_FILE, model_path):
        if not path.is_file():
            raise FileNotFoundError(f"{run_dir}: no {path.name}; is this a finished `gbsrl train` run dir?")
    cfg = read_run_config_file(run_dir / CONFIG_FILE)
    model = load_model(import_path(cfg.algo, "algo"), model_path)
    return cfg, model


def load_model(algo: type, path: str | Path, device: str = "cpu") -> Any:
    """``algo.load(path)``, also for models saved before ``critic_graph`` existed (version 0.2).

    Their GAT critic attended over R_c edges only; its state dict has no ``edge_weight``, and it
    is loaded as ``critic_graph="comm"``, which is what it was trained as.

    :param algo: the SB3 algorithm class
    :param path: a saved model (``.zip``)
    :param device: torch device
    :return: the model
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    from gbsrl_sb3.nn.policies import GraphActorCriticPolicy

    data, params, _ = load_from_zip_file(path, device=device)
    kwargs = dict(data.get("policy_kwargs") or {})
    policy = data.get("policy_class")
    custom = {}
    if (isinstance(policy, type) and issubclass(policy, GraphActorCriticPolicy) and kwargs.get("critic", "gat") == "gat"
            and "critic_graph" not in kwargs and not any(k.endswith("edge_weight") for k in params.get("policy", {}))):
        custom["policy_kwargs"] = {**kwargs, "critic_graph": "comm"}
    return algo.load(path, device=device, custom_objects=custom)


def make_controller(model: Any, cfg: TrainConfig, world: Any, deterministic: bool = True) -> Controller:
    """The deployed controller of a run: the policy, then the configuration's screen.

    :param model: an SB3 model
    :param cfg: its configuration
    :param world: one world of the env (it offers the screen's specs)
    :param deterministic: act with the policy's mean action (else sample it)
    :return: ``act(rows) -> (executed actions [R, 2], intervened [R] or None)``
    """
    config = screen_config(cfg, world)
    if config is None:
        return lambda rows: (model.predict(rows, deterministic=deterministic)[0], None)
    from gbsrl_sb3.safety.wrappers import screen_rows

    adapter = ScreenAdapter.for_layout(world.layout, world.robot, world.lidar)

    def act(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        actions = model.predict(rows, deterministic=deterministic)[0]
        executed, intervened, _ = screen_rows(actions, adapter.scan_fn(rows, None), config, adapter.to_unicycle,
                                              adapter.from_unicycle)
        return executed, intervened

    return act
