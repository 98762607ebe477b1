"""A run's ``config.yml`` as the tables, plots and sweeps read it: the file of any version
(renamed keys, moved class paths: :func:`upgrade_config`), its name as one folder of a run dir,
and which runs are seeds of one configuration.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from gbsrl_sb3.dataclass_io import read_yaml_mapping
from gbsrl_sb3.store.diff import config_differences, show_differences
from gbsrl_sb3.store.rundir import CONFIG_FILE


def check_run_name(name: Any, where: str = "name") -> str:
    """Check that a run's name can become one folder of a run dir (``runs/<name>/seed<k>``):
    a non-empty string that is not ``.`` or ``..`` and holds no path separator or NUL, so that
    no name leads outside the folder it is joined to.

    :param name: the name, from a config file, ``--set name=...`` or a sweep
    :param where: the file and key, for the message
    :return: the name
    :raises ValueError: naming it and what is allowed
    """
    bad = (not isinstance(name, str) or not name.strip() or name in (".", "..") or "\0" in name
           or any(sep in name for sep in ("/", "\\", os.sep)) or Path(name).is_absolute())
    if bad:
        raise ValueError(f"{where}: {name!r} cannot name a run: a run name becomes one folder of its run dir "
                         "(runs/<name>/seed<k>); use letters, digits and _ . = , + - (no '/', '\\', '..')")
    return name


RENAMED_KEYS = {"n_envs": "n_worlds", "normalize_reward": "scale_reward"}
"""Top-level config keys renamed since 0.1 (old name -> new name); run dirs written before are read with the new names."""
MOVED_MODULES = {
    "gbsrl_sb3.policies": "gbsrl_sb3.nn.policies",
    "gbsrl_sb3.actor": "gbsrl_sb3.nn.actor",
    "gbsrl_sb3.critic": "gbsrl_sb3.nn.critic",
}
"""Modules of 0.1 whose classes a ``config.yml`` may name (old module -> new module)."""
MOVED_CLASSES = {
    "gbsrl_sb3.algos.offpolicy.MATD3": "gbsrl_sb3.algos.matd3.MATD3",
    "gbsrl_sb3.algos.offpolicy.MADDPG": "gbsrl_sb3.algos.matd3.MADDPG",
    "gbsrl_sb3.algos.offpolicy.MATD3Policy": "gbsrl_sb3.algos.matd3.MATD3Policy",
    "gbsrl_sb3.algos.offpolicy.MASAC": "gbsrl_sb3.algos.masac.MASAC",
    "gbsrl_sb3.algos.offpolicy.MASACPolicy": "gbsrl_sb3.algos.masac.MASACPolicy",
    "gbsrl_sb3.nn.policies.GraphFeaturesExtractor": "gbsrl_sb3.nn.extractors.GraphActorExtractor",
    "gbsrl_sb3.nn.policies.GraphActorExtractor": "gbsrl_sb3.nn.extractors.GraphActorExtractor",
    "gbsrl_sb3.nn.policies.GraphCriticExtractor": "gbsrl_sb3.nn.extractors.GraphCriticExtractor",
}
"""Classes that moved since a ``config.yml`` named them (old import path -> new one)."""
CLASS_KEYS = ("algo", "policy", "policy_kwargs.features_extractor_class")
"""The dotted ``config.yml`` keys that name a class by import path."""


def current_path(path: str) -> str:
    """The import path of today for one a ``config.yml`` of an earlier version wrote (unchanged if it did not move).

    :param path: a dotted import path, e.g. ``gbsrl_sb3.policies.GraphActorCriticPolicy``
    :return: e.g. ``gbsrl_sb3.nn.policies.GraphActorCriticPolicy``
    """
    module, _, name = path.rpartition(".")
    path = f"{MOVED_MODULES.get(module, module)}.{name}" if module else path
    return MOVED_CLASSES.get(path, path)


def upgrade_config(data: dict[str, Any]) -> tuple[dict[str, Any], list[tuple[str, str, str]]]:
    """A ``config.yml`` mapping with the renamed keys (:data:`RENAMED_KEYS`) and moved class paths
    (:func:`current_path`) of earlier versions under today's names.

    :param data: the mapping as read
    :return: the upgraded copy, and what changed as ``(key, old, new)``
    """
    out = dict(data)
    changes = []
    for old, new in RENAMED_KEYS.items():
        if old in out:
            if new in out:
                raise ValueError(f"both {old!r} and {new!r} are given; {old!r} is the old name of {new!r}, keep one")
            out[new] = out.pop(old)
            changes.append(("key", old, new))
    for key in CLASS_KEYS:
        head, _, leaf = key.rpartition(".")
        node = out.get(head) if head else out
        if isinstance(node, dict) and isinstance(node.get(leaf), str) and current_path(node[leaf]) != node[leaf]:
            if head:
                node = out[head] = dict(node)
            changes.append((key, node[leaf], current_path(node[leaf])))
            node[leaf] = current_path(node[leaf])
    return out, changes


def read_run_config(run_dir: str | Path) -> dict[str, Any]:
    """Read a run dir's ``config.yml`` as a mapping and check that it names its config.

    :param run_dir: a run dir written by ``gbsrl train``
    :return: the resolved training config (a mapping with at least ``name``)
    :raises FileNotFoundError: when the run dir or its ``config.yml`` is missing
    :raises ValueError: when the file is not a YAML mapping with a string ``name``
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run dir")
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: no {CONFIG_FILE} (is this a run dir written by `gbsrl train`?)")
    data = read_yaml_mapping(path, CONFIG_FILE)
    if not isinstance(data.get("name"), str) or not data["name"]:
        raise ValueError(f"{path}: key 'name' must be a non-empty string (the config name), got {data.get('name')!r}")
    return upgrade_config(data)[0]


def training_n_agents(config: dict[str, Any], run_dir: str | Path) -> int:
    """The number of robots a run was trained with (``env.n_agents`` of its ``config.yml``).

    :param config: the mapping returned by :func:`read_run_config`
    :param run_dir: the run dir, for the message
    :return: N at training time
    :raises ValueError: when ``env.n_agents`` is missing or not a positive integer
    """
    env = config.get("env")
    n = env.get("n_agents") if isinstance(env, dict) else None
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"{Path(run_dir) / CONFIG_FILE}: key 'env.n_agents' must be a positive integer, got {n!r}")
    return n


LOGGING_KEYS = ("hyperparams.tensorboard_log",)
"""Config keys that say where a run logs, not what it trains: a resume may change them."""
SEED_INDEPENDENT_KEYS = ("seed", "checkpoint_freq", "device", *LOGGING_KEYS)
"""Config keys in which runs of one configuration may differ and still count as its seeds."""


def check_seed_group(runs: list[tuple[Path, dict[str, Any]]]) -> None:
    """Check that run dirs grouped under one name are seeds of one configuration.

    Tables and plots average the runs of a name as seeds; runs whose configs differ in anything
    but :data:`SEED_INDEPENDENT_KEYS` (e.g. ``env.n_agents`` or the budget) must never be averaged silently.

    :param runs: ``(run_dir, config mapping)`` of the runs sharing a ``name``
    :raises ValueError: naming both run dirs and the keys that differ
    """
    (first, base), rest = runs[0], runs[1:]
    for run_dir, config in rest:
        diff = config_differences(base, config, allow=SEED_INDEPENDENT_KEYS)
        if diff:
            shown = show_differences(base, config, diff, fmt="{key} ({saved!r} vs {now!r})")
            raise ValueError(f"{first} and {run_dir} are both named {base['name']!r} but are not seeds of one "
                             f"configuration: {shown} differ; give one of them its "
                             "own name (`gbsrl train ... --set name=...`) or pass them in separate commands")


def unique_run_dirs(run_dirs: Iterable[str | Path]) -> list[Path]:
    """The run dirs in the given order, without repeats (a repeat is warned about and dropped).

    :param run_dirs: run dirs as given on the command line
    :return: distinct paths, first occurrence kept
    :raises ValueError: when no run dir is given
    """
    if isinstance(run_dirs, (str, Path)):
        run_dirs = [run_dirs]
    seen: dict[Path, Path] = {}
    for run_dir in map(Path, run_dirs):
        key = run_dir.resolve()
        if key in seen:
            warnings.warn(f"{run_dir}: run dir given twice; using it once")
            continue
        seen[key] = run_dir
    if not seen:
        raise ValueError("no run dirs given; pass at least one run dir written by `gbsrl train`")
    return list(seen.values())
