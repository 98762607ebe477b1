"""The values of an ir-sim world file, read with messages that name the file and the key.

Numbers, counts, flags and vertex lists as :mod:`envs.irsim` reads them, the context of one
translation (:class:`_Reader`: the file, ir-sim's random generator, the keys accepted without
effect) and one object of a group with the path each of its values came from (:class:`_Object`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


# --- reading numbers ----------------------------------------------------------------------------
def _num(value: Any, where: str) -> float:
    """A finite number from the file, or a ValueError naming the key.

    :param value: the value read
    :param where: file and key path, for the message
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _nums(values: Any, where: str, length: int | None = None) -> list[float]:
    """A list of finite numbers from the file.

    :param values: the value read
    :param where: file and key path
    :param length: the number of entries required (None: any)
    """
    if not isinstance(values, (list, tuple)):
        raise ValueError(f"{where}: expected a list of numbers, got {values!r}")
    if length is not None and len(values) != length:
        raise ValueError(f"{where}: expected {length} numbers, got {values!r}")
    return [_num(v, f"{where}[{i}]") for i, v in enumerate(values)]


def _count(value: Any, where: str, low: int = 1) -> int:
    """An integer >= ``low`` from the file (36.7 beams is an error, not 36).

    :param value: the value read
    :param where: file and key path
    :param low: the smallest value allowed
    """
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        kind = "a positive integer" if low == 1 else f"an integer >= {low}"
        raise ValueError(f"{where}: expected {kind}, got {value!r}")
    return value


def _flag(value: Any, where: str) -> bool:
    """A boolean from the file (``null`` reads False, as ir-sim's truth tests do)."""
    if value is not None and not isinstance(value, bool):
        raise ValueError(f"{where}: expected true or false, got {value!r}")
    return bool(value)


def _is_numbers(value: list) -> bool:
    """ir-sim's ``is_list_of_numbers``: a vector shared by a group rather than one entry per object."""
    return all(isinstance(v, (int, float, np.number)) for v in value)


def _points(values: Any, where: str) -> np.ndarray:
    """``[[x, y], ...]`` vertices from the file, ``[K, 2]``."""
    if not isinstance(values, (list, tuple)):
        raise ValueError(f"{where}: expected a list of [x, y] vertices, got {values!r}")
    points = [_nums(p, f"{where}[{i}]") for i, p in enumerate(values)]
    if any(len(p) != 2 for p in points):
        raise ValueError(f"{where}: expected [x, y] pairs, got {values!r}")
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


# --- one translation ----------------------------------------------------------------------------
@dataclass
class _Reader:
    """What one translation needs besides the data: the file, the random draws, what went unused."""

    where: str
    """File name, the first part of every message."""
    rng: np.random.Generator
    """ir-sim's random generator, mirrored (see :mod:`envs.irsim`)."""
    width: float = 10.0
    height: float = 10.0
    offset: tuple[float, float] = (0.0, 0.0)
    ignored: set[str] = field(default_factory=set)
    """Key paths accepted without effect, for the warning."""
    dropped: set[str] = field(default_factory=set)
    """Unobstructed obstacles left out, for the warning."""
    no_lidar: set[str] = field(default_factory=set)
    """Robots' ``sensors`` paths without a lidar2d: they get this env's LiDAR (for the warning)."""
    next_id: int = 0
    """ir-sim's object id of the next object (robots first, then obstacles): default names."""

    def at(self, path: str) -> str:
        """``file: path``, the prefix of a message about ``path``."""
        return f"{self.where}: {path}"

    def error(self, path: str, message: str) -> ValueError:
        """A ValueError about the key ``path``."""
        return ValueError(f"{self.at(path)}: {message}")


@dataclass
class _Object:
    """One object of a group: every key's value and the path it was read from."""

    path: str
    """The group entry, e.g. ``robot[1]``."""
    values: dict[str, tuple[Any, str]]
    given: frozenset[str]
    """Keys the group entry sets."""

    def get(self, key: str, default: Any = None) -> Any:
        """The object's value of ``key`` (``default`` when the group does not set it)."""
        return self.values[key][0] if key in self.values else default

    def path_of(self, key: str) -> str:
        """Where the object's ``key`` comes from, e.g. ``robot[1].shape[0]``."""
        return self.values[key][1] if key in self.values else f"{self.path}.{key}"
