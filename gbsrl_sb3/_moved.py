"""Old module names of gbsrl-sb3 0.1, kept importable with a ``DeprecationWarning``.

Version 0.2 sorted the package into layers (``nn/``, ``safety/``, ``run/``, ``report/``). Models
saved by 0.1 name their policy class by its old module (``gbsrl_sb3.policies``) inside the zip,
and run dirs' ``config.yml`` name classes by import path: both keep loading because importing an
old name yields the new module. New code should import the new names.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType
from typing import Any

MOVED = {
    "gbsrl_sb3.actor": "gbsrl_sb3.nn.actor",
    "gbsrl_sb3.critic": "gbsrl_sb3.nn.critic",
    "gbsrl_sb3.policies": "gbsrl_sb3.nn.policies",
    "gbsrl_sb3.cblf": "gbsrl_sb3.safety.cblf",
    "gbsrl_sb3.wrappers": "gbsrl_sb3.safety.wrappers",
    "gbsrl_sb3.config": "gbsrl_sb3.run.config",
    "gbsrl_sb3.monitor": "gbsrl_sb3.run.monitor",
    "gbsrl_sb3.results": "gbsrl_sb3.run.rundir",
    "gbsrl_sb3.train": "gbsrl_sb3.run.train",
    "gbsrl_sb3.evaluate": "gbsrl_sb3.run.evaluate",
    "gbsrl_sb3.tables": "gbsrl_sb3.report.tables",
    "gbsrl_sb3.plotting": "gbsrl_sb3.report.plots",
}
"""Old module name -> new module name."""


class _MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old module name; the module it loads forwards every attribute to the new module."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        return importlib.machinery.ModuleSpec(fullname, self) if fullname in MOVED else None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> None:
        return None  # a plain new module

    def exec_module(self, module: ModuleType) -> None:
        new = importlib.import_module(MOVED[module.__name__])
        warnings.warn(f"{module.__name__} is now {new.__name__}; the old name will be removed",
                      DeprecationWarning, stacklevel=2)
        module.__doc__ = f"Moved to :mod:`{new.__name__}`."
        module.__getattr__ = lambda name: getattr(new, name)  # PEP 562: the same objects as the new module


def install() -> None:
    """Put the finder on ``sys.meta_path`` once."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
