"""Robot and LiDAR specifications, and the map between the env's actions and (v, w): a contract
module, read by the envs (``envs.spec`` re-exports it) and by the screen's config
(:class:`gbsrl_sb3.safety.config.CBLFConfig` takes its defaults and checks from here).

Defaults are the Turtlebot3 Burger profile used by the paper (sec. V).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


def _check(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise ValueError(f"{where}: {msg}")


def check_robot(where: str, radius_name: str, radius: float, v_min: float, v_max: float, w_min: float,
                w_max: float) -> None:
    """The checks of a robot's footprint and actuator limits (:class:`RobotSpec`'s, also
    ``CBLFConfig``'s): ``radius > 0``, ``v_min < v_max``, ``w_min < w_max``.

    :param where: the error's prefix (``"robot"``, ``"CBLFConfig"``)
    :param radius_name: how the radius field is called there
    :raises ValueError: ``"{where}.{field}: ..."`` for the first check that fails
    """
    _check(radius > 0, f"{where}.{radius_name}", f"must be > 0, got {radius}")
    _check(v_min < v_max, f"{where}.v_min", f"need v_min < v_max, got v_min={v_min}, v_max={v_max}")
    _check(w_min < w_max, f"{where}.w_min", f"need w_min < w_max, got w_min={w_min}, w_max={w_max}")


def check_beams(where: str, n_beams: int, fov: float) -> None:
    """The checks of a LiDAR's beam count and field of view (:class:`LidarSpec`'s, also
    ``CBLFConfig``'s default layout): an integer ``n_beams >= 1`` (not a bool), ``0 < fov <= 2 pi``.

    :param where: the error's prefix (``"lidar"``, ``"CBLFConfig"``)
    :raises ValueError: ``"{where}.{field}: ..."`` for the first check that fails
    """
    ok = not isinstance(n_beams, bool) and isinstance(n_beams, (int, np.integer)) and n_beams >= 1
    _check(ok, f"{where}.n_beams", f"must be an integer >= 1, got {n_beams!r}")
    _check(0 < fov <= 2 * np.pi + 1e-9, f"{where}.fov", f"must be in (0, 2 pi] radians, got {fov}")


@dataclass(frozen=True)
class RobotSpec:
    """A differential-drive disk robot with saturated controls (eq. 1)."""

    radius: float = 0.105
    """Footprint radius in metres (Turtlebot3 Burger: about 0.105 m)."""
    v_min: float = 0.0
    """Lowest linear velocity in m/s."""
    v_max: float = 0.22
    """Highest linear velocity in m/s."""
    w_min: float = -2.84
    """Lowest angular velocity in rad/s."""
    w_max: float = 2.84
    """Highest angular velocity in rad/s."""
    @property
    def affine_actions(self) -> bool:
        """Whether :meth:`to_unicycle` and :meth:`from_unicycle` are this class's clipped affine
        maps of [-1, 1]^2 onto ``[low, high]``, so that the screen may apply them inside its
        compiled loop (:class:`gbsrl_sb3.safety.adapter.ScreenAdapter`): False for a subclass
        that changes any of them."""
        cls = type(self)
        return all(getattr(cls, name) is getattr(RobotSpec, name) for name in _AFFINE_MAP)

    def __post_init__(self) -> None:
        check_robot("robot", "radius", self.radius, self.v_min, self.v_max, self.w_min, self.w_max)

    @functools.cached_property
    def low(self) -> np.ndarray:
        """Lower control bounds (v_min, w_min)."""
        return np.array([self.v_min, self.w_min])

    @functools.cached_property
    def high(self) -> np.ndarray:
        """Upper control bounds (v_max, w_max)."""
        return np.array([self.v_max, self.w_max])

    @functools.cached_property
    def _half_range(self) -> np.ndarray:
        return 0.5 * (self.high - self.low)

    def saturate(self, action: np.ndarray) -> np.ndarray:
        """Map normalised actions in [-1, 1]^2 to saturated (v, w), stacked.

        :param action: ``[..., 2]``; values outside [-1, 1] are clipped (actuator saturation)
        :return: ``[..., 2]`` float64 (v, w)
        """
        a = np.minimum(np.maximum(np.asarray(action, dtype=np.float64), -1.0), 1.0)
        return self.low + (a + 1.0) * self._half_range

    def to_unicycle(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map normalised actions in [-1, 1]^2 to saturated (v, w).

        :param action: ``[..., 2]``; values outside [-1, 1] are clipped (actuator saturation)
        :return: ``(v, w)``, each ``[...]``
        """
        u = self.saturate(action)
        return u[..., 0], u[..., 1]

    def from_unicycle(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_unicycle`: (v, w) to normalised actions.

        :param v: linear velocities ``[...]``
        :param w: angular velocities ``[...]``
        :return: ``[..., 2]`` float32 actions in [-1, 1]
        """
        u = np.stack([np.asarray(v, dtype=np.float64), np.asarray(w, dtype=np.float64)], axis=-1)
        a = 2.0 * (u - self.low) / (self.high - self.low) - 1.0
        return np.clip(a, -1.0, 1.0).astype(np.float32)


_AFFINE_MAP = ("to_unicycle", "from_unicycle", "saturate", "low", "high", "_half_range")
"""The members of :class:`RobotSpec` that make its action map (see ``RobotSpec.affine_actions``)."""


@dataclass(frozen=True)
class LidarSpec:
    """A 2-D LiDAR laid out as ir-sim does: beams at
    ``linspace(-fov/2, +fov/2, n_beams)`` relative to the heading, robot's right to left."""

    n_beams: int = 36
    """Number of beams (36 in the paper)."""
    fov: float = np.pi
    """Angular field of view in radians (180 degrees in front of the robot), at most 2 pi."""
    r_max: float = 3.5
    """Maximum range R_max in metres; a beam that hits nothing reads r_max."""
    r_min: float = 0.0
    """Minimum range in metres: a return closer than this reads r_min (ir-sim's ``range_min``)."""
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Mounting pose (x, y, theta) of the sensor in the robot frame (ir-sim's ``offset``); the
    beams start there. The safety screen assumes a centred sensor (docs/screen.md)."""
    range_std: float = 0.0
    """Standard deviation in metres of Gaussian noise added to every return that hits something
    (ir-sim's ``std`` with ``noise: true``); 0 = exact ranges."""
    angle_std: float = 0.0
    """Standard deviation in radians of each beam's direction, drawn every scan (ir-sim's
    ``angle_std``); the scan is still reported at the nominal angles."""

    def __post_init__(self) -> None:
        check_beams("lidar", self.n_beams, self.fov)
        _check(self.r_max > 0, "lidar.r_max", f"must be > 0, got {self.r_max}")
        _check(0 <= self.r_min < self.r_max, "lidar.r_min", f"must be in [0, r_max={self.r_max}), got {self.r_min}")
        _check(len(self.offset) == 3, "lidar.offset", f"must be [x, y, theta], got {self.offset!r}")
        _check(self.range_std >= 0, "lidar.range_std", f"must be >= 0, got {self.range_std}")
        _check(self.angle_std >= 0, "lidar.angle_std", f"must be >= 0, got {self.angle_std}")

    @property
    def noisy(self) -> bool:
        """Whether scans are random (range or angle noise)."""
        return self.range_std > 0 or self.angle_std > 0

    @property
    def centred(self) -> bool:
        """Whether the sensor sits at the robot's centre, facing forward."""
        return not any(self.offset)

    @property
    def angles(self) -> np.ndarray:
        """Beam angles in the robot frame, right to left, ``[n_beams]``."""
        if self.n_beams == 1:
            return np.zeros(1)
        return np.linspace(-self.fov / 2, self.fov / 2, self.n_beams)


__all__ = ["LidarSpec", "RobotSpec", "check_beams", "check_robot"]
