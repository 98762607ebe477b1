"""Where a result came from: the project's commit and the versions of what it ran on.

Written into every run dir's ``meta.json`` (by training) and every export's sidecar.
"""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path


def git_commit() -> str:
    """The current git commit of the project (with ``-dirty`` if the tree has changes), or ``"unknown"``."""
    root = Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True,
                               text=True, check=True).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def versions() -> dict[str, str]:
    """Versions of Python and of the libraries a result depends on (imports them: call it from training)."""
    import gymnasium
    import numpy
    import pettingzoo
    import stable_baselines3
    import supersuit
    import torch

    mods = (gymnasium, numpy, pettingzoo, stable_baselines3, supersuit, torch)
    return {"python": platform.python_version(), **{m.__name__: m.__version__ for m in mods}}
