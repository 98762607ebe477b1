"""The ``.json`` file beside an exported ``controller.onnx``: what the runtime needs besides the actor.

An export is two files, ``controller.onnx`` (the deterministic actor: observation rows
``[batch, obs_dim]`` float32 -> the action SB3's ``model.predict(rows, deterministic=True)``
returns, ``[batch, 2]``) and ``controller.onnx.json``::

    format, format_version   "gbsrl-controller", 1
    onnx                     file (name, beside the json), sha256, input / output names, opset
    layout                   n_max, n_beams, obs_dim, action_dim of the rows
    dt                       the control period in seconds
    scan                     where the ego's LiDAR is in a row: ranges = row[start:stop] * scale (metres)
    action_map               the affine map of actions in [-1, 1]^2 to (v, w): low = (v_min, w_min), high
    screen                   the CBLFConfig fields of the run's screen, or null without a screen
    source                   run dir, model file, algorithm, policy, commits and versions (informative)

numpy and :mod:`gbsrl_sb3.safety.cblf` only: the runtime reads it without torch or SB3.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gbsrl_sb3.safety.cblf import CBLFConfig

FORMAT = "gbsrl-controller"
"""Value of the sidecar's ``format`` key."""
FORMAT_VERSION = 1
"""Version of the sidecar format written here; the runtime reads this version only."""
KEYS = ("format", "format_version", "onnx", "layout", "dt", "scan", "action_map", "screen", "source")
"""Top-level keys of a sidecar."""


def sidecar_path(onnx_path: str | Path) -> Path:
    """The sidecar of an ONNX file: ``controller.onnx`` -> ``controller.onnx.json``."""
    return Path(f"{onnx_path}.json")


def _get(data: dict, key: str, kind: type | tuple[type, ...], where: str) -> Any:
    """``data[key]``, checked to be of ``kind``, or a ValueError naming the file and the key."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    if key not in data:
        raise ValueError(f"{where}: missing key {key!r}; re-export the controller with `gbsrl export`")
    value = data[key]
    bad_bool = isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,))
    if bad_bool or not isinstance(value, kind):
        names = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
        raise ValueError(f"{where}.{key}: expected {names}, got {type(value).__name__} {value!r}")
    return value


@dataclass(frozen=True)
class ActionMap:
    """The env's map between normalised actions in [-1, 1]^2 and the unicycle command (v, w), as
    ``envs.spec.RobotSpec`` computes it (same operations, so the same bits).

    :param low: ``(v_min, w_min)``, m/s and rad/s
    :param high: ``(v_max, w_max)``
    """

    low: tuple[float, float]
    high: tuple[float, float]
    _low: np.ndarray = field(init=False, repr=False, compare=False)
    _high: np.ndarray = field(init=False, repr=False, compare=False)
    _half: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        low, high = np.asarray(self.low, dtype=np.float64), np.asarray(self.high, dtype=np.float64)
        if low.shape != (2,) or high.shape != (2,) or not np.all(np.isfinite(low)) or not np.all(low < high):
            raise ValueError(f"ActionMap: need finite low < high of length 2 (v, w), got low={self.low}, high={self.high}")
        object.__setattr__(self, "_low", low)
        object.__setattr__(self, "_high", high)
        object.__setattr__(self, "_half", 0.5 * (high - low))

    def to_unicycle(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions ``[..., 2]`` (clipped to [-1, 1], actuator saturation) -> ``(v, w)``, each ``[...]`` float64."""
        a = np.minimum(np.maximum(np.asarray(action, dtype=np.float64), -1.0), 1.0)
        u = self._low + (a + 1.0) * self._half
        return u[..., 0], u[..., 1]

    def from_unicycle(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``(v, w)`` -> ``[..., 2]`` float32 actions in [-1, 1] (inverse of :meth:`to_unicycle`)."""
        u = np.stack([np.asarray(v, dtype=np.float64), np.asarray(w, dtype=np.float64)], axis=-1)
        a = 2.0 * (u - self._low) / (self._high - self._low) - 1.0
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "affine", "low": [float(x) for x in self.low], "high": [float(x) for x in self.high]}

    @classmethod
    def from_dict(cls, data: dict, where: str) -> ActionMap:
        kind = _get(data, "kind", str, where)
        if kind != "affine":
            raise ValueError(f"{where}.kind: only 'affine' action maps are known, got {kind!r}")
        low, high = _get(data, "low", list, where), _get(data, "high", list, where)
        try:
            return cls(tuple(float(x) for x in low), tuple(float(x) for x in high))  # type: ignore[arg-type]
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: {err}") from None


@dataclass(frozen=True)
class ScanSlice:
    """Where the ego's LiDAR scan is in an observation row: ``ranges = row[start:stop] * scale``.

    :param start: first column of the ranges
    :param stop: one past the last column (``stop - start`` = the number of beams)
    :param scale: metres per unit of the row (R_max: the rows hold ranges / R_max)
    """

    start: int
    stop: int
    scale: float

    def ranges(self, rows: np.ndarray) -> np.ndarray:
        """``[B, n_beams]`` ranges in metres of float32 rows ``[B, obs_dim]``, as the screen adapter reads them."""
        return rows[..., self.start : self.stop] * self.scale

    def to_dict(self) -> dict[str, Any]:
        return {"start": self.start, "stop": self.stop, "scale": self.scale}

    @classmethod
    def from_dict(cls, data: dict, where: str) -> ScanSlice:
        start, stop = _get(data, "start", int, where), _get(data, "stop", int, where)
        scale = float(_get(data, "scale", (int, float), where))
        if not 0 <= start < stop or not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"{where}: need 0 <= start < stop and scale > 0, got {data}")
        return cls(start, stop, scale)


def screen_to_dict(config: CBLFConfig) -> dict[str, Any]:
    """The constructor fields of a :class:`CBLFConfig` as plain JSON values (floats round-trip exactly)."""
    out = {}
    for f in dataclasses.fields(config):
        if f.init:
            value = getattr(config, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


def screen_from_dict(data: dict, where: str) -> CBLFConfig:
    """A :class:`CBLFConfig` from :func:`screen_to_dict`'s mapping, with errors naming the file."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping of CBLFConfig fields or null, got {type(data).__name__}")
    allowed = {f.name for f in dataclasses.fields(CBLFConfig) if f.init}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(f"{where}: unknown CBLFConfig field(s) {unknown} (allowed: {', '.join(sorted(allowed))})")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    try:
        return CBLFConfig(**kwargs)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: {err}") from None


@dataclass(frozen=True)
class Sidecar:
    """The contents of a ``controller.onnx.json`` (see the module docstring)."""

    onnx: dict[str, Any]
    """``file``, ``sha256``, ``input``, ``output``, ``opset``."""
    n_max: int
    n_beams: int
    obs_dim: int
    action_dim: int
    dt: float
    scan: ScanSlice
    action_map: ActionMap
    screen: CBLFConfig | None
    source: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON mapping, keys in :data:`KEYS` order."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "onnx": dict(self.onnx),
            "layout": {"n_max": self.n_max, "n_beams": self.n_beams, "obs_dim": self.obs_dim, "action_dim": self.action_dim},
            "dt": self.dt,
            "scan": self.scan.to_dict(),
            "action_map": self.action_map.to_dict(),
            "screen": None if self.screen is None else screen_to_dict(self.screen),
            "source": dict(self.source),
        }

    def dumps(self) -> str:
        """The file's text (indented JSON, a final newline)."""
        return json.dumps(self.to_dict(), indent=2) + "\n"

    @classmethod
    def from_dict(cls, data: dict, where: str) -> Sidecar:
        """Check and read a sidecar mapping.

        :param data: the parsed JSON
        :param where: the file, for messages
        """
        fmt, version = _get(data, "format", str, where), _get(data, "format_version", int, where)
        if fmt != FORMAT:
            raise ValueError(f"{where}: format is {fmt!r}, expected {FORMAT!r}: not a `gbsrl export` sidecar")
        if version != FORMAT_VERSION:
            raise ValueError(f"{where}: format_version {version} is not supported by this gbsrl-sb3 (reads "
                             f"{FORMAT_VERSION}); re-export the controller with this version's `gbsrl export`")
        unknown = sorted(set(data) - set(KEYS))
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown} (allowed: {', '.join(KEYS)})")
        onnx = _get(data, "onnx", dict, where)
        for key in ("file", "sha256", "input", "output"):
            _get(onnx, key, str, f"{where}: onnx")
        layout = _get(data, "layout", dict, where)
        sizes = {k: _get(layout, k, int, f"{where}: layout") for k in ("n_max", "n_beams", "obs_dim", "action_dim")}
        screen = data.get("screen")
        if "screen" not in data:
            raise ValueError(f"{where}: missing key 'screen' (null for a controller without screen)")
        return cls(
            onnx=onnx,
            **sizes,
            dt=float(_get(data, "dt", (int, float), where)),
            scan=ScanSlice.from_dict(_get(data, "scan", dict, where), f"{where}: scan"),
            action_map=ActionMap.from_dict(_get(data, "action_map", dict, where), f"{where}: action_map"),
            screen=None if screen is None else screen_from_dict(screen, f"{where}: screen"),
            source=dict(data.get("source") or {}),
        )


def read_sidecar(path: str | Path) -> Sidecar:
    """Read and check a ``controller.onnx.json``.

    :param path: the sidecar file
    :return: its contents
    :raises FileNotFoundError: no such file
    :raises ValueError: not valid JSON, or not a sidecar of this format version
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file; `gbsrl export RUN -o controller.onnx` writes it beside the .onnx")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not valid JSON: {err}") from None
    return Sidecar.from_dict(data, str(path))
