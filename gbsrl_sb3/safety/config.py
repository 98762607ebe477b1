"""Settings of the CBLF screen (:class:`CBLFConfig`) and the beam geometry derived from them.

The screen's maths is in :mod:`gbsrl_sb3.safety.cblf`; the beam convention (which direction
each range of a scan points in) is explained in ``docs/screen.md``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gbsrl_sb3.safety import cblf_jit
from gbsrl_sb3.spec import LidarSpec, RobotSpec, check_beams, check_robot


class CBLFWiringWarning(UserWarning):
    """The screen's view of the scan may be wrong: the env reported a collision after an action
    the screen had verified (the scan may not be in the order of ``CBLFConfig.beam_angles``), or
    the LiDAR is off-centre or noisy."""


_TWO_PI = 2.0 * np.pi
LIVENESS = ("none", "escape")
"""The values of :attr:`CBLFConfig.liveness`."""
ESCAPE_SIDES = ("right", "left", "open")
"""The values of :attr:`CBLFConfig.escape_side`."""
STALL_COUNTS = ("in_a_row", "since_progress")
"""The values of :attr:`CBLFConfig.stall_count`."""


def _fail(name: str, msg: str) -> None:
    raise ValueError(f"CBLFConfig.{name}: {msg}")


def _real(name: str, value: Any) -> float:
    """A finite real number, or a ValueError naming the field."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not np.isfinite(value):
        _fail(name, f"must be a finite number, got {value!r}")
    return float(value)


def _beam_angles(value: Any) -> np.ndarray:
    """``beam_angles`` as a float64 array ``[n_b]``, or a ValueError naming the field."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        _fail("beam_angles", f"must be a sequence of angles in radians, got {value!r}")
    if a.ndim != 1 or a.size < 1 or not np.all(np.isfinite(a)):
        _fail("beam_angles", f"must be a non-empty 1-D sequence of finite angles, got {value!r}")
    s = np.sort(a)
    if np.any(s[1:] == s[:-1]):
        _fail("beam_angles", f"two beams have the same angle {float(s[1:][s[1:] == s[:-1]][0])!r} rad; give each beam once")
    return a


def _ring_gaps(a: np.ndarray) -> np.ndarray:
    """Gaps between neighbouring beam directions round the whole turn, ``[n_b]`` (sum 2 pi)."""
    m = np.sort(np.mod(a, _TWO_PI))
    return np.diff(np.append(m, m[0] + _TWO_PI))


def _evenly_round(a: np.ndarray) -> bool:
    """Three or more beams evenly spaced round the whole turn (a 360-degree LiDAR)."""
    if a.size < 3:
        return False
    gaps = _ring_gaps(a)
    return bool(gaps.max() - gaps.min() <= 1e-6)


def _blind_gap(gaps: np.ndarray, fov: float | None) -> int:
    """Which gap between neighbouring beams is the blind cone: the narrowest one at least
    ``2 pi - fov`` wide, or the widest one when the field of view is not given."""
    wide = gaps >= _TWO_PI - fov - 1e-9 if fov is not None else np.zeros(gaps.shape, dtype=bool)
    return int(np.argmin(np.where(wide, gaps, np.inf))) if wide.any() else int(np.argmax(gaps))


def _is_blind(gaps: np.ndarray, fov: float | None) -> bool:
    """The last gap is (up to rounding) the one :func:`_blind_gap` picks."""
    k = _blind_gap(gaps, fov)
    if fov is None or gaps[k] < _TWO_PI - fov - 1e-9:  # the widest
        return bool(gaps[-1] >= gaps[k] - 1e-9)
    return bool(_TWO_PI - fov - 1e-9 <= gaps[-1] <= gaps[k] + 1e-9)  # the narrowest at least 2 pi - fov wide


def _sorted_beams(a: np.ndarray, fov: float | None, ring: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Beam angles sorted counter-clockwise (increasing, spanning at most 2 pi) and the scan index
    of every sorted beam (None: the angles are used as given).

    The beams are sorted by direction, a ring (``fov = 2 pi``) from -pi, any other scan from
    the beam after its blind cone (:func:`_blind_gap`). Angles whose values already increase
    in that order keep them bitwise (the default layouts: there ``perm`` is None, the identity);
    otherwise the first is wrapped into (-pi, pi] ([-pi, pi) for a ring) and the others follow it.

    :param a: ``[n_b]`` angles in the scan's order, radians
    :param fov: the field of view, radians, or None when not given
    :param ring: the scan is a closed ring (no blind cone)
    :return: ``(phi, perm)`` with ``phi[j]`` the direction of range ``perm[j]`` of the scan
    """
    if a.size == 1:
        return a, None
    perm = None if np.all(np.diff(a) > 0) else np.argsort(a, kind="stable")
    s = a if perm is None else a[perm]  # [n_b] the values, sorted
    gaps = np.append(np.diff(s), _TWO_PI - (s[-1] - s[0]))  # [n_b] gap after each beam; the last: round to the first
    if gaps[-1] >= -1e-9 and (ring or _is_blind(gaps, fov)):
        return s, perm
    if ring:
        d = np.where((a >= -np.pi) & (a < np.pi), a, np.mod(a + np.pi, _TWO_PI) - np.pi)  # [n_b] in [-pi, pi)
        perm = np.argsort(d, kind="stable")
        return d[perm], perm
    m = np.mod(a, _TWO_PI)  # [n_b] in [0, 2 pi)
    perm = np.argsort(m, kind="stable")
    gaps = np.diff(np.append(m[perm], m[perm[0]] + _TWO_PI))  # [n_b] gap after each sorted beam
    perm = np.roll(perm, -(_blind_gap(gaps, fov) + 1))  # start after the blind cone
    if np.all(np.diff(a[perm]) > 0) and a[perm[-1]] - a[perm[0]] < _TWO_PI:
        return a[perm], perm
    m0 = m[perm[0]]
    phi = np.mod(m[perm] - m0, _TWO_PI)  # [n_b] from the first beam, increasing
    phi += m0 - _TWO_PI if m0 > np.pi else m0
    return phi, perm


@dataclass(frozen=True)
class _Beams:
    """Beam geometry derived from a config (internal)."""

    phi: np.ndarray  # [n_b] beam angles sorted counter-clockwise: increasing, spanning at most 2 pi
    perm: np.ndarray | None  # [n_b] scan index of every sorted beam (phi = angles[perm] + 2 pi k); None: as given
    phi_turn: np.ndarray  # [n_b] phi wrapped into [-pi, pi) (the turn toward a beam, eq. 9 and the fallback)
    cos_half_gap: np.ndarray  # [W] cos(Delta_j / 2) of every wedge
    wraps: bool  # a wedge joins the last beam to the first (360-degree scan)
    uv: np.ndarray  # [2, n_b] unit vectors of the beams
    uv_edge: np.ndarray  # [2, 2] unit vectors of the first and last beams (edges of the blind cone)
    tau: np.ndarray  # [n] checkpoint times k dt, k = 1 .. n
    bump: np.ndarray  # [n] obstacle_speed dt at k = 1, else 0
    phi_rel: np.ndarray  # [n_b] beam angles from the first beam
    cone_vacuous: bool  # the blind-cone condition holds for every admissible action (no need to check it)
    f_cand: np.ndarray  # [F A] v factor of every candidate, factor-major
    w_cand: np.ndarray  # [F A] w of every candidate: Omega_align (eq. 9) for every factor
    v_escape: np.ndarray  # [E A] the escape candidates' v (liveness "escape": escape_speeds x v_max), speed-major; [0] else
    w_escape: np.ndarray  # [E A] their w: Omega_align for every speed


@dataclass(frozen=True)
class CBLFConfig:
    """Settings of the CBLF screen (paper sec. IV-B; the geometry: :mod:`gbsrl_sb3.safety.cblf`).

    Range ``i`` of every scan given to the screen is read along ``angles[i]``: from
    ``beam_angles``, in the scan's order, or the default layout of ``n_beams`` and ``fov``
    (the beam convention, the default layouts and the blind cone: ``docs/screen.md``). Check
    the wiring once with :meth:`check_wiring`. The robot's and the LiDAR's defaults and checks
    are those of :class:`gbsrl_sb3.spec.RobotSpec` and :class:`gbsrl_sb3.spec.LidarSpec`.
    """

    r_safe: float = 0.2
    """Radius of the safety disk C(s_{t+n}, r_safe) of eq. (8) around the predicted centre, metres; >= robot_radius."""
    robot_radius: float = RobotSpec.radius
    """Radius of the robot's disk footprint in metres (``RobotSpec.radius``)."""
    horizon_steps: int = 10
    """Number n of env steps in the prediction horizon Delta T = n dt of eq. (7)."""
    dt: float = 0.1
    """Env time step in seconds (one checkpoint per step)."""
    n_beams: int | None = None
    """Number of LiDAR beams (default ``LidarSpec.n_beams``); with ``beam_angles`` it must match their
    count or be None."""
    fov: float | None = None
    """Field of view in radians, up to 2 pi (default ``LidarSpec.fov``). With ``beam_angles`` it defaults to their
    span (2 pi when they are evenly spaced round the whole turn); 2 pi makes the scan a closed
    ring (a 360-degree LiDAR: no blind cone)."""
    beam_angles: tuple[float, ...] | None = None
    """Angle of every beam of the scan, in the scan's order: ``beam_angles[i]`` is the direction of
    range ``i`` (``docs/screen.md``); two beams may not have the same angle. None: the default
    layout from ``n_beams`` and ``fov``. After construction it always holds the angles in use
    (the default layout's too)."""
    r_max: float = LidarSpec.r_max
    """Maximum LiDAR range R_max in metres; a beam that hits nothing reads r_max."""
    v_min: float = RobotSpec.v_min
    """Lowest linear velocity in m/s."""
    v_max: float = RobotSpec.v_max
    """Highest linear velocity in m/s."""
    w_min: float = RobotSpec.w_min
    """Lowest angular velocity in rad/s."""
    w_max: float = RobotSpec.w_max
    """Highest angular velocity in rad/s."""
    v_factors: tuple[float, ...] = (1.0, 0.8)
    """Candidate linear velocities as fractions of v_t, eq. (9): {v_t, 0.8 v_t}."""
    epsilon: float = 0.01
    """|w| below which eq. (7) uses the straight-line branch, rad/s."""
    obstacle_speed: float = 0.0
    """Fastest speed of any obstacle in m/s (other robots count); the first checkpoint grows by
    obstacle_speed * dt. 0 for a static world; :meth:`from_specs` uses the robot's v_max."""
    fallback_turn: str = "open"
    """Turn of the fallback stop: ``"open"`` turns toward the beam with the most free space
    (``w = 2 phi / Delta T``, clipped), which breaks face-to-face deadlocks; ``"nominal"`` keeps
    the policy's w."""
    keep_r_safe: bool = False
    """Every moving action's first checkpoint disk is at least ``r_safe + obstacle_speed dt``: a
    moving robot keeps ``r_safe`` round its next centre, plus a neighbour's reach in one step, so
    that its stop at the next step is verified again (``docs/screen.md``, "When the stop cannot be
    verified"). False: the paper's disk, ``robot_radius + |v| dt + obstacle_speed dt``."""
    liveness: str = "none"
    """``"none"``: the paper's screen, a pure function of the scan and the action. ``"escape"``: the
    wrappers add a way out of deadlocks (``docs/screen.md``, "Liveness"): a row screened for
    ``stall_steps`` steps in a row without moving ``stall_distance`` is *stalled*; it then holds an
    escape for ``escape_steps`` steps, a nominal action toward a heading ``escape_angle`` to the
    ``escape_side`` of its own at the stall, at ``escape_speed``, which the same check screens, and
    a fallback that turns in place toward that side. An escaping row (with ``stop_last``, every
    row) also tries ``escape_speeds`` before it falls back to the stop."""
    stall_steps: int = 10
    """Screened steps without progress after which a row is stalled (``liveness="escape"``; which
    steps count: :attr:`stall_count`)."""
    stall_count: str = "in_a_row"
    """Which screened steps make a stall: ``"in_a_row"``, ``stall_steps`` in a row (a step the
    policy's action passes starts the count afresh); ``"since_progress"``, ``stall_steps`` since the
    row last moved ``stall_distance``, whether or not steps the policy's action passes lie between
    them (a robot that turns one way where its action passes and is turned back the other way where
    it does not, every other step, stalls too)."""
    stall_distance: float = 0.05
    """Progress, metres: a row that moves this far from where its screened steps began is not stalled."""
    escape_steps: int = 20
    """Steps an escape is held (hysteresis: it is not dropped when the policy's action becomes safe)."""
    escape_side: str = "right"
    """The side every robot clears to: ``"right"`` (clockwise) or ``"left"``, the same for all robots;
    or ``"open"``: to the left where the left half of the scan at the stall is clearly more open
    (its mean range more than ``escape_open_ratio`` times the right half's, e.g. a doorway beside a
    robot stalled at a wall), else to the right, as with ``"right"``."""
    escape_open_ratio: float = 1.5
    """With ``escape_side="open"``: how much more open (mean range) the left half of the scan must be
    than the right half for an escape to turn left; near-symmetric scans keep the right."""
    escape_angle: float = 1.2
    """How far the escape's heading lies to ``escape_side`` of the heading at the stall, radians."""
    escape_speed: float = 0.5
    """Linear velocity of the escape's nominal action as a fraction of v_max."""
    escape_turn: float = 1.42
    """Largest turn rate of the escape's nominal action, and the turn rate of its fallback, rad/s."""
    escape_speeds: tuple[float, ...] = (1.0, 0.5)
    """Extra candidate speeds of an escaping row, as fractions of v_max (``liveness="escape"``):
    tried along every beam, nearest to the nominal action first, when no candidate of eq. (9) is
    feasible, before the fallback stops the robot."""
    stop_last: bool = True
    """With ``liveness="escape"``: every row, not only an escaping one, tries ``escape_speeds``
    before its fallback stops it, so that the screen stops a robot only when no speed moves it
    safely. False: a row that holds no escape is screened as by the paper's screen, bitwise."""
    intervention_penalty: float = 0.0
    """Reward a row loses at each step per unit of ``||a - a*||^2``, the squared distance between the
    policy's action ``a`` (clipped to the action space) and the executed one ``a*``, in the env's
    action units (normalised to [-1, 1] in coop_nav). A learning signal that the screen replaced the
    action (``docs/screen.md``, "Learning to yield"); 0: the paper's, the reward is untouched. It
    changes the reward only, never what is executed."""
    _beams: _Beams = field(init=False, repr=False, compare=False)
    _kernel_args: tuple = field(init=False, repr=False, compare=False)  # the compiled screen's view of _beams

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen dataclass: normalise fields in place
        for name in ("r_safe", "robot_radius", "dt", "r_max", "v_min", "v_max", "w_min", "w_max", "epsilon", "obstacle_speed"):
            set_(self, name, _real(name, getattr(self, name)))
        check_robot("CBLFConfig", "robot_radius", self.robot_radius, self.v_min, self.v_max, self.w_min, self.w_max)
        if self.r_safe < self.robot_radius:
            msg = f"must be >= robot_radius ({self.robot_radius}), got {self.r_safe}: the safety disk must contain the robot"
            _fail("r_safe", msg)
        n = self.horizon_steps
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            _fail("horizon_steps", f"must be an integer >= 1, got {n!r}")
        set_(self, "horizon_steps", int(n))
        if self.dt <= 0:
            _fail("dt", f"must be > 0 seconds, got {self.dt}")
        if self.r_max <= self.r_safe:
            _fail("r_max", f"must exceed r_safe ({self.r_safe}) metres, got {self.r_max}: nothing could be verified")
        if self.epsilon <= 0:
            _fail("epsilon", f"must be > 0, got {self.epsilon}")
        if self.fallback_turn not in ("open", "nominal"):
            _fail("fallback_turn", f"must be 'open' or 'nominal', got {self.fallback_turn!r}")
        if self.obstacle_speed < 0:
            _fail("obstacle_speed", f"must be >= 0 m/s, got {self.obstacle_speed}")
        self._check_liveness()
        try:
            factors = tuple(_real("v_factors", f) for f in self.v_factors)
        except TypeError:
            _fail("v_factors", f"must be a sequence of numbers, got {self.v_factors!r}")
        if not factors or min(factors) < 0:
            _fail("v_factors", f"must be a non-empty sequence of numbers >= 0, got {self.v_factors!r}")
        set_(self, "v_factors", factors)
        self._set_beams()
        if not self.v_min <= 0.0 <= self.v_max:
            warnings.warn(
                f"CBLFConfig: v range [{self.v_min}, {self.v_max}] excludes 0, so the fallback cannot stop the robot "
                "and is not guaranteed safe"
            )

    def _check_liveness(self) -> None:
        """Validate and normalise ``keep_r_safe``, the liveness fields and ``intervention_penalty``."""
        set_ = object.__setattr__
        for name in ("keep_r_safe", "stop_last"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                _fail(name, f"must be True or False, got {getattr(self, name)!r}")
            set_(self, name, bool(getattr(self, name)))
        if self.liveness not in LIVENESS:
            _fail("liveness", f"must be one of {list(LIVENESS)}, got {self.liveness!r}")
        if self.escape_side not in ESCAPE_SIDES:
            _fail("escape_side", f"must be one of {list(ESCAPE_SIDES)}, got {self.escape_side!r}")
        if self.stall_count not in STALL_COUNTS:
            _fail("stall_count", f"must be one of {list(STALL_COUNTS)}, got {self.stall_count!r}")
        for name in ("stall_steps", "escape_steps"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
                _fail(name, f"must be an integer >= 1, got {n!r}")
            set_(self, name, int(n))
        for name in ("stall_distance", "escape_angle", "escape_speed", "escape_turn", "intervention_penalty",
                     "escape_open_ratio"):
            set_(self, name, _real(name, getattr(self, name)))
        for name, ok, allowed in (
            ("intervention_penalty", self.intervention_penalty >= 0, ">= 0 (a reward lost per unit of ||a - a*||^2)"),
            ("stall_distance", self.stall_distance > 0, "> 0 metres"),
            ("escape_speed", 0 < self.escape_speed <= 1, "a fraction of v_max in (0, 1]"),
            ("escape_angle", 0 <= self.escape_angle <= np.pi, "in [0, pi] radians"),
            ("escape_turn", self.escape_turn > 0, "> 0 rad/s"),
            ("escape_open_ratio", self.escape_open_ratio >= 1, ">= 1 (the left half at least as open as the right)"),
        ):
            if not ok:
                _fail(name, f"must be {allowed}, got {getattr(self, name)}")
        try:
            speeds = tuple(_real("escape_speeds", f) for f in self.escape_speeds)
        except TypeError:
            _fail("escape_speeds", f"must be a sequence of numbers, got {self.escape_speeds!r}")
        if any(not 0 < f <= 1 for f in speeds):
            _fail("escape_speeds", f"must be fractions of v_max in (0, 1], got {self.escape_speeds!r}")
        set_(self, "escape_speeds", speeds)

    @property
    def escape_sign(self) -> float:
        """The sign of a turn toward ``escape_side``: -1 (clockwise) for ``"right"`` (and the default
        of ``"open"``), +1 for ``"left"``."""
        return 1.0 if self.escape_side == "left" else -1.0

    def escape_signs(self, ranges: np.ndarray) -> np.ndarray:
        """The escape's turn sign per row from its scan at the stall (:attr:`escape_side`).

        :param ranges: ``[R, n_beams]`` the rows' scans, metres, along :attr:`angles`
        :return: ``[R]`` -1 (right) or +1 (left)
        """
        angles = self.angles
        ranges = np.asarray(ranges, dtype=np.float64).reshape(-1, len(angles))
        if self.escape_side != "open":
            return np.full(len(ranges), self.escape_sign)
        left, right = ranges[:, angles > 0].mean(axis=1), ranges[:, angles < 0].mean(axis=1)  # [R] each
        return np.where(left > self.escape_open_ratio * right, 1.0, -1.0)

    def _set_beams(self) -> None:
        set_ = object.__setattr__
        if self.beam_angles is None:
            n = LidarSpec.n_beams if self.n_beams is None else self.n_beams
            fov = LidarSpec.fov if self.fov is None else _real("fov", self.fov)
            check_beams("CBLFConfig", n, fov)
            if n == 1:
                angles = np.zeros(1)
            elif fov >= _TWO_PI - 1e-9:  # a closed ring: -pi once, not also +pi
                angles = np.linspace(-np.pi, np.pi, int(n), endpoint=False)
            else:
                angles = np.linspace(-fov / 2, fov / 2, int(n))
            phi, perm = angles, None
        else:
            angles = _beam_angles(self.beam_angles)
            n = angles.size
            if self.n_beams is not None and self.n_beams != n:
                _fail("n_beams", f"is {self.n_beams} but beam_angles has {n} angles; give one of them")
            ring = _evenly_round(angles)
            fov = None if self.fov is None else _real("fov", self.fov)
            phi, perm = _sorted_beams(angles, fov, ring if fov is None else fov >= _TWO_PI - 1e-9)
            span = float(phi[-1] - phi[0])
            if fov is None:
                fov = _TWO_PI if ring else span
            if not span - 1e-9 <= fov <= _TWO_PI + 1e-9:
                _fail("fov", f"must lie in [span of beam_angles = {span:.6g}, 2 pi], got {fov}")
        set_(self, "n_beams", int(n))
        set_(self, "fov", float(fov))
        set_(self, "beam_angles", tuple(float(p) for p in angles))
        wraps = bool(fov >= _TWO_PI - 1e-9)
        gaps = np.diff(phi)  # [n_b - 1]
        if n == 1:
            gaps = np.array([_TWO_PI if wraps else 0.0])  # one wedge: the beam itself (or the whole turn)
        elif wraps:
            gaps = np.append(gaps, max(_TWO_PI - (phi[-1] - phi[0]), 0.0))
        # the turn toward each beam: its direction in [-pi, pi) (straight behind: -pi, a right turn), as is if there
        phi_turn = np.where((phi >= -np.pi) & (phi < np.pi), phi, np.mod(phi + np.pi, _TWO_PI) - np.pi)  # [n_b]
        w_align = np.unique(np.clip(2.0 * phi_turn / self.horizon, self.w_min, self.w_max))  # [A] eq. (9), ascending
        uv = np.stack([np.cos(phi), np.sin(phi)])  # [2, n_b]
        steps = np.arange(1, self.horizon_steps + 1)
        tau, bump = steps * self.dt, self.obstacle_speed * self.dt * (steps == 1)
        # a LiDAR over the front half-plane sees every forward step except its rear swing, which
        # _blind_cone admits (chord bearings below pi / 3): nothing to check unless v can be < 0
        turn = max(abs(self.w_min), abs(self.w_max)) * self.dt / 2
        span = phi[-1] - phi[0]
        cone_end = np.mod(phi[-1] - np.pi / 2 + 1e-9, _TWO_PI) + (_TWO_PI - span)  # from +pi/2 ccw to the first beam
        front = span >= np.pi - 1e-9 and cone_end <= np.pi + 2e-9  # the blind cone lies behind the robot
        vacuous = wraps or (front and self.v_min >= 0.0 and turn <= np.pi / 3)
        f_cand = np.repeat(self.v_factors, w_align.size)  # [F A]
        w_cand = np.tile(w_align, len(self.v_factors))  # [F A]
        speeds = self.escape_speeds if self.liveness == "escape" else ()
        v_escape = np.clip(np.repeat(np.asarray(speeds, dtype=np.float64) * self.v_max, w_align.size), self.v_min, self.v_max)
        w_escape = np.tile(w_align, len(speeds))  # [E A]
        beams = _Beams(phi, perm, phi_turn, np.cos(gaps / 2), wraps, uv, uv[:, [0, -1]], tau, bump, phi - phi[0], vacuous,
                       f_cand, w_cand, v_escape, w_escape)
        set_(self, "_beams", beams)
        set_(self, "_kernel_args", cblf_jit.kernel_args(self))

    @classmethod
    def from_specs(cls, robot: Any, lidar: Any, dt: float, **overrides: Any) -> CBLFConfig:
        """Build the config from the env's specs.

        :param robot: a :class:`gbsrl_sb3.spec.RobotSpec` (radius and actuator limits)
        :param lidar: a :class:`gbsrl_sb3.spec.LidarSpec` (beams, field of view, R_max); its ``angles``,
            where it has them, become ``beam_angles`` (the scan's own order; unless ``n_beams``,
            ``fov`` or ``beam_angles`` are overridden)
        :param dt: the env's time step in seconds
        :param overrides: any other field (``r_safe``, ``horizon_steps``, ...); ``obstacle_speed``
            defaults to ``robot.v_max`` (a world of identical screened robots)
        :return: the config
        """
        kwargs = dict(
            robot_radius=robot.radius, v_min=robot.v_min, v_max=robot.v_max, w_min=robot.w_min, w_max=robot.w_max,
            n_beams=lidar.n_beams, fov=lidar.fov, r_max=lidar.r_max, dt=dt, obstacle_speed=robot.v_max,
        )
        angles = getattr(lidar, "angles", None)  # the LiDAR's own beams, in its scan's order
        if angles is not None and not callable(angles) and not {"n_beams", "fov", "beam_angles"} & overrides.keys():
            kwargs["beam_angles"] = tuple(float(p) for p in np.asarray(angles, dtype=np.float64).reshape(-1))
        kwargs.update(overrides)
        offset, std = tuple(getattr(lidar, "offset", (0.0, 0.0, 0.0))), float(getattr(lidar, "range_std", 0.0))
        if any(offset) or std > 0:
            warnings.warn(f"CBLFConfig.from_specs: the screen reads every scan as exact and taken at the robot's centre, "
                          f"facing forward; this LiDAR has offset {list(offset)} and range noise std {std} m. Its "
                          "guarantee then holds only up to that error: add a margin to r_safe (e.g. |offset| + 3 std) "
                          "or mount the sensor centrally", CBLFWiringWarning, stacklevel=2)
        return cls(**kwargs)

    @classmethod
    def from_env(cls, env: Any, **overrides: Any) -> CBLFConfig:
        """Build the config from the specs an env offers (:func:`gbsrl_sb3.safety.adapter.env_specs`).

        :param env: a gymnasium, PettingZoo or SB3 vector env offering ``robot``, ``lidar``, ``dt``
        :param overrides: as in :meth:`from_specs`
        :return: the config
        """
        from gbsrl_sb3.safety.adapter import SPEC_ATTRS, env_specs

        specs = env_specs(env)
        if specs is None:
            raise ValueError(f"CBLFConfig.from_env: {type(env).__name__} offers no {' / '.join(SPEC_ATTRS)}; "
                             "build the config with CBLFConfig(...) or CBLFConfig.from_specs(robot, lidar, dt)")
        return cls.from_specs(specs.robot, specs.lidar, specs.dt, **overrides)

    @property
    def horizon(self) -> float:
        """Prediction horizon Delta T = n dt of eq. (7), seconds."""
        return self.horizon_steps * self.dt

    @property
    def angles(self) -> np.ndarray:
        """Beam angles in the scan's order, ``[n_beams]``: range ``i`` of a scan is read along
        ``angles[i]`` (``docs/screen.md``); a copy of ``beam_angles``."""
        return np.array(self.beam_angles, dtype=np.float64)

    def check_wiring(self, scan: Any, bearing: float, tolerance: float | None = None) -> float:
        """Check that a scan is read along the right angles: put an obstacle (a wall, a box, a
        post) nearer the robot than anything else, at a known ``bearing``, take one scan from
        your env, and pass it here. The beams this config points nearest the obstacle must read
        the shortest range. Do it at two bearings that are not opposite, e.g. ahead (0) and to
        the left (pi / 2): a mirrored scan (clockwise for counter-clockwise) passes at 0 and pi.

        :param scan: ``[n_beams]`` ranges in metres, in the env's order (as ``scan_fn`` returns them)
        :param bearing: direction of the obstacle's nearest point, an angle as ``beam_angles``
        :param tolerance: largest admissible angle between ``bearing`` and a shortest beam,
            radians; default the widest gap between neighbouring beams (blind cone excluded)
        :return: the angle in radians between ``bearing`` and the shortest beam
        :raises ValueError: the shortest beam points elsewhere by this config's ``beam_angles``
            (the scan is in another order: fix ``beam_angles``), or the scan cannot tell
        """
        r = np.asarray(scan, dtype=np.float64)
        if r.shape != (self.n_beams,):
            raise ValueError(f"CBLFConfig.check_wiring: expected one scan of {self.n_beams} ranges, got shape {r.shape}")
        bearing = float(bearing)
        b, a = self._beams, self.angles
        gaps = np.diff(b.phi)  # [n_b - 1]
        if b.wraps:
            gaps = np.append(gaps, _TWO_PI - b.phi_rel[-1])
        tol = float(gaps.max(initial=0.0)) if tolerance is None else float(tolerance)
        if not b.wraps and b.phi_rel[-1] + 1e-9 < np.mod(bearing - b.phi[0], _TWO_PI) < _TWO_PI - 1e-9:
            raise ValueError(f"CBLFConfig.check_wiring: bearing {np.degrees(bearing):.1f} deg is in the blind cone "
                             f"(beams from {np.degrees(b.phi[0]):.1f} to {np.degrees(b.phi[-1]):.1f} deg)")
        r = np.where(np.isnan(r), np.inf, r)  # NaN: no reading
        low = float(r.min())
        near = r <= low + 1e-9 * max(1.0, low)  # [n_b] the shortest beams (a wall between two beams: both)
        if low >= self.r_max or near.all():
            raise ValueError("CBLFConfig.check_wiring: the scan shows no nearest obstacle (every beam reads the same); "
                             "place one nearer than r_max and than everything else")
        off = np.abs(np.mod(a - bearing + np.pi, _TWO_PI) - np.pi)  # [n_b] angle of every beam from the bearing
        worst = int(np.argmax(np.where(near, off, -1.0)))
        if off[worst] > tol + 1e-9:
            j = int(np.argmin(off))
            raise ValueError(
                f"CBLFConfig.check_wiring: the shortest range of the scan ({r[worst]:.3g} m) is beam {worst}, which "
                f"beam_angles put at {np.degrees(a[worst]):.1f} deg, but the obstacle is at {np.degrees(bearing):.1f} deg "
                f"(beam {j} by beam_angles, reading {r[j]:.3g} m). The scan is not in the order of beam_angles: range i "
                "must be the beam at beam_angles[i] (radians, 0 ahead, counter-clockwise positive); pass your LiDAR's "
                "angles as CBLFConfig(beam_angles=...) (docs/screen.md)"
            )
        return float(off[near].max())

    def __repr__(self) -> str:
        b = self._beams
        beams = f"{self.n_beams} beams over {np.degrees(self.fov):.1f} deg" + (" (360)" if b.wraps else "")
        return (
            f"CBLFConfig(r_safe={self.r_safe:g}, robot_radius={self.robot_radius:g}, "
            f"horizon={self.horizon_steps}x{self.dt:g}s, {beams}, r_max={self.r_max:g}, "
            f"v=[{self.v_min:g}, {self.v_max:g}], w=[{self.w_min:g}, {self.w_max:g}], "
            f"v_factors={self.v_factors}, epsilon={self.epsilon:g}, obstacle_speed={self.obstacle_speed:g}, "
            f"fallback_turn={self.fallback_turn!r}"
            + (", keep_r_safe=True" if self.keep_r_safe else "")
            + (f", liveness={self.liveness!r}" if self.liveness != "none" else "") + ")"
        )


__all__ = ["ESCAPE_SIDES", "LIVENESS", "STALL_COUNTS", "CBLFConfig", "CBLFWiringWarning"]
