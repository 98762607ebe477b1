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

import importlib
import inspect
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gbsrl_sb3.dataclass_io import check_keys, from_dict, merge, read_yaml_mapping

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
    normalize_reward: bool = False
    """Scale rewards by a running estimate of the return's std (SB3 ``VecNormalize``), as MAPPO's value normalisation."""
    action_noise_std: float | None = None
    """Gaussian exploration noise (std, in normalised action units) of TD3 / DDPG; None = none."""
    checkpoint_freq: int = 100_000
    """Save a checkpoint every this many timesteps (a killed run loses at most this much)."""
    device: str = "cpu"
    """Torch device."""

    def __post_init__(self) -> None:
        for key in ("n_timesteps", "n_worlds", "checkpoint_freq"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key}: must be >= 1, got {getattr(self, key)}")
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


RENAMED = {"n_envs": "n_worlds"}
"""Keys of configuration 0.1 -> their names now."""


def upgrade_keys(data: dict, where: str, warn: bool = True) -> dict:
    """A config mapping with renamed keys (:data:`RENAMED`) under their new names.

    :param data: the mapping read from a file
    :param where: the file, for messages
    :param warn: warn about each old key (a user's file); run dirs written by 0.1 are upgraded silently
    :return: the upgraded mapping (a copy)
    """
    out = dict(data)
    for old, new in RENAMED.items():
        if old not in out:
            continue
        if new in out:
            raise ValueError(f"{where}: both {old!r} and {new!r} are given; {old!r} is the old name of {new!r}, keep one")
        if warn:
            warnings.warn(f"{where}: {old!r} is now called {new!r}; please rename it", FutureWarning, stacklevel=3)
        out[new] = out.pop(old)
    return out


def read_run_config_file(path: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` of a run dir's ``config.yml`` (also one written by version 0.1).

    :param path: the file
    :return: the configuration, as it was trained
    """
    data = upgrade_keys(read_yaml_mapping(path, "config file"), str(path), warn=False)
    return from_dict(TrainConfig, data, where=str(path))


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


def validate(cfg: TrainConfig, where: str) -> None:
    """Check everything a run will need before it starts, so that no run dir is half-made:
    the classes import, hyperparameters are arguments of the algorithm, the env and the
    screen configurations build.

    :param cfg: the configuration
    :param where: the file name for messages
    """
    from envs.scenario import load_scenario
    from gbsrl_sb3.safety.cblf import CBLFConfig

    algo = import_path(cfg.algo, f"{where}: algo")
    if "." in cfg.policy:
        import_path(cfg.policy, f"{where}: policy")
    params = set(inspect.signature(algo.__init__).parameters)
    # set by the toolkit itself: policy, env, policy_kwargs, seed, device, verbose (and action_noise)
    allowed = params - {"self", "policy", "env", "policy_kwargs", "seed", "device", "verbose", "action_noise"}
    check_keys(cfg.hyperparams, allowed, f"{where}: hyperparams")
    if cfg.action_noise_std is not None and "action_noise" not in params:
        raise ValueError(f"{where}: action_noise_std: {cfg.algo} takes no action noise (only off-policy algorithms do)")
    for key in POLICY_CLASS_KEYS:
        if key in cfg.policy_kwargs:
            import_path(cfg.policy_kwargs[key], f"{where}: policy_kwargs.{key}")
    env = dict(cfg.env)
    try:
        scenario = load_scenario(env.pop("scenario"), **env)
    except (TypeError, ValueError, FileNotFoundError) as err:
        raise type(err)(f"{where}: env: {err}") from None
    if cfg.screen is not None:
        try:
            CBLFConfig.from_specs(scenario.robot, scenario.lidar, scenario.dt, **cfg.screen)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: screen: {err}") from None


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
