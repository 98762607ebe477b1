"""Training configurations: one YAML file per runnable configuration under ``zoo/``.

The format follows RL Baselines3 Zoo where it fits (``n_timesteps``, ``policy_kwargs``,
algorithm hyperparameters) with classes named by import path::

    name: ours
    algo: stable_baselines3.PPO
    policy: gbsrl_sb3.nn.policies.GraphActorCriticPolicy
    n_timesteps: 2000000
    n_worlds: 8               # worlds stepped per process; SB3 rows = n_worlds x n_agents
    env: {scenario: random, n_agents: 4}
    screen: {r_safe: 0.2}     # CBLF screen settings (gbsrl_sb3.safety.cblf.CBLFConfig); null = none
    hyperparams: {n_steps: 256, batch_size: 1024}
    policy_kwargs: {actor: attention, critic: gat}
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import re
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gbsrl_sb3.dataclass_io import check_keys, from_dict, merge, read_yaml_mapping, suggest
from gbsrl_sb3.store.runconfig import check_run_name, upgrade_config

POLICY_CLASS_KEYS = ("activation_fn", "features_extractor_class", "optimizer_class")
"""``policy_kwargs`` keys whose value is a class given by import path."""


@dataclass
class TrainConfig:
    """One runnable configuration (a file in ``zoo/``)."""

    name: str
    """Configuration name: the label of its curves and table rows."""
    algo: str = "stable_baselines3.PPO"
    """Algorithm class by import path (any SB3 algorithm)."""
    policy: str = "gbsrl_sb3.nn.policies.GraphActorCriticPolicy"
    """Policy class by import path, or an SB3 alias such as ``MlpPolicy``."""
    n_timesteps: int = 1_000_000
    """Training budget in SB3 timesteps, i.e. agent-steps (rows stepped)."""
    n_worlds: int = 8
    """Number of worlds stepped in the training process (SB3 rows = ``n_worlds`` x ``env.n_agents``).
    RL Zoo calls this ``n_envs``; that key is still read, with a warning."""
    seed: int = 0
    """Seed of the algorithm, the networks and the worlds' first resets."""
    env: dict[str, Any] = field(default_factory=lambda: {"scenario": "random"})
    """``scenario`` (name or YAML path) plus any key of :class:`envs.scenario.ScenarioConfig`."""
    screen: dict[str, Any] | None = None
    """CBLF screen settings (keys of :class:`gbsrl_sb3.safety.cblf.CBLFConfig`), or None for no screen."""
    hyperparams: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the algorithm (``n_steps``, ``batch_size``, ``learning_rate`` ...)."""
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the policy; classes (``activation_fn`` ...) by import path."""
    scale_reward: bool = False
    """Reward scaling: divide rewards by a running std of the discounted return (SB3 ``VecNormalize``,
    ``norm_reward=True``). Not MAPPO's value normalisation, which is the policy's ``value_norm``
    (:mod:`gbsrl_sb3.nn.value_norm`). Its old name ``normalize_reward`` is still read, with a warning (CHANGELOG.md)."""
    action_noise_std: float | None = None
    """Gaussian exploration noise (std, in normalised action units) of TD3 / DDPG; None = none."""
    checkpoint_freq: int = 100_000
    """Save a checkpoint every this many timesteps (a killed run loses at most this much)."""
    device: str = "cpu"
    """Torch device."""

    def __post_init__(self) -> None:
        check_run_name(self.name)
        for key in ("n_timesteps", "n_worlds", "checkpoint_freq"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key}: must be >= 1, got {getattr(self, key)}")
        if not 0 <= self.seed < 2**31 - self.n_worlds:
            raise ValueError(f"seed: must be an integer in [0, 2**31 - n_worlds), got {self.seed}")
        if "scenario" not in self.env:
            self.env = {"scenario": "random", **self.env}

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping, as written to the run dir's ``config.yml``."""
        return asdict(self)


def import_path(path: str, where: str) -> Any:
    """Resolve ``package.module.Name`` to the object.

    :param path: dotted import path
    :param where: file and key, for the error message
    :return: the object
    """
    module, _, attr = str(path).rpartition(".")
    if not module:
        raise ValueError(f"{where}: {path!r} is not an import path like 'stable_baselines3.PPO'")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"{where}: cannot import {path!r}: {err}") from None


def set_dotted(data: dict, assignment: str) -> dict:
    """Apply one ``--set key.sub=value`` (value parsed as YAML) to a config mapping.

    :param data: the mapping read from the config file
    :param assignment: ``key=value`` with a dotted key
    :return: the updated mapping (a copy)
    """
    if "=" not in assignment:
        raise ValueError(f"--set {assignment!r}: expected key=value, e.g. hyperparams.n_steps=64")
    key, value = assignment.split("=", 1)
    node: Any = yaml.safe_load(value)
    for part in reversed(key.strip().split(".")):
        node = {part: node}
    return merge(data, node)


def upgrade_keys(data: dict, where: str, warn: bool = True) -> dict:
    """A config mapping with the keys and class paths of earlier versions under today's names
    (:func:`gbsrl_sb3.store.runconfig.upgrade_config`).

    :param data: the mapping read from a file
    :param where: the file, for messages
    :param warn: warn about each old name (a user's file); run dirs of earlier versions are upgraded silently
    :return: the upgraded mapping (a copy)
    """
    try:
        out, changes = upgrade_config(data)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    if warn:
        for key, old, new in changes:
            what = f"{old!r} is now called {new!r}" if key == "key" else f"{key}: {old!r} is now {new!r}"
            warnings.warn(f"{where}: {what}; please rename it", FutureWarning, stacklevel=3)
    return out


def read_run_config_file(path: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` of a run dir's ``config.yml`` (also one written by version 0.1).

    :param path: the file
    :return: the configuration, as it was trained
    """
    data = upgrade_keys(read_yaml_mapping(path, "config file"), str(path), warn=False)
    return from_dict(TrainConfig, data, where=str(path))


UNNAMED_OVERRIDES = ("seed", "n_timesteps", "name", "checkpoint_freq", "device")
"""Override keys that do not change what a run is (its seed, budget, bookkeeping): they stay out of its name."""


def override_name(name: str, overrides: list[str]) -> str:
    """The name of a run made with ``--set`` overrides: ``ours+env.n_agents=6``.

    A run trained with other settings than its zoo file must not share the file's name, or tables
    and plots would take it for another seed of it (they refuse such groups, see
    :func:`gbsrl_sb3.store.runconfig.check_seed_group`). Keys of :data:`UNNAMED_OVERRIDES` are left out;
    an explicit ``name=...`` override wins. The result is safe as a folder name.

    :param name: the config's own name
    :param overrides: the ``key=value`` assignments, in order
    :return: the run's name
    """
    parts = []
    for assignment in overrides:
        key, _, value = assignment.partition("=")
        if key.strip() == "name":
            return value.strip()
        if key.strip() not in UNNAMED_OVERRIDES:
            parts.append(re.sub(r"[^A-Za-z0-9._=,\-]+", "_", f"{key.strip()}={value.strip()}").strip("_"))
    return "+".join([name, *parts])


def load_config(path: str | Path, overrides: list[str] = ()) -> TrainConfig:
    """Read and validate a zoo config.

    :param path: the YAML file
    :param overrides: ``key=value`` assignments that win over the file
    :return: the validated configuration
    """
    path = Path(path)
    data = read_yaml_mapping(path, "config file")
    data.setdefault("name", path.stem)
    for assignment in overrides:
        data = set_dotted(data, assignment)
    data = upgrade_keys(data, str(path))
    cfg = from_dict(TrainConfig, data, where=str(path))
    validate(cfg, str(path))
    return cfg


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _int_at_least(low: int) -> Any:
    def rule(v: Any) -> str | None:
        return None if isinstance(v, int) and not isinstance(v, bool) and v >= low else f"must be an integer >= {low}"
    return rule


def _in_range(low: float, high: float, low_open: bool = False) -> Any:
    def rule(v: Any) -> str | None:
        ok = _number(v) and (v > low if low_open else v >= low) and v <= high
        return None if ok else f"must be a number in {'(' if low_open else '['}{low:g}, {high:g}]"
    return rule


def _positive(v: Any) -> str | None:
    return None if _number(v) and v > 0 else "must be a number > 0"


def _non_negative(v: Any) -> str | None:
    return None if _number(v) and v >= 0 else "must be a number >= 0"


def _ent_coef(v: Any) -> str | None:  # SAC also takes "auto" / "auto_<init>"
    return None if _non_negative(v) is None or (isinstance(v, str) and v.startswith("auto")) else \
        "must be a number >= 0 (or 'auto' for SAC)"


HYPERPARAM_RULES = {
    "n_steps": _int_at_least(1), "batch_size": _int_at_least(2), "n_epochs": _int_at_least(1),
    "buffer_size": _int_at_least(1), "learning_starts": _int_at_least(0), "policy_delay": _int_at_least(1),
    "gamma": _in_range(0.0, 1.0), "gae_lambda": _in_range(0.0, 1.0), "tau": _in_range(0.0, 1.0, low_open=True),
    "learning_rate": _positive, "clip_range": _positive, "max_grad_norm": _positive,
    "vf_coef": _non_negative, "target_policy_noise": _non_negative, "target_noise_clip": _non_negative,
    "ent_coef": _ent_coef,
}
"""Checks of the algorithms' hyperparameters that SB3 leaves to assertions deep inside (or to nothing)."""


def _check_hyperparams(algo: type, hyperparams: dict[str, Any], where: str) -> None:
    """Each value has its algorithm's type and a sensible range, or a ValueError naming the key."""
    signature = inspect.signature(algo.__init__)
    for key, value in hyperparams.items():
        rule = HYPERPARAM_RULES.get(key)
        reason = rule(value) if rule else None
        default = signature.parameters[key].default
        if rule is None and _number(default) and not _number(value):
            reason = f"must be a number like its default {default!r}"
        if reason:
            raise ValueError(f"{where}: hyperparams.{key}: {reason}, got {value!r}")


def _check_device(device: str, where: str) -> None:
    import torch

    try:
        dev = torch.device("cpu" if device == "auto" else device)
    except (RuntimeError, TypeError) as err:
        raise ValueError(f"{where}: device: {device!r} is not a torch device ({err}); use cpu, cuda or auto") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"{where}: device: {device!r} asked for, but torch sees no CUDA GPU here; use cpu or auto")


def validate(cfg: TrainConfig, where: str) -> None:
    """Check everything a run will need before it starts, so that no run dir is half-made:
    the classes import, hyperparameters are arguments of the algorithm with sensible values, the
    policy builds with its ``policy_kwargs``, the device exists, the env builds and resets, the
    screen configuration builds.

    :param cfg: the configuration
    :param where: the file name for messages
    """
    from envs import coop_nav_v0
    from envs.scenario import load_scenario
    from gbsrl_sb3.safety.cblf import CBLFConfig

    algo = import_path(cfg.algo, f"{where}: algo")
    params = set(inspect.signature(algo.__init__).parameters)
    # set by the toolkit itself: policy, env, policy_kwargs, seed, device, verbose (and action_noise)
    allowed = params - {"self", "policy", "env", "policy_kwargs", "seed", "device", "verbose", "action_noise"}
    check_keys(cfg.hyperparams, allowed, f"{where}: hyperparams")
    _check_hyperparams(algo, cfg.hyperparams, where)
    if cfg.action_noise_std is not None and "action_noise" not in params:
        raise ValueError(f"{where}: action_noise_std: {cfg.algo} takes no action noise (only off-policy algorithms do)")
    if cfg.policy_kwargs.get("value_norm") is not None:
        from gbsrl_sb3.algos.ppo import MAPPO

        if not (isinstance(algo, type) and issubclass(algo, MAPPO)):
            raise ValueError(f"{where}: policy_kwargs.value_norm: only gbsrl_sb3.algos.ppo.MAPPO updates the value "
                             f"statistics; with {cfg.algo} they would stay the identity")
        if cfg.scale_reward:
            warnings.warn(f"{where}: scale_reward and policy_kwargs.value_norm are both on: the values are "
                          "normalised twice (MAPPO uses value_norm alone)", UserWarning, stacklevel=2)
    _check_device(cfg.device, where)
    env = dict(cfg.env)
    try:
        scenario = load_scenario(env.pop("scenario"), **env)
    except (TypeError, ValueError, FileNotFoundError) as err:
        raise type(err)(f"{where}: env: {err}") from None
    _check_rollout(cfg, algo, scenario.n_agents, where)
    from gbsrl_sb3.algos.offpolicy import WorldOffPolicy

    if isinstance(algo, type) and issubclass(algo, WorldOffPolicy) and (
            scenario.n_agents_choices or scenario.slot_order != "index"):
        raise ValueError(f"{where}: env: {cfg.algo} learns critics over the joint action of a world's robots in index "
                         "order, every slot a robot: it needs n_agents_choices: [] and slot_order: index (got "
                         f"{list(scenario.n_agents_choices)}, {scenario.slot_order!r}); train varying N with MAPPO")
    try:
        world = coop_nav_v0.parallel_env(scenario)
        world.reset(seed=cfg.seed)
    except ValueError as err:
        raise ValueError(f"{where}: env: the first world cannot be built: {err}") from None
    check_policy(cfg, algo, world, where)  # the policy and the screen as training builds them, on this world
    if cfg.screen is not None:
        fields = [f.name for f in dataclasses.fields(CBLFConfig) if f.init]
        check_keys(cfg.screen, fields, f"{where}: screen")
        try:
            screen_config(cfg, world)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: screen: {err}") from None


def _check_rollout(cfg: TrainConfig, algo: type, n_agents: int, where: str) -> None:
    """An on-policy algorithm's minibatch fits in its rollout (SB3 only warns and trains on the rollout)."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    if not (isinstance(algo, type) and issubclass(algo, OnPolicyAlgorithm)):
        return
    defaults = inspect.signature(algo.__init__).parameters
    n_steps = cfg.hyperparams.get("n_steps", defaults["n_steps"].default)
    batch = cfg.hyperparams.get("batch_size", defaults["batch_size"].default if "batch_size" in defaults else None)
    rollout = n_steps * cfg.n_worlds * n_agents
    if batch is not None and batch > rollout:
        raise ValueError(f"{where}: hyperparams.batch_size: {batch} is larger than one rollout, hyperparams.n_steps x "
                         f"n_worlds x env.n_agents = {n_steps} x {cfg.n_worlds} x {n_agents} = {rollout} rows; "
                         f"use at most {rollout} or collect more per rollout")


def resolve_policy_kwargs(policy_kwargs: dict[str, Any], where: str = "policy_kwargs") -> dict[str, Any]:
    """``policy_kwargs`` with the classes given by import path imported.

    :param policy_kwargs: as in the config
    :param where: for error messages
    :return: keyword arguments for the policy
    """
    out = dict(policy_kwargs)
    for key in POLICY_CLASS_KEYS:
        if isinstance(out.get(key), str):
            out[key] = import_path(out[key], f"{where}.{key}")
    return out


# --- what a configuration's objects are made of (gbsrl_sb3.run.build makes them) --------------------
def policy_of(cfg: TrainConfig) -> Any:
    """The policy class of a configuration, or its SB3 alias (``MlpPolicy``) as a string."""
    return import_path(cfg.policy, "policy") if "." in cfg.policy else cfg.policy


def model_kwargs(cfg: TrainConfig, layout: Any, action_space: Any) -> dict[str, Any]:
    """The keyword arguments of a configuration's algorithm, but the policy and the env.

    :param cfg: the configuration
    :param layout: the env's :class:`~gbsrl_sb3.layout.ObsLayout` (graph policies read it, whatever its beam count)
    :param action_space: one robot's action space (for the action noise)
    :return: ``seed``, ``device``, ``verbose``, ``policy_kwargs`` (classes imported), the hyperparameters
        and the action noise
    """
    policy = policy_of(cfg)
    extra = {}
    if cfg.action_noise_std is not None:
        import numpy as np
        from stable_baselines3.common.noise import NormalActionNoise

        dim = action_space.shape[0]
        extra["action_noise"] = NormalActionNoise(np.zeros(dim), np.full(dim, cfg.action_noise_std))
    policy_kwargs = resolve_policy_kwargs(cfg.policy_kwargs)
    if isinstance(policy, type) and "layout" in inspect.signature(policy).parameters:
        policy_kwargs.setdefault("layout", layout)
    return dict(seed=cfg.seed, device=cfg.device, verbose=0, policy_kwargs=policy_kwargs, **cfg.hyperparams, **extra)


def screen_config(cfg: TrainConfig, world: Any) -> Any:
    """The screen's :class:`~gbsrl_sb3.safety.config.CBLFConfig` of a configuration, or None without screen.

    :param cfg: the configuration
    :param world: one world of its env (it offers the robot, LiDAR and dt)
    """
    from gbsrl_sb3.safety.config import CBLFConfig

    return None if cfg.screen is None else CBLFConfig.from_env(world, **cfg.screen)


def spaces_of(world: Any) -> tuple[Any, Any]:
    """The observation and action spaces of one robot's row in a world (all robots share them)."""
    agent = world.possible_agents[0]
    return world.observation_space(agent), world.action_space(agent)


def check_policy(cfg: TrainConfig, algo: type, world: Any, where: str) -> None:
    """Build a configuration's policy once on a world's spaces, with the keyword arguments
    training gives it: every ``policy_kwargs`` mistake shows here, with the file.

    :param cfg: the configuration
    :param algo: its algorithm class (for policy aliases such as ``MlpPolicy``)
    :param world: one world of its env
    :param where: the file, for messages
    :raises ValueError: naming the file and what the policy refused
    """
    aliases = getattr(algo, "policy_aliases", {})
    policy = import_path(cfg.policy, f"{where}: policy") if "." in cfg.policy else aliases.get(cfg.policy)
    if policy is None:
        raise ValueError(f"{where}: policy: {cfg.policy!r} is neither an import path nor one of {cfg.algo}'s "
                         f"{sorted(aliases)}{suggest(cfg.policy, aliases)}")
    observation_space, action_space = spaces_of(world)
    try:
        kwargs = model_kwargs(cfg, world.layout, action_space)["policy_kwargs"]
        policy(observation_space, action_space, lambda _: 1e-3, **kwargs)
    except Exception as err:  # whatever the policy's constructor raises for a bad argument
        raise ValueError(f"{where}: policy_kwargs: {str(err).removeprefix('policy_kwargs: ')}") from None
