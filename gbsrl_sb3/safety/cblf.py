r"""LiDAR-based CBLF safety screen (paper sec. IV-B, eq. 7-9): pure functions of numpy arrays.

The maths below is written in batched numpy (the reference); :func:`screen` runs the same search
as one compiled loop over rows (:mod:`gbsrl_sb3.safety.cblf_jit`) when numba imports.

The screen maps the policy's nominal action :math:`u_t = (v_t, \omega_t)` to a verified
action :math:`u_t^*`. Everything works in the robot's current frame: the robot (and the
LiDAR) at the origin, heading +x, +y to its left.

Beams
    Range ``i`` of a scan is read along the angle ``CBLFConfig.angles[i]`` (``beam_angles``):
    radians from straight ahead, counter-clockwise positive (+pi/2 is the robot's left). The
    angles may come in any order (clockwise, counter-clockwise from ahead, ...) and need not be
    wrapped; the screen sorts them counter-clockwise once, when the config is built, and reads
    every scan through the same permutation (:func:`_check_scan`), so below ``phi_j`` are the
    sorted angles and ``d_j`` their ranges. See ``docs/screen.md`` and
    :meth:`CBLFConfig.check_wiring`.

Prediction, eq. (7)
    :func:`predict_arc`: the pose after ``tau`` seconds of constant (v, w), on the arc for
    ``|w| >= epsilon`` and on the straight line otherwise. The screen checks the predicted
    centre after every step ``tau_k = k dt``, ``k = 1 .. n``, of the horizon ``Delta T = n dt``
    (the *checkpoints*), not only at the horizon.

Known free space (the "wedge model")
    Between two neighbouring beams ``phi_j < phi_{j+1}`` (gap ``Delta_j``) the free space is
    taken to be the circular sector of radius

    .. math:: m_j = \max\big(\min(d_j, d_{j+1}) \cos(\Delta_j / 2),\ r_{robot}\big)

    with ``d_j`` the range of beam j. A straight edge that crosses both beams comes no nearer than
    ``min(d) cos(Delta/2)`` inside the wedge (equal when it is perpendicular to the wedge's
    bisector: a wall straight ahead between two beams is seen exactly), and so does an edge
    that ends between them (a box corner, the end of a wall) - which is why this, and not the
    segment between the two hits, is the model. The ``r_robot`` floor says that the robot's
    own footprint is free. An obstacle that pokes between two beams nearer than that (thinner
    than the beam spacing at its range, or a sharp corner pointing at the robot)
    is what no sampled scan can exclude: the margins below absorb small ones. A 360-degree scan
    (``fov = 2 pi``) also has the wedge from its last beam round to its first; otherwise the
    directions outside ``[phi_0, phi_last]`` form the *blind cone*.

Safety value, eq. (8)
    :func:`safety_value`. At checkpoint k the robot claims a disk of radius

    .. math:: \rho_k = r_{robot} + |v| \Delta t + [k = 1]\, v_{obs} \Delta t, \qquad
              \rho_n \leftarrow \max(\rho_n, r_{safe})

    ``|v| dt`` covers the footprint between two checkpoints (the centre is never farther than one
    step's arc length from the next checkpoint), so the checkpoint disks contain the whole swept
    footprint: a safe end disk beyond a thin obstacle is not safe. ``v_obs dt``
    (``obstacle_speed``) keeps two screened robots from stepping into the same gap. The horizon
    disk is the paper's safety disk ``C(s_{t+n}, r_safe)``. For a disk of centre ``c`` (bearing
    ``alpha``) and radius ``rho``:

    * ``d_outer(phi)`` is the far root of the ray-circle intersection,
      ``t(phi) = c.u + sqrt(rho^2 - |c|^2 + (c.u)^2)`` with ``u = (cos phi, sin phi)``: the
      farthest point of the disk on the beam, conservative against the near root. ``t`` is
      largest towards ``c`` and decreases away from it, so the farthest point of the disk inside
      a wedge lies on the wedge's ray nearest ``alpha``: ``|c| + rho`` in the wedge that holds
      ``alpha``, ``max(t(phi_j), t(phi_{j+1}))`` in the others. This is how the beams adjacent to
      the sector enter: a disk lying *between* two beams, met by neither, is checked against
      both through its far extent ``|c| + rho``.
    * ``Phi_sector`` is the set of beams whose ray meets the disk (angular half-width
      ``asin(rho / |c|)`` around ``alpha``), plus the two bounding the wedge that holds
      ``alpha``. When ``|c| <= rho`` the disk contains the robot and every beam meets it; no
      special case is needed.
    * per beam, the free radius is the smaller ``m`` of the wedges beside it,
      ``M_i = min(m_{i-1}, m_i)``, so that
      ``min_j (m_j - max(t_j, t_{j+1})) = min_i (M_i - t_i)``: eq. (8) with ``d_LiDAR(phi_i)``
      replaced by its conservative ``M_i``.

    .. math:: h = \min_k \min\Big(R_{max} - (|c_k| + \rho_k),\ \min_{\phi_i \in \Phi_{sector}}
              (M_i - t_k(\phi_i)),\ m_{j^*} - (|c_k| + \rho_k)\Big)

    ``h`` is in metres and always finite (a ray that misses counts as ``+1e9``). ``h >= 0`` means
    that the swept footprint and the horizon disk lie in the known free space wherever the
    LiDAR sees. With ``v = 0`` every checkpoint is the origin: ``h >= 0`` exactly when the scan
    is clear by ``r_safe`` over the field of view.

Blind cone
    The parts of the disks in the blind cone cannot be observed, and the paper's "every part of
    the sector inside the field of view" would reject every slow action (its disks contain the
    robot, hence all directions). Only the executed first step matters there (every later one
    is screened again, on a scan that sees where the robot turned): its footprint
    ``(c_1, r_robot)`` may reach into the cone no farther than the current footprint plus the
    rear swing of a forward step, ``r_robot (1 / cos(|w| dt / 2) - 1)`` (1.1 mm at 2.84 rad/s
    and 0.1 s). This rejects backward motion and, for LiDARs narrower than 180 degrees, forward
    motion whose front sweeps into unseen space. For a LiDAR that covers the front half-plane,
    a robot that cannot reverse and ``|w| dt / 2 <= pi / 3`` the condition always holds and is
    skipped. A violation enters ``h`` as its (negative) depth; a satisfied condition does not
    enter (its slack is no clearance). A numerical slack of ``1e-9`` m on ``r_robot`` keeps
    ``v = 0`` from being rejected by rounding.

Screening, eq. (9)
    :func:`screen`. The nominal action is first saturated to the actuator box; if its ``h >= 0``
    it is returned unchanged (bitwise, when it was inside the box). Otherwise the candidates are
    ``v in {f v_t : f in v_factors}`` (default ``{v_t, 0.8 v_t}``) times the beam-aligned set
    ``Omega_align``: on an arc the chord over the horizon points along ``w Delta T / 2``, so
    ``w = 2 phi / Delta T`` aligns the predicted displacement with beam ``phi`` (clipped to
    ``[w_min, w_max]``, duplicates dropped). The feasible candidate nearest to ``u_t`` in
    normalised units (``dv / (v_max - v_min)``, ``dw / (w_max - w_min)``) wins. For a fixed v that
    is the search expanding outward from the beam nearest the nominal direction
    ``w_t Delta T / 2``; exact ties go to the earlier v factor, then to the beam on the right.

    Fallback: when no candidate is feasible the robot stops and turns in place,
    ``u* = (clip(0, v_min, v_max), w_fb)``. A disk robot turning in place keeps its footprint,
    so it cannot run into a static obstacle whatever the scan says. ``w_fb`` turns toward the
    beam with the most free space (``fallback_turn="open"``, the default: two robots stopped
    face to face then turn away from each other instead of waiting forever for the other to
    move), or is the policy's own w, saturated (``fallback_turn="nominal"``). The fallback is explicit, not
    chosen through ``h``; its reported ``h`` is computed honestly and is negative when even
    stopping cannot be verified (an obstacle already inside ``r_safe``).

Guarantee and its limits: the executed step keeps the footprint off every static obstacle that
respects the wedge model and off every other screened robot moving no faster than
``obstacle_speed``; beyond that the screen is as good as the scan. Only the first step of each
verified plan is executed; the screen runs again on the next scan.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from gbsrl_sb3.safety import cblf_jit


class CBLFWiringWarning(UserWarning):
    """The screen's view of the scan may be wrong: the env reported a collision after an action
    the screen had verified (the scan may not be in the order of ``CBLFConfig.beam_angles``), or
    the LiDAR is off-centre or noisy."""


_TOL, _MISS = cblf_jit.TOL, cblf_jit.MISS  # one definition for the numpy reference and the compiled loop
_TWO_PI = 2.0 * np.pi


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


@dataclass(frozen=True)
class CBLFConfig:
    """Settings of the CBLF screen (paper sec. IV-B). See the module docstring for the geometry.

    **Beam convention.** Range ``i`` of every scan given to the screen is read along
    ``angles[i]``: radians in the robot frame, 0 straight ahead, counter-clockwise positive
    (+pi/2 = the robot's left, -pi/2 = its right). The angles come from one of:

    * ``beam_angles``: the angles of *your* LiDAR, in the order of its scan. Any order (beam 0
      ahead and then counter-clockwise, clockwise, ...), wrapped into (-pi, pi], in [0, 2 pi) or
      not wrapped at all; only the direction of each beam counts. Give them whenever your
      scan is not laid out as below. For a 360-degree LiDAR pass ``fov=2 * pi`` (it is also
      the default when the beams are evenly spaced round the whole turn).
    * ``n_beams`` and ``fov`` (the default layout, ir-sim's and ``envs.coop_nav``'s):
      ``linspace(-fov/2, +fov/2, n_beams)``, from the robot's right to its left, beam 0 at
      ``-fov/2``. For ``fov = 2 pi``: ``-pi + 2 pi k / n_beams``, beam 0 straight behind and
      counter-clockwise from there, with no beam at +pi (it would repeat -pi).

    A scan in another order than the angles makes the screen look the wrong way: it lets the
    robot drive into what it takes for open space. Check the wiring once with
    :meth:`check_wiring`; the wrappers also warn (once) when the env reports a collision after
    an action the screen had verified.

    Field of view and blind cone: below 2 pi the directions the beams do not cover are the
    *blind cone*: the narrowest gap between neighbouring beams that is at least ``2 pi - fov``
    wide (the widest gap when ``fov`` is not given). For the default layout, and any angles
    that increase over their span, that is the gap from the last beam round to the first. The
    screen's decisions depend on the beams' directions and ``fov`` only, not on their order or
    how they are written (up to rounding in the last bits when an angle is rewritten by 2 pi).
    """

    r_safe: float = 0.2
    """Radius of the safety disk C(s_{t+n}, r_safe) of eq. (8) around the predicted centre, metres; >= robot_radius."""
    robot_radius: float = 0.105
    """Radius of the robot's disk footprint in metres (Turtlebot3 Burger: 0.105)."""
    horizon_steps: int = 10
    """Number n of env steps in the prediction horizon Delta T = n dt of eq. (7)."""
    dt: float = 0.1
    """Env time step in seconds (one checkpoint per step)."""
    n_beams: int | None = None
    """Number of LiDAR beams (default 36); with ``beam_angles`` it must match their count or be None."""
    fov: float | None = None
    """Field of view in radians, up to 2 pi (default pi). With ``beam_angles`` it defaults to their
    span (2 pi when they are evenly spaced round the whole turn); 2 pi makes the scan a closed
    ring (a 360-degree LiDAR: no blind cone)."""
    beam_angles: tuple[float, ...] | None = None
    """Angle of every beam of the scan, in the scan's order: ``beam_angles[i]`` is the direction of
    range ``i``, radians, 0 straight ahead, counter-clockwise positive. Any order and any
    wrapping (see the class docstring); two beams may not have the same angle. None: the
    default layout from ``n_beams`` and ``fov``. After construction it always holds the angles
    in use (the default layout's too)."""
    r_max: float = 3.5
    """Maximum LiDAR range R_max in metres; a beam that hits nothing reads r_max."""
    v_min: float = 0.0
    """Lowest linear velocity in m/s."""
    v_max: float = 0.22
    """Highest linear velocity in m/s."""
    w_min: float = -2.84
    """Lowest angular velocity in rad/s."""
    w_max: float = 2.84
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
    _beams: _Beams = field(init=False, repr=False, compare=False)
    _kernel_args: tuple = field(init=False, repr=False, compare=False)  # the compiled screen's view of _beams

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen dataclass: normalise fields in place
        for name in ("r_safe", "robot_radius", "dt", "r_max", "v_min", "v_max", "w_min", "w_max", "epsilon", "obstacle_speed"):
            set_(self, name, _real(name, getattr(self, name)))
        if self.robot_radius <= 0:
            _fail("robot_radius", f"must be > 0, got {self.robot_radius}")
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
        if not self.v_min < self.v_max:
            _fail("v_min", f"need v_min < v_max, got v_min={self.v_min}, v_max={self.v_max}")
        if not self.w_min < self.w_max:
            _fail("w_min", f"need w_min < w_max, got w_min={self.w_min}, w_max={self.w_max}")
        if self.epsilon <= 0:
            _fail("epsilon", f"must be > 0, got {self.epsilon}")
        if self.fallback_turn not in ("open", "nominal"):
            _fail("fallback_turn", f"must be 'open' or 'nominal', got {self.fallback_turn!r}")
        if self.obstacle_speed < 0:
            _fail("obstacle_speed", f"must be >= 0 m/s, got {self.obstacle_speed}")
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

    def _set_beams(self) -> None:
        set_ = object.__setattr__
        if self.beam_angles is None:
            n = 36 if self.n_beams is None else self.n_beams
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
                _fail("n_beams", f"must be an integer >= 1, got {n!r}")
            fov = np.pi if self.fov is None else _real("fov", self.fov)
            if not 0 < fov <= _TWO_PI + 1e-9:
                _fail("fov", f"must be in (0, 2 pi] radians, got {fov}")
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
        beams = _Beams(phi, perm, phi_turn, np.cos(gaps / 2), wraps, uv, uv[:, [0, -1]], tau, bump, phi - phi[0], vacuous,
                       f_cand, w_cand)
        set_(self, "_beams", beams)
        set_(self, "_kernel_args", cblf_jit.kernel_args(self))

    @classmethod
    def from_specs(cls, robot: Any, lidar: Any, dt: float, **overrides: Any) -> CBLFConfig:
        """Build the config from the env's specs.

        :param robot: an :class:`envs.spec.RobotSpec` (radius and actuator limits)
        :param lidar: an :class:`envs.spec.LidarSpec` (beams, field of view, R_max); its ``angles``,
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
        ``angles[i]`` (radians, 0 straight ahead, counter-clockwise positive); a copy of ``beam_angles``."""
        return np.array(self.beam_angles, dtype=np.float64)

    def check_wiring(self, scan: Any, bearing: float, tolerance: float | None = None) -> float:
        """Check that a scan is read along the right angles: put an obstacle (a wall, a box, a
        post) nearer the robot than anything else, at a known ``bearing``, take one scan from
        your env, and pass it here. The beams this config points nearest the obstacle must read
        the shortest range. Do it at two bearings that are not opposite, e.g. ahead (0) and to
        the left (pi / 2): a mirrored scan (clockwise for counter-clockwise) passes at 0 and pi.

        :param scan: ``[n_beams]`` ranges in metres, in the env's order (as ``scan_fn`` returns them)
        :param bearing: direction of the obstacle's nearest point, radians in the robot frame
            (0 straight ahead, counter-clockwise positive)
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
            f"fallback_turn={self.fallback_turn!r})"
        )


# --- eq. (7) ------------------------------------------------------------------------------
def predict_arc(x: Any, y: Any, theta: Any, v: Any, w: Any, horizon: Any, epsilon: float = 0.01) -> tuple:
    r"""Pose after ``horizon`` seconds of constant (v, w), eq. (7).

    For ``|w| >= epsilon`` the arc
    :math:`x' = x + \frac{v}{w}(\sin(\theta + w \Delta T) - \sin\theta)`,
    :math:`y' = y - \frac{v}{w}(\cos(\theta + w \Delta T) - \cos\theta)`,
    :math:`\theta' = \theta + w \Delta T`; otherwise the straight line
    :math:`(x + v \Delta T \cos\theta,\ y + v \Delta T \sin\theta,\ \theta)` (the paper keeps theta
    in this branch). The arc is evaluated in its chord form ``L = v dT sinc(w dT / 2)`` along
    ``theta + w dT / 2``, which equals eq. (7) without its cancellation for small w.

    :param x: positions ``[...]`` (all arguments broadcast together)
    :param y: positions ``[...]``
    :param theta: headings ``[...]``, radians
    :param v: linear velocities ``[...]``
    :param w: angular velocities ``[...]``
    :param horizon: Delta T in seconds ``[...]`` (scalar or array)
    :param epsilon: threshold of the straight-line branch
    :return: ``(x', y', theta')``, each of the broadcast shape
    """
    theta = np.asarray(theta, dtype=np.float64)
    chord, half = _arc(np.asarray(v, dtype=np.float64), np.asarray(w, dtype=np.float64), horizon, epsilon)
    chord = chord * np.exp(1j * theta)  # [...] in the world frame
    return x + chord.real, y + chord.imag, theta + 2.0 * half


def _arc(v: np.ndarray, w: np.ndarray, tau: Any, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
    """Displacement after ``tau`` seconds from heading 0, eq. (7), as complex ``x + i y``, and half
    the heading change: the chord ``v tau sinc(w tau / 2)`` along ``w tau / 2`` (0 when |w| < epsilon).

    :return: ``(chord, half)``, each of the broadcast shape of v, w and tau
    """
    half = np.where(np.abs(w) >= epsilon, 0.5 * w, 0.0) * tau  # [...] eq. (7) branches
    turn = np.exp(1j * half)  # [...] direction of the chord
    sinc = np.divide(turn.imag, half, out=np.ones_like(half), where=half != 0.0)  # [...] sin(half) / half
    return turn * (sinc * (v * tau)), half


# --- eq. (8) ------------------------------------------------------------------------------
def _check_scan(ranges: Any, config: CBLFConfig) -> np.ndarray:
    """Ranges as ``[B, n_b]`` float64 in [0, r_max], in the sorted order of the beams; NaN reads
    as 0 (unknown = blocked). The one place where a scan in the user's order enters the screen."""
    r = np.asarray(ranges, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != config.n_beams:
        shape = r.shape if r.ndim else "a scalar"
        raise ValueError(
            f"scan of shape {shape} does not match the config: expected [rows, {config.n_beams}] ranges in metres "
            f"(CBLFConfig.n_beams / beam_angles)"
        )
    perm = config._beams.perm
    if perm is not None:
        r = r[:, perm]  # [B, n_b] counter-clockwise
    return np.fmin(np.fmax(r, 0.0), config.r_max)  # fmax / fmin drop NaN: NaN -> 0


class _Free(NamedTuple):
    """Known free space of a batch of scans (wedge model)."""

    wedge: np.ndarray
    """``[B, W]`` free radius m_j of every wedge."""
    beam: np.ndarray
    """``[B, n_b]`` the smaller free radius of the (one or two) wedges beside every beam."""


def _free_space(r: np.ndarray, config: CBLFConfig) -> _Free:
    """Free radii of the wedges of scans ``r`` ``[B, n_b]`` (module docstring, wedge model)."""
    b = config._beams
    if r.shape[1] == 1:
        near = r  # [B, 1]
    else:
        near = np.minimum(r[:, :-1], r[:, 1:])  # [B, n_b - 1]
        if b.wraps:
            near = np.concatenate([near, np.minimum(r[:, -1:], r[:, :1])], axis=1)  # [B, n_b]
    m = np.maximum(near * b.cos_half_gap, config.robot_radius + _TOL)  # [B, W]
    if r.shape[1] == 1:
        return _Free(m, m)
    left = np.concatenate([m[:, -1:] if b.wraps else m[:, :1], m[:, : r.shape[1] - 1]], axis=1)  # [B, n_b] wedge on the right
    right = m[:, : r.shape[1]] if b.wraps else np.concatenate([m, m[:, -1:]], axis=1)  # [B, n_b] wedge on the left
    return _Free(m, np.minimum(left, right))


def _take(free: _Free, rows: np.ndarray) -> _Free:
    """The rows ``rows`` of a batch of free spaces."""
    return _Free(free.wedge[rows], free.beam[rows])


def _far_extent(cu: np.ndarray, rho2_minus_d2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Far root t of the ray-circle intersection and where the ray misses the disk (or meets it
    only behind the robot). Works in place on ``cu`` (a fresh array).

    :param cu: ``[..., k]`` projection c.u of the centre on the rays
    :param rho2_minus_d2: ``[..., 1]`` rho^2 - |c|^2
    :return: ``(t, miss)``, each ``[..., k]``
    """
    disc = cu * cu  # [..., k]
    disc += rho2_minus_d2
    miss = disc < 0.0  # [..., k]
    np.maximum(disc, 0.0, out=disc)
    np.sqrt(disc, out=disc)
    disc += cu  # [..., k] t, the far root
    miss |= disc < 0.0
    return disc, miss


def _bearing(c: np.ndarray, b: _Beams) -> np.ndarray:
    """Bearings of points ``c`` (complex) counter-clockwise from the first beam, in [0, 2 pi)."""
    alpha = np.angle(c)
    alpha -= b.phi[0]
    return np.mod(alpha, _TWO_PI, out=alpha)


def _h_disks(free: _Free, row: np.ndarray, c: np.ndarray, rho: np.ndarray, config: CBLFConfig) -> np.ndarray:
    """Eq. (8) for disks (c, rho) over the field of view, each against the scan of its row.

    :param free: free space of B scans
    :param row: ``[D]`` scan (row of ``free``) of every disk
    :param c: ``[D]`` complex disk centres ``x + i y`` in the robot frame (contiguous)
    :param rho: ``[D]`` disk radii
    :return: ``[D]`` h in metres
    """
    b = config._beams
    d = np.abs(c)  # [D]
    far = d + rho  # [D] farthest point of the disk from the robot
    cu = c.view(np.float64).reshape(-1, 2) @ b.uv  # [D, n_b] c.u of every beam
    t, miss = _far_extent(cu, (rho * rho - d * d)[:, None])  # [D, n_b] d_outer along every beam
    # min over wedges of m_j - max(t_j, t_j+1) = min over beams of (smaller m beside the beam) - t
    val = np.subtract(free.beam[row], t, out=t)  # [D, n_b]
    np.copyto(val, -_MISS, where=miss)
    h = val.min(axis=-1)  # [D]
    # the wedge holding the bearing alpha of c holds the disk's farthest point, |c| + rho
    j = np.searchsorted(b.phi_rel, _bearing(c, b), side="right") - 1  # [D] in [0, n_b - 1]
    term = free.wedge[row, np.minimum(j, free.wedge.shape[1] - 1)]  # [D] m_j* (<= R_max)
    if not b.wraps:
        np.copyto(term, config.r_max, where=j == b.phi.size - 1)  # alpha in the blind cone: no wedge holds it
    term -= far  # [D] also eq. (8)'s first term, R_max - (|c| + rho), since every m <= R_max
    return np.minimum(h, term, out=h)


def _blind_cone(c: np.ndarray, w: np.ndarray, config: CBLFConfig) -> np.ndarray:
    """Blind-cone condition for footprints after one step: the footprint (c, r_robot) may reach
    into the blind cone no farther than the current footprint plus the rear swing of the step.

    :param c: ``[B, M]`` complex footprint centres after one step, robot frame
    :param w: ``[B, M]`` angular velocities of the step
    :return: ``[B, M]`` the (negative) violation in metres, ``1e9`` where the condition holds
    """
    b, rr = config._beams, config.robot_radius
    d = np.abs(c)  # [B, M]
    cu = np.stack((c.real, c.imag), axis=-1) @ b.uv_edge  # [B, M, 2] c.u of the first and last beams
    t, miss = _far_extent(cu, (rr * rr - d * d)[..., None])  # [B, M, 2]
    np.copyto(t, _MISS, where=miss)
    d_cone = t.max(axis=-1)  # [B, M] far extent of the footprint beyond the edge beams
    np.copyto(d_cone, d + rr, where=_bearing(c, b) > b.phi_rel[-1])  # centre in the cone
    half_turn = np.minimum(np.abs(w) * (0.5 * config.dt), np.pi / 3)  # [B, M]
    slack = rr * (1.0 / np.cos(half_turn))  # [B, M] r_robot + the largest rear swing of a forward step
    slack += _TOL
    slack -= d_cone  # no clearance (0 for v = 0): it enters h only when violated
    np.copyto(slack, -_MISS, where=slack >= 0.0)
    return slack


def _checkpoints(v: np.ndarray, w: np.ndarray, config: CBLFConfig, horizon_only: bool) -> tuple[np.ndarray, np.ndarray]:
    """Checkpoint disks of actions: centres after k dt (eq. 7, from the robot's frame), radii rho_k.

    :param v: ``[B, M]`` linear velocities
    :param w: ``[B, M]`` angular velocities
    :param horizon_only: only k = n, else k = 1 .. n
    :return: ``(c, rho)``, each ``[B, M, K]``: complex centres ``x + i y`` and radii
    """
    b = config._beams
    tau, bump = (b.tau[-1:], b.bump[-1:]) if horizon_only else (b.tau, b.bump)  # [K]
    c, _ = _arc(v[..., None], w[..., None], tau, config.epsilon)  # [B, M, K]
    rho = (config.robot_radius + np.abs(v) * config.dt)[..., None] + bump  # [B, M, K] sweep radius
    np.maximum(rho[..., -1], config.r_safe, out=rho[..., -1])  # horizon disk C(s_{t+n}, r_safe)
    return c, rho


def _h_actions(free: _Free, v: np.ndarray, w: np.ndarray, config: CBLFConfig, horizon_only: bool = False) -> np.ndarray:
    """h of actions ``[B, M]`` against the free space of their rows: min over the checkpoints
    (only the horizon disk if ``horizon_only``), with the blind-cone condition at the first.

    A checkpoint disk inside the horizon disk is skipped: h is monotone under inclusion (each
    wedge's farthest point of a sub-disk is no farther), so it cannot lower the minimum.
    """
    bsz, n_act = v.shape
    c, rho = _checkpoints(v, w, config, horizon_only)  # [B, M, K]
    if c.shape[-1] == 1:
        row = np.repeat(np.arange(bsz), n_act)  # [B M]
        h = _h_disks(free, row, c.ravel(), rho.ravel(), config).reshape(bsz, n_act)  # [B, M]
    else:
        keep = np.abs(c - c[..., -1:]) + rho > rho[..., -1:]  # [B, M, K] not inside the horizon disk
        keep[..., -1] = True
        row = np.broadcast_to(np.arange(bsz)[:, None, None], keep.shape)[keep]  # [D]
        h = _h_disks(free, row, c[keep], rho[keep], config)  # [D], action by action
        starts = np.concatenate(([0], np.cumsum(keep.sum(axis=-1).ravel())[:-1]))  # [B M] first disk of each action
        h = np.minimum.reduceat(h, starts).reshape(bsz, n_act)  # [B, M]
    if (c.shape[-1] > 1 or config.horizon_steps == 1) and not config._beams.cone_vacuous:
        np.minimum(h, _blind_cone(c[..., 0], w, config), out=h)
    return h


def _as_rows(ranges: Any, v: Any, w: Any, config: CBLFConfig) -> tuple:
    """Scan ``[B, n_b]`` and actions ``[B, ...]``; a single scan ``[n_b]`` with actions ``[...]``."""
    r = np.asarray(ranges, dtype=np.float64)
    single = r.ndim == 1
    if single:
        r = r[None]
    v = np.asarray(v, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    if single:
        v, w = v[None], w[None]
    if v.shape != w.shape or v.ndim < 1 or v.shape[0] != r.shape[0]:
        raise ValueError(
            f"actions v {v.shape} and w {w.shape} must have the same shape, starting with the scan's rows "
            f"({r.shape[0]}); the scan has shape {r.shape}"
        )
    return _check_scan(r, config), v, w, single


def safety_value(ranges: Any, v: Any, w: Any, config: CBLFConfig) -> np.ndarray:
    """The CBLF safety value h of eq. (8), over the whole horizon (see the module docstring).

    :param ranges: ``[B, n_beams]`` LiDAR ranges in metres (one scan ``[n_beams]`` is accepted)
    :param v: ``[B]`` or ``[B, M]`` linear velocities (M actions per row), not saturated here
    :param w: same shape as v, angular velocities
    :param config: the screen's settings
    :return: h in metres, same shape as v; the action is verified safe iff h >= 0
    """
    r, v, w, single = _as_rows(ranges, v, w, config)
    shape = v.shape
    h = _h_actions(_free_space(r, config), v.reshape(shape[0], -1), w.reshape(shape[0], -1), config).reshape(shape)
    return h[0] if single else h


# --- eq. (9) ------------------------------------------------------------------------------
def candidates(v: Any, config: CBLFConfig) -> tuple[np.ndarray, np.ndarray]:
    """The candidate set U_cand of eq. (9) for saturated nominal actions (Omega_align does not
    depend on the nominal w; only the order of the search does).

    :param v: ``[B]`` nominal linear velocities (inside the limits)
    :param config: the screen's settings
    :return: ``(v_c, w_c)``, each ``[B, F * A]``: factor-major, w ascending (beams right to left)
    """
    b = config._beams
    v_c = np.clip(np.asarray(v, dtype=np.float64)[:, None] * b.f_cand, config.v_min, config.v_max)  # [B, F A]
    return v_c, np.broadcast_to(b.w_cand, v_c.shape)


def _h_staged(free: _Free, v: np.ndarray, w: np.ndarray, v_fb: np.ndarray, w_fb: np.ndarray, config: CBLFConfig,
              chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """h of candidates ``[P, C]`` (columns nearest first), exact up to each row's nearest feasible
    one and negative elsewhere, and h of the fallback actions ``[P]``.

    The horizon disk alone (a necessary condition) screens all candidates; the other
    checkpoints are checked for the nearest survivors of each row, ``chunk`` of them (with the
    fallback, in the same call), then 4 times as many, ..., until the row has a feasible
    candidate (almost always its first survivor).
    """
    h = _h_actions(free, v, w, config, horizon_only=True)  # [P, C]
    surv = h >= 0.0  # [P, C]
    order = np.argsort(~surv, axis=1, kind="stable")  # [P, C] survivors first, nearest first
    n_surv = surv.sum(axis=1)  # [P]
    out = np.full_like(h, -1.0)  # [P, C] -1: infeasible or not verified
    live, lo = np.arange(h.shape[0]), 0  # [L] rows still searching
    h_fb = None
    while live.size:
        cols = order[live, lo : lo + chunk]  # [L, k]
        r_ = live[:, None]
        vk, wk = v[r_, cols], w[r_, cols]  # [L, k]
        if h_fb is None:  # first round: every row, and the fallback
            vk, wk = np.concatenate([vk, v_fb[:, None]], axis=1), np.concatenate([wk, w_fb[:, None]], axis=1)
        hk = _h_actions(_take(free, live), vk, wk, config)  # [L, k (+ 1)]
        if h_fb is None:
            h_fb, hk = hk[:, -1], hk[:, :-1]
        hk[lo + np.arange(cols.shape[1]) >= n_surv[live, None]] = -1.0  # past the row's last survivor
        out[r_, cols] = hk
        lo, chunk = lo + chunk, 4 * chunk
        live = live[(hk < 0.0).all(axis=1) & (n_surv[live] > lo)]
    return out, h_fb


def _fallback_turn(free: _Free, w: np.ndarray, config: CBLFConfig) -> np.ndarray:
    """w of the fallback stop: toward the beam beside the most free space (``"open"``), or the
    saturated nominal w (``"nominal"``).

    :param free: free space of the rows
    :param w: ``[R]`` saturated nominal angular velocities
    :param config: the screen's settings
    :return: ``[R]`` angular velocities inside the limits
    """
    if config.fallback_turn == "nominal":
        return w
    phi = config._beams.phi_turn[np.argmax(free.beam, axis=1)]  # [R] most open beam (free space is in sorted order)
    return np.clip(2.0 * phi / config.horizon, config.w_min, config.w_max)


def screen(ranges: Any, v: Any, w: Any, config: CBLFConfig, chunk: int = 2) -> tuple:
    """Screen nominal actions, eq. (9): keep the safe ones, replace the others by the nearest
    feasible candidate, else by the fallback (stop, turn toward open space or as asked).

    The search runs in order of distance. With numba it is one compiled loop over rows
    (:mod:`gbsrl_sb3.safety.cblf_jit`): each candidate's horizon disk (a necessary condition),
    then its other checkpoints, until the first feasible one. Without numba, batched numpy: the
    horizon disk for every candidate in one call, then the other checkpoints for each row's
    ``chunk`` nearest survivors, then 4 times as many, ..., until the row has a feasible one
    (numpy calls cost more than the arithmetic there, so few and large). Both give the exact
    argmin of eq. (9), and agree to float64 rounding (``tests/test_cblf.py``).

    :param ranges: ``[B, n_beams]`` LiDAR ranges in metres (one scan ``[n_beams]`` is accepted)
    :param v: ``[B]`` nominal linear velocities
    :param w: ``[B]`` nominal angular velocities
    :param config: the screen's settings
    :param chunk: horizon-feasible candidates per row checked in full in the first round
    :return: ``(v*, w*, intervened, h)``, each ``[B]``: the executed action (inside the limits),
        whether the nominal action failed the check (the screen then chose), and h of the executed one

    A NaN in a nominal action fails the check: that row is screened as if its nominal action
    were the stop ``(clip(0, v_min, v_max), 0)`` and is reported as intervened, so a NaN never
    reaches the env. Infinite values are saturated to the limits like any other.
    """
    r, v, w, single = _as_rows(ranges, v, w, config)
    if v.ndim != 1:
        raise ValueError(f"screen takes one action per row, got v of shape {v.shape}")
    if cblf_jit.AVAILABLE:  # the same search as one compiled loop over rows
        v_out, w_out, intervened, h_out = cblf_jit.screen_rows(r, v, w, config)
    else:
        v_out, w_out, intervened, h_out = _screen_batched(r, v, w, config, chunk)
    if single:
        return v_out[0], w_out[0], intervened[0], h_out[0]
    return v_out, w_out, intervened, h_out


def _screen_batched(r: np.ndarray, v: np.ndarray, w: np.ndarray, config: CBLFConfig, chunk: int) -> tuple:
    """:func:`screen` in batched numpy calls: the reference, and what runs without numba."""
    v0 = np.clip(v, config.v_min, config.v_max)  # [B] actuator saturation (+-inf clip to the limits)
    w0 = np.clip(w, config.w_min, config.w_max)  # [B]
    bad = np.isnan(v0) | np.isnan(w0)  # [B] a NaN command is never executed
    if bad.any():
        v0 = np.where(bad, np.clip(0.0, config.v_min, config.v_max), v0)  # screened from a stop
        w0 = np.where(bad, 0.0, w0)
    free = _free_space(r, config)
    h = _h_actions(free, v0[:, None], w0[:, None], config)[:, 0]  # [B]
    unsafe = h < 0.0  # [B]
    intervened = unsafe | bad  # [B]
    v_out, w_out, h_out = v0.copy(), w0.copy(), h.copy()
    rows = np.flatnonzero(unsafe)  # [R]
    if rows.size:
        fr = _take(free, rows)
        v_c, w_c = candidates(v0[rows], config)  # [R, C]
        dist = ((v_c - v0[rows, None]) / (config.v_max - config.v_min)) ** 2
        dist += ((w_c - w0[rows, None]) / (config.w_max - config.w_min)) ** 2  # [R, C]
        order = np.argsort(dist, axis=1, kind="stable")  # [R, C] nearest first, ties in candidate order
        v_c = np.take_along_axis(v_c, order, axis=1)  # [R, C] sorted
        w_c = np.take_along_axis(w_c, order, axis=1)
        v_fb = np.full(rows.size, np.clip(0.0, config.v_min, config.v_max))  # [R] fallback: stop and turn
        w_fb = _fallback_turn(fr, w0[rows], config)  # [R]
        h_c, h_fb = _h_staged(fr, v_c, w_c, v_fb, w_fb, config, chunk)  # [R, C] exact up to the nearest feasible
        ok = h_c >= 0.0  # [R, C]
        hit = ok.any(axis=1)  # [R]
        first = np.argmax(ok, axis=1)  # [R] nearest feasible
        sel, fb = rows[hit], rows[~hit]
        v_out[sel] = v_c[hit, first[hit]]
        w_out[sel] = w_c[hit, first[hit]]
        h_out[sel] = h_c[hit, first[hit]]
        v_out[fb] = v_fb[~hit]
        w_out[fb] = w_fb[~hit]
        h_out[fb] = h_fb[~hit]
    return v_out, w_out, intervened, h_out


__all__ = ["CBLFConfig", "CBLFWiringWarning", "candidates", "predict_arc", "safety_value", "screen"]
