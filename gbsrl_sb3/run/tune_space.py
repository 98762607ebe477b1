"""The search space of ``gbsrl tune``: which config keys a study samples and from what
distribution (:class:`Param`), the default space per algorithm family (:func:`default_space`)
and the YAML format of a space file (``docs/tuning.md``), checked before any trial runs.
"""

from __future__ import annotations

import contextlib
import inspect
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import optuna
import yaml
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from gbsrl_sb3.dataclass_io import check_keys, read_yaml_mapping, suggest
from gbsrl_sb3.run.build import make_env_fn
from gbsrl_sb3.run.config import TrainConfig, import_path, load_config

SPEC_KEYS = {"float": ("type", "low", "high", "log", "step"), "int": ("type", "low", "high", "log", "step"),
             "categorical": ("type", "choices")}
"""The keys of one entry of a space file, per ``type``."""
FIXED_KEYS = {
    "name": "tune names the trials itself", "algo": "a study tunes one algorithm",
    "policy": "a study tunes one policy", "n_timesteps": "the budget of every trial is --timesteps",
    "seed": "tuning the seed overfits it; run the best config with several seeds instead",
    "checkpoint_freq": "it does not change training", "device": "it does not change training",
}
"""Config keys a space may not sample, and why."""

# --- search spaces ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    """One tuned config key (dotted, as in ``--set``) and its distribution."""

    key: str
    type: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: tuple = ()

    @property
    def labels(self) -> tuple:
        """The categorical choices as Optuna stores them: scalars as they are, lists / mappings as YAML text."""
        return tuple(c if _scalar(c) else _yaml_value(c) for c in self.choices)

    def suggest(self, trial: optuna.Trial) -> Any:
        """The value this trial tries (what goes into the config)."""
        if self.type == "float":
            return trial.suggest_float(self.key, self.low, self.high, log=self.log, step=self.step)
        if self.type == "int":
            return trial.suggest_int(self.key, int(self.low), int(self.high), log=self.log, step=int(self.step or 1))
        return self.choices[self.labels.index(trial.suggest_categorical(self.key, self.labels))]

    def extremes(self) -> list:
        """Values that exercise the whole range: the bounds, or every choice."""
        if self.type == "categorical":
            return list(self.choices)
        return [int(self.low), int(self.high)] if self.type == "int" else [self.low, self.high]

    def spec(self) -> dict[str, Any]:
        """The entry of a space file that gives this parameter."""
        if self.type == "categorical":
            return {"type": "categorical", "choices": list(self.choices)}
        out: dict[str, Any] = {"type": self.type, "low": self.low, "high": self.high}
        if self.log:
            out["log"] = True
        if self.step is not None:
            out["step"] = self.step
        return out


def _scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def _yaml_value(value: Any) -> str:
    """A value as the YAML text of a ``key=value`` override (one line)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=2**31, sort_keys=False).strip()
    return text.removesuffix("\n...").strip()


def assignments(values: Mapping[str, Any]) -> list[str]:
    """``key=value`` overrides (for :func:`~gbsrl_sb3.run.config.load_config`) of sampled values."""
    return [f"{key}={_yaml_value(value)}" for key, value in values.items()]


def default_space(cfg: TrainConfig) -> dict[str, dict[str, Any]]:
    """The default search space of a configuration, in the space-file format (``docs/tuning.md``).

    On-policy (PPO, MAPPO): learning rate, epochs, minibatch size (the rollout buffer
    ``n_steps x n_worlds x n_agents`` split into 1, 2, 4 or 8 minibatches), clip range, GAE lambda,
    gamma, entropy coefficient. Off-policy (SAC, TD3, DDPG and their MA variants): learning rate,
    batch size, tau, gamma, update frequency, and the exploration noise where the config has one.
    Only keys the algorithm takes are included; the networks are left as configured.

    :param cfg: the configuration
    :return: dotted config key -> distribution
    """
    algo = import_path(cfg.algo, "algo")
    takes = set(inspect.signature(algo.__init__).parameters)
    space: dict[str, dict[str, Any]] = {}
    if issubclass(algo, OnPolicyAlgorithm):
        n_steps = int(cfg.hyperparams.get("n_steps", inspect.signature(algo.__init__).parameters["n_steps"].default))
        rows = n_steps * cfg.n_worlds * int(make_env_fn(cfg)().config.n_agents)
        batches = [rows // m for m in (1, 2, 4, 8) if rows % m == 0 and rows // m >= 2]
        candidates = {
            "learning_rate": {"type": "float", "low": 3.0e-5, "high": 3.0e-3, "log": True},
            "n_epochs": {"type": "categorical", "choices": [3, 5, 10, 15]},
            "batch_size": {"type": "categorical", "choices": batches},
            "clip_range": {"type": "categorical", "choices": [0.1, 0.2, 0.3]},
            "gae_lambda": {"type": "categorical", "choices": [0.9, 0.95, 0.98]},
            "gamma": {"type": "categorical", "choices": [0.98, 0.99, 0.995]},
            "ent_coef": {"type": "float", "low": 1.0e-6, "high": 1.0e-2, "log": True},
        }
    elif issubclass(algo, OffPolicyAlgorithm):
        candidates = {
            "learning_rate": {"type": "float", "low": 1.0e-4, "high": 3.0e-3, "log": True},
            "batch_size": {"type": "categorical", "choices": [64, 128, 256]},
            "tau": {"type": "categorical", "choices": [0.001, 0.005, 0.01, 0.02]},
            "gamma": {"type": "categorical", "choices": [0.98, 0.99, 0.995]},
            "train_freq": {"type": "categorical", "choices": [1, 2, 4]},
        }
    else:
        raise ValueError(f"{cfg.algo}: no default search space (neither on- nor off-policy); give one with --space")
    for key, spec in candidates.items():
        if key in takes and (key != "batch_size" or spec["choices"]):
            space[f"hyperparams.{key}"] = spec
    if cfg.action_noise_std is not None:
        space["action_noise_std"] = {"type": "float", "low": 0.05, "high": 0.5}
    return space


def _number(value: Any, where: str, integer: bool) -> float:
    if isinstance(value, str):  # YAML 1.1 reads 1e-5 (no dot) as a string
        with contextlib.suppress(ValueError):
            value = float(value)
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok:
        raise ValueError(f"{where}: expected {'an integer' if integer else 'a number'}, got {value!r}")
    return value


def _param(key: str, spec: Any, where: str) -> Param:
    """One entry of a space file, checked."""
    here = f"{where}: {key}"
    if not isinstance(spec, dict) or "type" not in spec:
        raise ValueError(f"{here}: expected a mapping with a 'type' (float, int or categorical), got {spec!r}")
    kind = spec["type"]
    if kind not in SPEC_KEYS:
        raise ValueError(f"{here}.type: {kind!r} is not one of float, int, categorical{suggest(str(kind), SPEC_KEYS)}")
    check_keys(spec, SPEC_KEYS[kind], here)
    if kind == "categorical":
        choices = spec.get("choices")
        if not isinstance(choices, list) or not choices:
            raise ValueError(f"{here}.choices: expected a non-empty list, got {choices!r}")
        param = Param(key, kind, choices=tuple(choices))
        if len(set(map(repr, param.labels))) < len(choices):
            raise ValueError(f"{here}.choices: a value is given twice in {choices!r}")
        return param
    for bound in ("low", "high"):
        if bound not in spec:
            raise ValueError(f"{here}: missing {bound!r} (a {kind} needs low and high)")
    integer = kind == "int"
    low, high = (_number(spec[b], f"{here}.{b}", integer) for b in ("low", "high"))
    log, step = spec.get("log", False), spec.get("step")
    if not isinstance(log, bool):
        raise ValueError(f"{here}.log: expected true or false, got {log!r}")
    if step is not None:
        step = _number(step, f"{here}.step", integer)
        if step <= 0 or log:
            raise ValueError(f"{here}.step: must be > 0 and cannot go with log: true, got {step!r}")
    if low > high:
        raise ValueError(f"{here}: low ({low!r}) is above high ({high!r})")
    if log and low <= 0:
        raise ValueError(f"{here}: log: true needs low > 0, got {low!r}")
    return Param(key, kind, low, high, log, step)


def _flatten(data: Mapping, prefix: str = "") -> Iterable[tuple[str, Any]]:
    """Space entries as (dotted key, spec); nested mappings without a ``type`` are namespaces."""
    for key, value in data.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict) and value and "type" not in value:
            yield from _flatten(value, full + ".")
        else:
            yield full, value


def parse_space(data: Mapping[str, Any], cfg: TrainConfig, where: str = "space") -> dict[str, Param]:
    """A search space (flat dotted keys or nested mappings) checked against a configuration.

    :param data: dotted config key -> ``{type: float|int|categorical, ...}``
    :param cfg: the configuration the space tunes
    :param where: the file, for messages
    :return: dotted key -> :class:`Param`
    """
    if not data:
        raise ValueError(f"{where}: the search space is empty")
    algo = import_path(cfg.algo, "algo")
    takes = set(inspect.signature(algo.__init__).parameters) - {"self", "policy", "env", "policy_kwargs", "seed",
                                                                 "device", "verbose", "action_noise"}
    fields_ = {f.name: f for f in fields(TrainConfig)}
    tunable = [name for name in fields_ if name not in FIXED_KEYS]
    space = {}
    for key, spec in _flatten(data):
        head, _, rest = str(key).partition(".")
        if head in FIXED_KEYS:
            raise ValueError(f"{where}: {key}: {head} cannot be tuned ({FIXED_KEYS[head]})")
        if head not in fields_:
            raise ValueError(f"{where}: {key}: unknown config key {head!r}{suggest(head, tunable)} "
                             f"(tunable: {', '.join(tunable)})")
        nested = head in ("env", "screen", "hyperparams", "policy_kwargs")
        if nested != bool(rest):
            form = f"{head}.<key>" if nested else head
            raise ValueError(f"{where}: {key}: expected {form}, e.g. "
                             f"{'hyperparams.learning_rate' if nested else 'n_worlds'}")
        if head == "hyperparams" and rest not in takes:
            raise ValueError(f"{where}: {key}: {cfg.algo} has no hyperparameter {rest!r}{suggest(rest, takes)}")
        space[key] = _param(key, spec, where)
    return space


def check_space(space: Mapping[str, Param], config_path: str | Path, overrides: Sequence[str], where: str) -> None:
    """Every bound and choice of a space gives a configuration that loads, or a ValueError naming it.

    :param space: the parsed space
    :param config_path: the zoo config
    :param overrides: the study's ``key=value`` overrides
    :param where: the space's file, for messages
    """
    params = list(space.values())
    probes = max(len(p.extremes()) for p in params)
    for i in range(probes):
        values = {p.key: p.extremes()[min(i, len(p.extremes()) - 1)] for p in params}
        try:
            load_config(config_path, [*overrides, *assignments(values)])
            continue
        except (ValueError, TypeError, FileNotFoundError) as err:
            together = err
        for key, value in values.items():
            try:
                load_config(config_path, [*overrides, *assignments({key: value})])
            except (ValueError, TypeError, FileNotFoundError) as err:
                raise ValueError(f"{where}: {key}: {value!r} does not give a valid configuration: {err}") from None
        raise ValueError(f"{where}: {', '.join(assignments(values))} together do not give a valid configuration: "
                         f"{together}") from None


def read_space(space: str | Path | Mapping | None, cfg: TrainConfig) -> tuple[dict[str, Param], str]:
    """The search space of a study: a YAML file, a mapping, or None for :func:`default_space`.

    :return: (space, where: its file or ``default space of <algo>``)
    """
    if space is None:
        return parse_space(default_space(cfg), cfg, f"default space of {cfg.algo}"), f"default space of {cfg.algo}"
    if isinstance(space, Mapping):
        return parse_space(space, cfg, "space"), "space"
    return parse_space(read_yaml_mapping(space, "space file"), cfg, str(space)), str(space)


def space_yaml(space: Mapping[str, Param]) -> str:
    """A space in the file format of ``--space`` (what ``gbsrl tune --show-space`` prints)."""
    return "".join(f"{key}: {_yaml_value(p.spec())}\n" for key, p in space.items())
