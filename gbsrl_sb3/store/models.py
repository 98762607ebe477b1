"""Model files of a run dir: the final model and the checkpoints, each an SB3 zip read and written
here without unpickling anything (``docs/design.md``, "Model files are data").

A model zip holds SB3's ``data`` (JSON, with some objects pickled: :func:`pickled_keys`), the
weights (``*.pth``, read by ``torch.load(weights_only=True)``) and, with reward scaling, the
statistics as plain arrays (:data:`REWARD_STATS_ENTRY`), so that a model and its statistics are
written in one atomic step. Checkpoints are ``checkpoints/model_<timesteps>.zip``.
"""

from __future__ import annotations

import io
import json
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.store.rundir import CHECKPOINT_DIR, CONFIG_FILE, MODEL_FILE

_CKPT_RE = re.compile(r"model_(\d+)\.zip$")
REWARD_STATS_ENTRY = "reward_scaling.npz"
"""The entry of a model zip that holds its reward-scaling statistics (SB3's loader ignores it)."""
REWARD_STATS_KEYS = ("mean", "var", "count", "gamma", "epsilon", "clip_reward")
"""The arrays of :data:`REWARD_STATS_ENTRY`: the running return's mean, var and count, and VecNormalize's settings."""
LEGACY_STATS_SUFFIX = "_vecnormalize.pkl"
"""Where versions before 0.3 kept the statistics: a pickle beside the zip (loaded only when trusted)."""


def legacy_stats_path(model_path: str | Path) -> Path:
    """The pickle of reward statistics that versions before 0.3 wrote beside ``model_path``."""
    model_path = Path(model_path)
    return model_path.with_name(f"{model_path.stem}{LEGACY_STATS_SUFFIX}")


def save_model(model: Any, path: Path, reward_stats: dict[str, Any] | None = None) -> None:
    """Save an SB3 model atomically, its reward statistics (if any) inside the same zip.

    One file holds both, so a kill leaves the old pair or the new one, never half of it.

    :param model: an SB3 model
    :param path: the ``.zip`` to write
    :param reward_stats: the arrays of :data:`REWARD_STATS_KEYS`, or None without reward scaling
    """
    buffer = io.BytesIO()
    model.save(buffer)
    if reward_stats is not None:
        stats = io.BytesIO()
        np.savez(stats, **{k: np.asarray(reward_stats[k], dtype=np.float64) for k in REWARD_STATS_KEYS})
        with zipfile.ZipFile(buffer, "a") as archive:
            archive.writestr(REWARD_STATS_ENTRY, stats.getvalue())
    atomic_write(path, buffer.getvalue(), mode="wb")


def read_reward_stats(path: str | Path) -> dict[str, np.ndarray] | None:
    """The reward statistics saved inside a model zip (plain arrays, no pickle), or None if it has none.

    :param path: the ``.zip``
    :raises ValueError: when the file or its statistics are unreadable
    """
    try:
        with zipfile.ZipFile(path) as archive:
            if REWARD_STATS_ENTRY not in archive.namelist():
                return None
            with np.load(io.BytesIO(archive.read(REWARD_STATS_ENTRY)), allow_pickle=False) as npz:
                stats = {k: npz[k] for k in REWARD_STATS_KEYS}
    except (OSError, zipfile.BadZipFile, KeyError, ValueError) as err:
        raise ValueError(f"{path}: unreadable {REWARD_STATS_ENTRY} ({type(err).__name__}: {err})") from None
    return stats


def model_data(path: str | Path) -> dict[str, Any]:
    """The ``data`` entry of an SB3 model zip as JSON, nothing unpickled.

    :param path: the ``.zip``
    :raises ValueError: naming the file, when it is not a zip or its ``data`` is not a JSON object
    """
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, zipfile.BadZipFile, KeyError, ValueError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a readable SB3 model ({type(err).__name__}: {err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a readable SB3 model (its 'data' entry is JSON {type(data).__name__}, not an object)")
    return data


def pickled_keys(data: dict[str, Any]) -> list[str]:
    """The keys of a model's ``data`` that SB3 would unpickle (cloudpickle) when loading it."""
    return [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]


def checkpoints(run_dir: str | Path) -> list[tuple[int, Path]]:
    """Checkpoints of a run dir, oldest first, as (timesteps, path)."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    found = [(int(m.group(1)), p) for p in folder.glob("model_*.zip") if (m := _CKPT_RE.search(p.name))]
    return sorted(found)


def checkpoint_path(run_dir: str | Path, timesteps: int) -> Path:
    """The checkpoint file of a run dir at ``timesteps``."""
    return Path(run_dir) / CHECKPOINT_DIR / f"model_{int(timesteps)}.zip"


def model_timesteps(path: str | Path) -> int:
    """The ``num_timesteps`` an SB3 model zip was saved at, read from its ``data`` entry (no torch).

    :param path: the ``.zip``
    :raises ValueError: when the file is not a readable SB3 zip
    """
    data = model_data(path)
    try:
        return int(data["num_timesteps"])
    except (KeyError, ValueError, TypeError) as err:
        raise ValueError(f"{path}: not a readable SB3 model (no integer num_timesteps: {type(err).__name__}: {err})") from None


def saved_models(run_dir: str | Path) -> list[tuple[int, Path]]:
    """The final model and the checkpoints of a run dir, newest first, as (timesteps, path).

    The final ``model.zip`` (a finished or an interrupted run) comes before a checkpoint of the
    same timesteps. An unreadable ``model.zip`` is left out with a warning (its checkpoints remain).
    """
    found = [(t, 0, p) for t, p in checkpoints(run_dir)]
    final = Path(run_dir) / MODEL_FILE
    if final.is_file():
        try:
            found.append((model_timesteps(final), 1, final))
        except ValueError as err:
            warnings.warn(f"{err}; using the checkpoints")
    return [(t, p) for t, _, p in sorted(found, reverse=True)]


def holds_a_run(run_dir: str | Path) -> bool:
    """Whether ``gbsrl train`` has written into this run dir (a config, a checkpoint or a model)."""
    run_dir = Path(run_dir)
    return (run_dir / CONFIG_FILE).exists() or (run_dir / MODEL_FILE).exists() or bool(checkpoints(run_dir))


_TEMPORARY_RE = re.compile(r"^\..+\.[A-Za-z0-9_]+\.tmp$")
"""The names :func:`gbsrl_sb3.atomic.atomic_write` gives its temporary files: ``.<name>.<random>.tmp``."""


def clean_leftovers(run_dir: str | Path) -> list[Path]:
    """Remove what a killed writer left in a run dir: temporary files of interrupted atomic
    writes, and legacy statistics pickles whose model zip is gone. Call it only while holding
    the run dir's :class:`RunDirLock` (another writer's temporary file is then impossible).

    :param run_dir: the run dir
    :return: the paths removed
    """
    run_dir = Path(run_dir)
    removed = []
    for folder in (run_dir, run_dir / CHECKPOINT_DIR):
        if not folder.is_dir():
            continue
        for path in folder.iterdir():
            orphan = path.name.endswith(LEGACY_STATS_SUFFIX) and not path.with_name(
                path.name.removesuffix(LEGACY_STATS_SUFFIX) + ".zip").exists()
            if path.is_file() and (_TEMPORARY_RE.match(path.name) or orphan):
                path.unlink()
                removed.append(path)
    return removed
