"""Builders shared by training, evaluation and rendering: a configuration's env, vector env,
screen, model, and the trained controller of a run dir.

Everything that turns a :class:`~gbsrl_sb3.run.config.TrainConfig` into objects lives here, so
that :mod:`gbsrl_sb3.run.train` keeps only the training loop and :mod:`gbsrl_sb3.run.evaluate`
only the protocol.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from envs import coop_nav_v0
from gbsrl_sb3.run.config import (
    TrainConfig,
    import_path,
    model_kwargs,
    policy_of,
    read_run_config_file,
    screen_config,
    spaces_of,
)
from gbsrl_sb3.safety.adapter import ScreenAdapter
from gbsrl_sb3.store.models import model_data, pickled_keys
from gbsrl_sb3.store.rundir import CONFIG_FILE, MODEL_FILE
from gbsrl_sb3.vec_env import make_vec_env


def make_env_fn(cfg: TrainConfig, **overrides: Any) -> Callable[[], Any]:
    """A builder of one world of the configuration's env (``overrides`` win).

    :param cfg: the configuration
    :param overrides: scenario keys, e.g. ``arrival_distance=1.0``
    :return: a zero-argument function returning the ParallelEnv
    """
    kwargs = {**cfg.env, **overrides}
    scenario = kwargs.pop("scenario")
    return lambda: coop_nav_v0.parallel_env(scenario, **kwargs)


def build_vec_env(cfg: TrainConfig, n_worlds: int, seed: int | None, **overrides: Any) -> tuple[VecEnv, Any]:
    """The shared-parameter vector env of a configuration, screened if it has a screen.

    :param cfg: the configuration
    :param n_worlds: worlds to stack
    :param seed: seed of the first reset
    :param overrides: scenario keys
    :return: the VecEnv and the world it was built from (specs, layout, spaces; do not step it)
    """
    base = make_vec_env(make_env_fn(cfg, **overrides), n_worlds, seed=seed)
    probe = base.world
    config = screen_config(cfg, probe)
    if config is None:
        return base, probe
    from gbsrl_sb3.safety.wrappers import CBLFVecEnvWrapper

    return CBLFVecEnvWrapper(base, config), probe  # the maps come from the specs the worlds offer


RUNTIME_STATE = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer")
"""What SB3 pickles of a model's run-time state; a loaded model starts it afresh (``learn`` resets the env)."""
SCHEDULES = ("lr_schedule",)
"""Pickled functions that SB3 rebuilds from plain numbers when it sets a loaded model up."""


def rebuilt_objects(cfg: TrainConfig, algo: type, data: dict[str, Any], world: Any, params: dict[str, Any],
                    path: Path, trust: bool = False) -> dict[str, Any]:
    """Every object a model zip would unpickle, rebuilt from the run's configuration instead.

    SB3 keeps the policy class, its keyword arguments, the spaces, schedules, buffer classes and
    action noise of a model as cloudpickle inside the zip: loading them runs whatever code the file
    carries. Here each is made again the way training made it (:func:`make_model`), and
    ``algo.load(custom_objects=...)`` never unpickles them. A pickled key not rebuilt here is
    refused unless ``trust``, when SB3 unpickles it (only for a file you made yourself).

    :param cfg: the run's configuration
    :param algo: its algorithm class
    :param data: the zip's ``data`` as JSON (:func:`~gbsrl_sb3.store.models.model_data`)
    :param world: one world of the run's env (its spaces and layout)
    :param params: the zip's state dicts (for models saved before ``critic_graph`` existed)
    :param path: the zip, for messages
    :param trust: let SB3 unpickle the keys that cannot be rebuilt
    :return: the ``custom_objects`` of ``algo.load``
    """
    observation_space, action_space = spaces_of(world)
    kwargs = model_kwargs(cfg, world.layout, action_space)
    if _before_critic_graph(policy_of(cfg), kwargs["policy_kwargs"], params):
        kwargs["policy_kwargs"]["critic_graph"] = "comm"
    shell = algo(policy_of(cfg), None, _init_setup_model=False, **kwargs)
    custom: dict[str, Any] = {}
    unknown = []
    for key in pickled_keys(data):
        if key in RUNTIME_STATE or key in SCHEDULES:
            custom[key] = None
        elif key == "observation_space":
            custom[key] = observation_space
        elif key == "action_space":
            custom[key] = action_space
        elif key == "policy_kwargs":
            custom[key] = dict(shell.policy_kwargs)  # SB3 deletes 'device' from it
        elif key in vars(shell):
            custom[key] = vars(shell)[key]
        else:
            unknown.append(key)
    if unknown and not trust:
        raise ValueError(f"{path}: the model file holds pickled objects that cannot be rebuilt from {CONFIG_FILE} "
                         f"({', '.join(unknown)}); unpickling them runs code from the file. Pass --trust (trust=True) "
                         "only for a model you made yourself")
    return custom


def _before_critic_graph(policy: Any, policy_kwargs: dict[str, Any], params: dict[str, Any]) -> bool:
    """A GAT critic saved before ``critic_graph`` existed: it attended over R_c edges only (no
    ``edge_weight`` in its state dict) and loads as ``critic_graph="comm"``, what it was trained as."""
    from gbsrl_sb3.nn.policies import GraphActorCriticPolicy

    return (isinstance(policy, type) and issubclass(policy, GraphActorCriticPolicy)
            and policy_kwargs.get("critic", "gat") == "gat" and "critic_graph" not in policy_kwargs
            and not any(k.endswith("edge_weight") for k in params.get("policy", {})))


def make_model(cfg: TrainConfig, algo: type, venv: VecEnv, probe: Any) -> Any:
    """A new SB3 model of a configuration (graph policies get the env's layout).

    :param cfg: the configuration
    :param algo: its algorithm class
    :param venv: the training env
    :param probe: one world of the env
    :return: the model
    """
    return algo(policy_of(cfg), venv, **model_kwargs(cfg, probe.layout, venv.action_space))


def load_model(cfg: TrainConfig, path: str | Path, world: Any, device: str = "cpu", trust: bool = False) -> Any:
    """A saved model of a run, loaded without unpickling anything from the file (see :func:`rebuilt_objects`).

    :param cfg: the run's configuration
    :param path: a saved model (``.zip``)
    :param world: one world of the run's env
    :param device: torch device
    :param trust: let SB3 unpickle what cannot be rebuilt (only for a file you made yourself)
    :return: the model
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    path = Path(path)
    algo = import_path(cfg.algo, "algo")
    data = model_data(path)
    try:
        _, params, _ = load_from_zip_file(path, device=device, load_data=False)  # torch.load(weights_only=True)
    except Exception as err:  # a truncated or corrupt .pth fails in many ways inside torch
        raise ValueError(f"{path}: its weights do not load ({type(err).__name__}: {str(err).splitlines()[0]})") from None
    custom = rebuilt_objects(cfg, algo, data, world, params or {}, path, trust)
    try:
        return algo.load(path, device=device, custom_objects=custom)
    except (RuntimeError, KeyError, ValueError) as err:  # weights that do not fit the configuration's policy
        raise ValueError(f"{path}: does not load as {cfg.algo} with {cfg.policy} "
                         f"({type(err).__name__}: {str(err).splitlines()[0]})") from None


def check_trained(run_dir: str | Path, model_path: str | Path | None = None) -> Path:
    """Check that a run dir holds its ``config.yml`` and the model to load, before anything is done with it.

    :param run_dir: a dir written by ``gbsrl train``
    :param model_path: the model (default: the run's final ``model.zip``)
    :return: the model's path
    :raises FileNotFoundError: naming the run dir and what it lacks
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run dir")
    model_path = Path(model_path) if model_path is not None else run_dir / MODEL_FILE
    for path in (run_dir / CONFIG_FILE, model_path):
        if not path.is_file():
            raise FileNotFoundError(f"{run_dir}: no {path.name}; is this a finished `gbsrl train` run dir?")
    return model_path


def load_trained(run_dir: str | Path, model_path: str | Path | None = None, trust: bool = False) -> tuple[TrainConfig, Any]:
    """The configuration and a trained model of a run dir (nothing unpickled, see :func:`load_model`).

    :param run_dir: a dir written by ``gbsrl train``
    :param model_path: the model to load (default: the run's final ``model.zip``)
    :param trust: let SB3 unpickle what cannot be rebuilt from ``config.yml``
    :return: (config, model)
    """
    run_dir, model_path = Path(run_dir), check_trained(run_dir, model_path)
    cfg = read_run_config_file(run_dir / CONFIG_FILE)
    return cfg, load_model(cfg, model_path, make_env_fn(cfg)(), cfg.device, trust)


class Screened(NamedTuple):
    """One step of a controller for a batch of rows."""

    actions: np.ndarray
    """``[R, 2]`` the executed actions, in the env's action space"""
    intervened: np.ndarray | None
    """``[R]`` the screen replaced the policy's action (None without a screen)"""
    unverified: np.ndarray | None
    """``[R]`` the executed action's h < 0: not even the stop could be verified (None without a screen)"""


class Controller:
    """The deployed controller of a run: the policy, then the configuration's screen.

    ``controller(rows)`` gives ``(executed actions, intervened)``, :meth:`step` the whole
    :class:`Screened` step. With a screen whose ``liveness`` is ``"escape"`` the controller keeps
    each robot's liveness state (:class:`gbsrl_sb3.safety.liveness.SlotLiveness`) by its *slot*: the
    ``index`` a caller gives each row (default: its position), started afresh by :meth:`reset`
    when that robot's episode starts.

    :param model: an SB3 model (or policy: ``predict``)
    :param cfg: its configuration
    :param world: one world of the env (it offers the screen's specs)
    :param deterministic: act with the policy's mean action (else sample it)
    """

    def __init__(self, model: Any, cfg: TrainConfig, world: Any, deterministic: bool = True) -> None:
        reads = getattr(getattr(model, "policy", model), "layout", None)
        if reads is not None and reads != getattr(world, "layout", reads):
            raise ValueError(f"Controller: the policy reads rows of {reads}, the world's are {world.layout}; rebuild it for "
                             "them with gbsrl_sb3.run.scale.with_layout(policy, layout) (the same weights)")
        self.model, self.deterministic = model, deterministic
        self.screen = screen_config(cfg, world)
        self._adapter = None if self.screen is None else ScreenAdapter.for_layout(world.layout, world.robot, world.lidar)
        self.liveness = None
        """The liveness state by slot (:class:`gbsrl_sb3.safety.liveness.SlotLiveness`; a screen with
        ``liveness="escape"``), else None."""
        if self.screen is not None and self.screen.liveness == "escape":
            from gbsrl_sb3.safety.liveness import SlotLiveness

            self.liveness = SlotLiveness(self.screen)
        self.last_h: np.ndarray | None = None
        """``[R]`` h of eq. (8) of the actions executed at the last :meth:`step`, metres (None without a screen)."""

    def reset(self, index: Any = None) -> None:
        """Start the liveness state of these slots afresh (a new episode); None: every slot."""
        if self.liveness is not None:
            self.liveness.reset(index)

    def step(self, rows: np.ndarray, index: Any = None) -> Screened:
        """The policy's actions for ``rows`` ``[R, obs]``, screened.

        :param rows: observation rows
        :param index: ``[R]`` each row's slot in the liveness state (default: ``0 .. R-1``)
        :return: executed actions, and the screen's flags
        """
        actions = self.model.predict(rows, deterministic=self.deterministic)[0]
        if self.screen is None:
            return Screened(actions, None, None)
        from gbsrl_sb3.safety.cblf import screen_rows

        a = self._adapter
        scan = a.scan_fn(rows, None)
        if self.liveness is None:
            executed, intervened, h = screen_rows(actions, scan, self.screen, a.to_unicycle, a.from_unicycle)
            self.last_h = h
            return Screened(executed, intervened, h < 0.0)
        executed, intervened, h, _ = self.liveness.step(
            actions, lambda nominal, turn: screen_rows(nominal, scan, self.screen, a.to_unicycle, a.from_unicycle, turn),
            a.to_unicycle, a.from_unicycle, index, scans=lambda k: np.asarray(scan)[k])
        self.last_h = h
        return Screened(executed, intervened, h < 0.0)

    def __call__(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``(executed actions [R, 2], intervened [R] or None without a screen)`` for ``rows``."""
        step = self.step(rows)
        return step.actions, step.intervened


def make_controller(model: Any, cfg: TrainConfig, world: Any, deterministic: bool = True) -> Controller:
    """The deployed controller of a run (:class:`Controller`): the policy, then the configuration's screen.

    :param model: an SB3 model
    :param cfg: its configuration
    :param world: one world of the env (it offers the screen's specs)
    :param deterministic: act with the policy's mean action (else sample it)
    :return: ``act(rows) -> (executed actions [R, 2], intervened [R] or None)``; ``act.step(rows)`` adds
        the unverified flags
    """
    return Controller(model, cfg, world, deterministic)
