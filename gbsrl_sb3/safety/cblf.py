r"""LiDAR-based CBLF safety screen (paper sec. IV-B, eq. 7-9): pure functions of numpy arrays.

The maths below is written in batched numpy: the reference that the compiled loop of
:mod:`gbsrl_sb3.safety.cblf_jit`, which :func:`screen` runs, is tested against. The settings are a
:class:`~gbsrl_sb3.safety.config.CBLFConfig`.

The screen maps the policy's nominal action :math:`u_t = (v_t, \omega_t)` to a verified
action :math:`u_t^*`. Everything works in the robot's current frame: the robot (and the
LiDAR) at the origin, heading +x, +y to its left.

Beams
    The beam convention is in ``docs/screen.md``. Below, ``phi_j`` are the beam angles sorted
    counter-clockwise and ``d_j`` their ranges (:func:`_check_scan` reads every scan so).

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
    (``obstacle_speed``) keeps two screened robots from stepping into the same gap. With
    ``keep_r_safe``, a moving action's first disk is at least ``r_safe + v_obs dt``
    (``rho_1 <- max(rho_1, r_safe + v_obs dt)`` for ``v != 0``): then the stop at the next step is
    verified again (``docs/screen.md``, "When the stop cannot be verified"). The horizon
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

    With the liveness layer (``liveness="escape"``, :mod:`gbsrl_sb3.safety.liveness`), a row that
    holds an escape is given its fallback's turn (``screen``'s ``turn``) and, when no candidate is
    feasible, first tries the escape candidates (:func:`escape_candidates`: the speeds
    ``escape_speeds`` x v_max along Omega_align), nearest first, before the fallback; with
    ``stop_last`` (default) every row tries them: a robot is stopped only when nothing moves it.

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
verified plan is executed; the screen runs again on the next scan. A fallback stop whose own h is
negative (an *unverified* step, ``info["cblf_unverified"]`` of the wrappers) is executed all the
same: it keeps what its non-negative terms verify. A stop needs ``r_safe`` all round its centre,
which a neighbour passing it with a verified step may enter; ``docs/screen.md`` ("When the stop
cannot be verified") measures it and says what the certificate then assumes.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from gbsrl_sb3.safety import cblf_jit
from gbsrl_sb3.safety.config import CBLFConfig, CBLFWiringWarning, _Beams

_TOL, _MISS = cblf_jit.TOL, cblf_jit.MISS  # one definition for the numpy reference and the compiled loop
_TWO_PI = 2.0 * np.pi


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


def _checkpoints(v: np.ndarray, w: np.ndarray, config: CBLFConfig) -> tuple[np.ndarray, np.ndarray]:
    """Checkpoint disks of actions: centres after k dt, k = 1 .. n (eq. 7, from the robot's
    frame), radii rho_k.

    :param v: ``[B, M]`` linear velocities
    :param w: ``[B, M]`` angular velocities
    :return: ``(c, rho)``, each ``[B, M, n]``: complex centres ``x + i y`` and radii
    """
    b = config._beams
    c, _ = _arc(v[..., None], w[..., None], b.tau, config.epsilon)  # [B, M, n]
    rho = (config.robot_radius + np.abs(v) * config.dt)[..., None] + b.bump  # [B, M, n] sweep radius
    if config.keep_r_safe:  # a moving robot keeps r_safe and a neighbour's one-step reach round its next centre
        np.copyto(rho[..., 0], np.maximum(rho[..., 0], config.r_safe + b.bump[0]), where=v != 0.0)
    np.maximum(rho[..., -1], config.r_safe, out=rho[..., -1])  # horizon disk C(s_{t+n}, r_safe)
    return c, rho


def _h_actions(free: _Free, v: np.ndarray, w: np.ndarray, config: CBLFConfig) -> np.ndarray:
    """h of actions ``[B, M]`` against the free space of their rows: min over the checkpoints,
    with the blind-cone condition at the first.

    A checkpoint disk inside the horizon disk is skipped: h is monotone under inclusion (each
    wedge's farthest point of a sub-disk is no farther), so it cannot lower the minimum.
    """
    bsz, n_act = v.shape
    c, rho = _checkpoints(v, w, config)  # [B, M, n]
    keep = np.abs(c - c[..., -1:]) + rho > rho[..., -1:]  # [B, M, n] not inside the horizon disk
    keep[..., -1] = True
    row = np.broadcast_to(np.arange(bsz)[:, None, None], keep.shape)[keep]  # [D]
    h = _h_disks(free, row, c[keep], rho[keep], config)  # [D], action by action
    starts = np.concatenate(([0], np.cumsum(keep.sum(axis=-1).ravel())[:-1]))  # [B M] first disk of each action
    h = np.minimum.reduceat(h, starts).reshape(bsz, n_act)  # [B, M]
    if not config._beams.cone_vacuous:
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


def escape_candidates(rows: int, config: CBLFConfig) -> tuple[np.ndarray, np.ndarray]:
    """The escape candidates of ``liveness="escape"``: every speed of ``escape_speeds`` (fractions
    of v_max, not of the nominal v) along every beam of Omega_align. :func:`screen` tries them for
    a row that holds an escape (with ``stop_last``, for every row), nearest to the nominal action
    first, where no candidate of eq. (9) is feasible, before the fallback stops the robot.

    :param rows: the number of rows
    :param config: the screen's settings
    :return: ``(v_e, w_e)``, each ``[rows, E * A]`` (E = 0 without liveness): speed-major, w ascending
    """
    b = config._beams
    return np.broadcast_to(b.v_escape, (rows, b.v_escape.size)), np.broadcast_to(b.w_escape, (rows, b.w_escape.size))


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


def screen(ranges: Any, v: Any, w: Any, config: CBLFConfig, turn: Any = None) -> tuple:
    """Screen nominal actions, eq. (9): keep the safe ones, replace the others by the nearest
    feasible candidate, else by the fallback (stop, turn toward open space or as asked). A row
    given its fallback's ``turn`` holds an escape of the liveness layer (``liveness="escape"``):
    before its fallback it tries the nearest feasible escape candidate (:func:`escape_candidates`);
    with ``stop_last`` (the default of that mode) every row does.

    The search runs as one compiled loop over rows (:mod:`gbsrl_sb3.safety.cblf_jit`): the
    candidates nearest first, each against its horizon disk (a necessary condition) before its
    other checkpoints, until the first feasible one. Where numba does not import,
    :func:`_screen_reference` runs instead. Both give the exact argmin of eq. (9), and agree to
    float64 rounding (``tests/test_cblf.py``).

    :param ranges: ``[B, n_beams]`` LiDAR ranges in metres (one scan ``[n_beams]`` is accepted)
    :param v: ``[B]`` nominal linear velocities
    :param w: ``[B]`` nominal angular velocities
    :param config: the screen's settings
    :param turn: ``[B]`` (or a scalar) the fallback's angular velocity per row, saturated, instead of
        ``config.fallback_turn``'s, for the rows that hold an escape (they also try the escape
        candidates); NaN or None (default): the config's rule. The liveness layer's persistent turn
        (:mod:`gbsrl_sb3.safety.liveness`); the fallback's h is computed with it
    :return: ``(v*, w*, intervened, h)``, each ``[B]``: the executed action (inside the limits),
        whether the nominal action failed the check (the screen then chose), and h of the executed one

    A NaN in a nominal action fails the check: that row is screened as if its nominal action
    were the stop ``(clip(0, v_min, v_max), 0)`` and is reported as intervened, so a NaN never
    reaches the env. Infinite values are saturated to the limits like any other.
    """
    r, v, w, single = _as_rows(ranges, v, w, config)
    if v.ndim != 1:
        raise ValueError(f"screen takes one action per row, got v of shape {v.shape}")
    turn = cblf_jit._turns(turn, r.shape[0])  # [B] NaN: the config's rule
    run = cblf_jit.screen_rows if cblf_jit.AVAILABLE else _screen_reference
    v_out, w_out, intervened, h_out = run(r, v, w, config, turn)
    if single:
        return v_out[0], w_out[0], intervened[0], h_out[0]
    return v_out, w_out, intervened, h_out


def _screen_reference(r: np.ndarray, v: np.ndarray, w: np.ndarray, config: CBLFConfig,
                      turn: np.ndarray | None = None) -> tuple:
    """:func:`screen` in numpy, on rows read by :func:`_as_rows`: every candidate checked in full,
    the nearest feasible one taken (ties in candidate order), then the same for the escape
    candidates. The reference the compiled loop is tested against, and what runs without numba."""
    turn = cblf_jit._turns(turn, r.shape[0])  # [B]
    v0 = np.clip(v, config.v_min, config.v_max)  # [B] actuator saturation (+-inf clip to the limits)
    w0 = np.clip(w, config.w_min, config.w_max)  # [B]
    bad = np.isnan(v0) | np.isnan(w0)  # [B] a NaN command is never executed
    if bad.any():
        v0 = np.where(bad, np.clip(0.0, config.v_min, config.v_max), v0)  # screened from a stop
        w0 = np.where(bad, 0.0, w0)
    free = _free_space(r, config)
    h = _h_actions(free, v0[:, None], w0[:, None], config)[:, 0]  # [B]
    unsafe = h < 0.0  # [B]
    v_out, w_out, h_out = v0.copy(), w0.copy(), h.copy()
    rows = np.flatnonzero(unsafe)  # [R]
    if rows.size:
        fr = _take(free, rows)
        v_c, w_c = candidates(v0[rows], config)  # [R, C]
        dist = ((v_c - v0[rows, None]) / (config.v_max - config.v_min)) ** 2
        dist += ((w_c - w0[rows, None]) / (config.w_max - config.w_min)) ** 2  # [R, C]
        h_c = _h_actions(fr, v_c, w_c, config)  # [R, C]
        ok = h_c >= 0.0  # [R, C]
        v_e, w_e = escape_candidates(rows.size, config)  # [R, E] (E = 0 without liveness)
        if v_e.shape[1]:  # tried by escaping rows where no candidate is feasible: appended after every candidate
            d_e = ((v_e - v0[rows, None]) / (config.v_max - config.v_min)) ** 2
            d_e += ((w_e - w0[rows, None]) / (config.w_max - config.w_min)) ** 2  # [R, E]
            h_e = _h_actions(fr, v_e, w_e, config)  # [R, E]
            ok_e = h_e >= 0.0
            if not config.stop_last:  # only a row that holds an escape (its turn given) tries them
                ok_e &= ~np.isnan(turn[rows, None])  # [R, E]
            first = ok.any(axis=1, keepdims=True)  # [R, 1] a candidate of eq. (9) wins over every escape candidate
            v_c, w_c, h_c = np.concatenate([v_c, v_e], 1), np.concatenate([w_c, w_e], 1), np.concatenate([h_c, h_e], 1)
            dist = np.concatenate([np.where(first, dist, np.inf), np.where(first, np.inf, d_e)], axis=1)
            ok = np.concatenate([ok, ok_e], axis=1)
        at = np.arange(rows.size), np.argmin(np.where(ok, dist, np.inf), axis=1)  # [R] the nearest feasible, if any
        hit = ok.any(axis=1)  # [R]
        v_fb = np.full(rows.size, np.clip(0.0, config.v_min, config.v_max))  # [R] fallback: stop and turn
        w_fb = np.where(np.isnan(turn[rows]), _fallback_turn(fr, w0[rows], config),
                        np.clip(turn[rows], config.w_min, config.w_max))  # [R] as asked, else the config's rule
        h_fb = _h_actions(fr, v_fb[:, None], w_fb[:, None], config)[:, 0]  # [R]
        v_out[rows] = np.where(hit, v_c[at], v_fb)
        w_out[rows] = np.where(hit, w_c[at], w_fb)
        h_out[rows] = np.where(hit, h_c[at], h_fb)
    return v_out, w_out, unsafe | bad, h_out


def screen_rows(actions: np.ndarray, ranges: Any, config: CBLFConfig, to_unicycle: Any,
                from_unicycle: Any, turn: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Screen a batch of env actions: the rows the screen changed are replaced, the others are
    returned bitwise unchanged.

    :param actions: ``[B, ...]`` the policy's actions in the env's action space
    :param ranges: ``[B, n_beams]`` LiDAR ranges in metres, column ``i`` along ``config.angles[i]``
    :param config: the screen's settings
    :param to_unicycle: env action -> (v, w)
    :param from_unicycle: (v, w) -> env action
    :param turn: ``[B]`` the fallback's turn per row (:func:`gbsrl_sb3.safety.cblf.screen`), None: the config's
    :return: ``(executed actions, intervened [B], h [B])``
    """
    v, w = to_unicycle(actions)  # [B] each
    v_s, w_s, intervened, h = screen(np.asarray(ranges, dtype=np.float64), v, w, config, turn)
    out = actions
    if intervened.any():
        out = actions.copy()
        out[intervened] = np.asarray(from_unicycle(v_s[intervened], w_s[intervened]), dtype=actions.dtype)
    return out, intervened, h


__all__ = ["CBLFConfig", "CBLFWiringWarning", "candidates", "escape_candidates", "predict_arc", "safety_value", "screen",
           "screen_rows"]
