"""The CBLF screen of :mod:`gbsrl_sb3.safety.cblf` as one compiled loop over rows (numba).

:func:`gbsrl_sb3.safety.cblf.screen` runs this loop whenever numba imports. It computes the same
quantities as the numpy reference with the same arithmetic: the wedge model's free space, the
checkpoint disks of eq. (7), h of eq. (8) with the blind-cone condition, and eq. (9)'s search
(the candidates nearest the nominal action first, the horizon disk as a cheap necessary test
before the full check, then the fallback). The numpy code works in large batched calls and
pays for calls and temporaries; the loop pays for arithmetic only, stops each row's search at
its first feasible candidate, and stops a check at its first negative term where only the sign
is used (a failed nominal or candidate check; the executed action's h is always complete).

Equality with the numpy reference is to float64 rounding, not bit for bit: numpy computes the
projections ``c . u`` with BLAS, which may fuse multiply-adds. ``tests/test_cblf.py`` checks
that h agrees to 1e-9 m and that the executed actions are the same wherever no h lies within
1e-9 m of 0.
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - a platform without numba: the numpy screen stands in
    numba = None

AVAILABLE = numba is not None
"""Whether the compiled screen can run (numba imports)."""

TOL = 1e-9
"""Numerical slack in metres added to the footprint where it is the known free radius (also
``cblf._TOL``)."""
MISS = -1e9
"""Far extent of a ray that misses a disk: finite, so that no inf / NaN appears (also ``cblf._MISS``)."""
_TWO_PI = 2.0 * math.pi


def _free_space(r, row, cos_half_gap, wraps, floor, wedge, beam):  # pragma: no cover - runs compiled
    """The wedge model of scan ``r[row]`` (sorted beams): free radius of every wedge into
    ``wedge`` [W], and the smaller one beside every beam into ``beam`` [n_b]."""
    n_b, n_w = r.shape[1], wedge.shape[0]
    if n_b == 1:
        wedge[0] = max(r[row, 0] * cos_half_gap[0], floor)
        beam[0] = wedge[0]
        return
    for j in range(n_b - 1):
        wedge[j] = max(min(r[row, j], r[row, j + 1]) * cos_half_gap[j], floor)
    if wraps:
        wedge[n_b - 1] = max(min(r[row, n_b - 1], r[row, 0]) * cos_half_gap[n_b - 1], floor)
    beam[0] = min(wedge[n_w - 1] if wraps else wedge[0], wedge[0])
    for i in range(1, n_b - 1):
        beam[i] = min(wedge[i - 1], wedge[i])
    beam[n_b - 1] = min(wedge[n_b - 2], wedge[n_b - 1] if wraps else wedge[n_w - 1])


def _far_extent(cu, rho2_minus_d2):  # pragma: no cover - runs compiled
    """Far root of the ray-circle intersection and whether the ray misses (as cblf._far_extent)."""
    disc = cu * cu + rho2_minus_d2
    miss = disc < 0.0
    t = math.sqrt(max(disc, 0.0)) + cu
    return t, miss or t < 0.0


def _bearing(cx, cy, phi0):  # pragma: no cover - runs compiled
    """Bearing of (cx, cy) counter-clockwise from the first beam, in [0, 2 pi): Python's ``%``,
    whose remainder is ``a`` or ``a + 2 pi`` (the same bits) for ``|a| < 2 pi``."""
    a = math.atan2(cy, cx) - phi0
    if 0.0 <= a < _TWO_PI:
        return a
    if -_TWO_PI < a < 0.0:
        return a + _TWO_PI
    return a % _TWO_PI


def _wedge_of(x, phi_rel, inv_gap):  # pragma: no cover - runs compiled
    """``searchsorted(phi_rel, x, side="right") - 1`` for ``x >= 0``: a first guess from the mean
    beam gap (exact for evenly spaced beams), then moved to the last ``phi_rel[j] <= x``."""
    n_b = phi_rel.shape[0]
    guess = x * inv_gap
    j = int(guess) if guess < n_b - 1 else n_b - 1  # compared as a float: no integer overflow
    while j + 1 < n_b and phi_rel[j + 1] <= x:
        j += 1
    while j > 0 and phi_rel[j] > x:
        j -= 1
    return j


def _h_disk(cx, cy, rho, wedge, beam, uv, phi_rel, phi0, wraps, r_max, val, sign_only, inv_gap):  # pragma: no cover
    """Eq. (8) for one disk against one scan's free space (as cblf._h_disks). ``sign_only``: a
    negative value may be returned as soon as one is found (only whether h < 0 is asked)."""
    n_b, n_w = beam.shape[0], wedge.shape[0]
    d = math.hypot(cx, cy)
    far = d + rho
    j = _wedge_of(_bearing(cx, cy, phi0), phi_rel, inv_gap)  # the wedge that holds the centre
    term = wedge[min(j, n_w - 1)]
    if not wraps and j == n_b - 1:
        term = r_max  # the centre in the blind cone: no wedge holds it
    h = term - far
    if sign_only and h < 0.0:
        return h
    rho2_minus_d2 = rho * rho - d * d
    u0, u1 = uv[0], uv[1]
    for i in range(n_b):  # branch-free, so that the loop runs in SIMD lanes
        cu = cx * u0[i] + cy * u1[i]
        disc = cu * cu + rho2_minus_d2
        t = math.sqrt(max(disc, 0.0)) + cu
        val[i] = -MISS if (disc < 0.0) | (t < 0.0) else beam[i] - t
    for i in range(n_b):
        h = min(h, val[i])
    return h


def _blind_cone(cx, cy, w, uv_edge, phi_rel, phi0, rr, dt):  # pragma: no cover - runs compiled
    """The blind-cone condition of the first step's footprint (as cblf._blind_cone)."""
    d = math.hypot(cx, cy)
    d_cone = MISS
    for e in range(2):
        t, miss = _far_extent(cx * uv_edge[0, e] + cy * uv_edge[1, e], rr * rr - d * d)
        d_cone = max(d_cone, MISS if miss else t)
    if _bearing(cx, cy, phi0) > phi_rel[-1]:
        d_cone = d + rr  # centre in the cone
    half_turn = min(abs(w) * (0.5 * dt), math.pi / 3)
    slack = rr * (1.0 / math.cos(half_turn)) + TOL - d_cone
    return -MISS if slack >= 0.0 else slack


def _h_action(v, w, horizon_only, sign_only, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho,
              val):  # pragma: no cover - runs compiled
    """h of one action against one scan's free space (as cblf._h_actions, one row, one action).

    ``horizon_only``: the horizon disk alone. ``sign_only``: stop at the first negative term (the
    value is then some negative number, not h). ``p`` starts with (robot_radius, r_safe, r_max,
    dt, epsilon, phi0, wraps, cone_vacuous, horizon_steps) (:func:`kernel_args`); ``cx``, ``cy``,
    ``rho``, ``val``: work arrays.
    """
    rr, r_safe, r_max, dt, eps, phi0 = p[0], p[1], p[2], p[3], p[4], p[5]
    wraps, vacuous, n_steps = p[6] != 0.0, p[7] != 0.0, int(p[8])
    n = tau.shape[0]
    k0 = n - 1 if horizon_only else 0
    n_k = n - k0
    half_w = 0.5 * w if abs(w) >= eps else 0.0
    for k in range(n_k):  # checkpoint disks, eq. (7): the chord v tau sinc(w tau / 2) along w tau / 2
        tk = tau[k0 + k]
        half = half_w * tk
        s = math.sin(half)
        sinc = s / half if half != 0.0 else 1.0
        length = sinc * (v * tk)
        cx[k], cy[k] = math.cos(half) * length, s * length
        rho[k] = (rr + abs(v) * dt) + bump[k0 + k]
    rho[n_k - 1] = max(rho[n_k - 1], r_safe)  # the horizon disk C(s_{t+n}, r_safe)
    last = n_k - 1
    h = np.inf
    if (n_k > 1 or n_steps == 1) and not vacuous:
        h = _blind_cone(cx[0], cy[0], w, uv_edge, phi_rel, phi0, rr, dt)
    for q in range(n_k):  # the horizon disk first: it fails most often
        k = last - q
        # a checkpoint disk inside the horizon disk cannot lower h
        if sign_only and h < 0.0:
            return h
        if k == last or math.hypot(cx[k] - cx[last], cy[k] - cy[last]) + rho[k] > rho[last]:
            h = min(h, _h_disk(cx[k], cy[k], rho[k], wedge, beam, uv, phi_rel, phi0, wraps, r_max, val, sign_only,
                               p[20]))
    return h


def _screen(r, v_nom, w_nom, p, beams, steps, cands):  # pragma: no cover - runs compiled
    """Every row: saturate the nominal action (a NaN one becomes the stop), keep it if safe, else
    the nearest feasible candidate, else the fallback. The settings come packed in four arrays
    (:func:`kernel_args`: a call's cost grows with its argument count)."""
    v_min, v_max, w_min, w_max, horizon = p[9], p[10], p[11], p[12], p[13]
    fallback_open, n_w = p[14] != 0.0, int(p[15])
    uv_edge = np.empty((2, 2))
    uv_edge[0, 0], uv_edge[1, 0], uv_edge[0, 1], uv_edge[1, 1] = p[16], p[17], p[18], p[19]
    uv, phi_rel, phi_turn, cos_half_gap = beams[0:2], beams[2], beams[3], beams[4, :n_w]
    tau, bump, f_cand, w_cand = steps[0], steps[1], cands[0], cands[1]
    n_rows, n_b = r.shape
    wraps = p[6] != 0.0
    wedge, beam, val = np.empty(n_w), np.empty(n_b), np.empty(n_b)
    n = tau.shape[0]
    cx, cy, rho = np.empty(n), np.empty(n), np.empty(n)
    n_c = f_cand.shape[0]
    v_c, w_c, dist = np.empty(n_c), np.empty(n_c), np.empty(n_c)
    v_out, w_out, h_out = np.empty(n_rows), np.empty(n_rows), np.empty(n_rows)
    intervened = np.zeros(n_rows, dtype=np.bool_)
    for row in range(n_rows):
        v, w = v_nom[row], w_nom[row]
        if np.isnan(v) or np.isnan(w):  # never executed: screened from the stop, always reported
            v, w, intervened[row] = min(max(0.0, v_min), v_max), 0.0, True
        else:  # actuator saturation (+-inf to the limits)
            v, w = min(max(v, v_min), v_max), min(max(w, w_min), w_max)
        _free_space(r, row, cos_half_gap, wraps, p[0] + TOL, wedge, beam)
        h = _h_action(v, w, False, True, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho, val)
        v_out[row], w_out[row], h_out[row] = v, w, h
        if h >= 0.0:
            continue
        intervened[row] = True
        for k in range(n_c):  # eq. (9): nearest to the nominal action in normalised units first
            v_c[k] = min(max(v * f_cand[k], v_min), v_max)
            w_c[k] = w_cand[k]
            dist[k] = ((v_c[k] - v) / (v_max - v_min)) ** 2 + ((w_c[k] - w) / (w_max - w_min)) ** 2
        found = False
        for _ in range(n_c):  # the candidates nearest first, ties in candidate order (a stable sort, lazily)
            k = np.argmin(dist)
            if dist[k] == np.inf:
                break
            dist[k] = np.inf  # taken
            if _h_action(v_c[k], w_c[k], True, True, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho, val) < 0.0:
                continue  # the horizon disk alone fails: a necessary condition
            hk = _h_action(v_c[k], w_c[k], False, True, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho, val)
            if hk >= 0.0:
                v_out[row], w_out[row], h_out[row], found = v_c[k], w_c[k], hk, True
                break
        if not found:  # stop, and turn toward the most open beam or as the policy asked
            w_fb = min(max(2.0 * phi_turn[np.argmax(beam)] / horizon, w_min), w_max) if fallback_open else w
            v_fb = min(max(0.0, v_min), v_max)
            v_out[row], w_out[row] = v_fb, w_fb
            h_out[row] = _h_action(v_fb, w_fb, False, False, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho, val)
    return v_out, w_out, intervened, h_out


def _screen_obs(obs, cols, r_scale, actions, bounds, p, beams, steps, cands):  # pragma: no cover - runs compiled
    """:func:`_screen` on float32 observation rows whose columns ``cols`` hold the scan divided by
    ``r_scale`` (in the sorted beam order), with actions in [-1, 1]^2 mapped affinely onto
    ``bounds = (low, high)`` of (v, w) and back: the same arithmetic, in the same order, as the
    layout's ``scan_fn``, ``RobotSpec.to_unicycle`` / ``from_unicycle`` and
    :func:`gbsrl_sb3.safety.cblf._check_scan`. Returns ``(executed actions, intervened, h)``."""
    n_rows, n_b = obs.shape[0], cols.shape[0]
    r, v, w = np.empty((n_rows, n_b)), np.empty(n_rows), np.empty(n_rows)
    scale, r_max = np.float32(r_scale), p[2]
    lo_v, lo_w, hi_v, hi_w = bounds[0, 0], bounds[0, 1], bounds[1, 0], bounds[1, 1]
    half_v, half_w = 0.5 * (hi_v - lo_v), 0.5 * (hi_w - lo_w)
    for row in range(n_rows):
        for i in range(n_b):  # metres (a float32 product, as numpy's); NaN and below 0 read as 0
            x = np.float64(obs[row, cols[i]] * scale)
            r[row, i] = min(x if x > 0.0 else 0.0, r_max)
        a_v, a_w = np.float64(actions[row, 0]), np.float64(actions[row, 1])  # saturated; NaN stays NaN
        v[row] = a_v if np.isnan(a_v) else lo_v + (min(max(a_v, -1.0), 1.0) + 1.0) * half_v
        w[row] = a_w if np.isnan(a_w) else lo_w + (min(max(a_w, -1.0), 1.0) + 1.0) * half_w
    v_out, w_out, intervened, h = _screen(r, v, w, p, beams, steps, cands)
    out = actions.copy()
    for row in range(n_rows):
        if intervened[row]:  # the executed (v*, w*) back to normalised actions
            out[row, 0] = np.float32(min(max(2.0 * (v_out[row] - lo_v) / (hi_v - lo_v) - 1.0, -1.0), 1.0))
            out[row, 1] = np.float32(min(max(2.0 * (w_out[row] - lo_w) / (hi_w - lo_w) - 1.0, -1.0), 1.0))
    return out, intervened, h


if AVAILABLE:
    _inline = numba.njit(cache=True, error_model="numpy", inline="always")  # no calls, no reference counting
    _free_space, _far_extent, _bearing = _inline(_free_space), _inline(_far_extent), _inline(_bearing)
    _wedge_of = _inline(_wedge_of)
    _h_disk, _blind_cone, _h_action = _inline(_h_disk), _inline(_blind_cone), _inline(_h_action)
    _screen = numba.njit(cache=True, error_model="numpy")(_screen)
    _screen_obs = numba.njit(cache=True, error_model="numpy")(_screen_obs)


def kernel_args(config) -> tuple:
    """The settings and beam geometry of a :class:`~gbsrl_sb3.safety.cblf.CBLFConfig` as the
    compiled loop takes them, built once with the config: ``(p, beams, steps, cands)`` with the
    scalars ``p``, the per-beam rows ``beams`` (unit vectors, angles from the first beam, turn
    angles, cos of the half gaps), ``steps`` (checkpoint times, bumps) and ``cands`` (v factors, w).
    The last scalar is the inverse mean beam gap, for the first guess of a centre's wedge."""
    b, c = config._beams, config
    n_b, n_w = len(b.phi), len(b.cos_half_gap)
    p = np.array([c.robot_radius, c.r_safe, c.r_max, c.dt, c.epsilon, b.phi[0], float(b.wraps), float(b.cone_vacuous),
                  float(c.horizon_steps), c.v_min, c.v_max, c.w_min, c.w_max, c.horizon,
                  float(c.fallback_turn == "open"), float(n_w), *b.uv_edge[:, 0], *b.uv_edge[:, 1],
                  (n_b - 1) / b.phi_rel[-1] if n_b > 1 and b.phi_rel[-1] > 0 else 0.0])
    beams = np.ones((5, n_b))  # n_w <= n_b: n_b - 1 wedges, or n_b round a ring
    beams[0:2], beams[2], beams[3], beams[4, :n_w] = b.uv, b.phi_rel, b.phi_turn, b.cos_half_gap
    return p, beams, np.stack([b.tau, b.bump]), np.stack([b.f_cand, b.w_cand])


def screen_rows(r: np.ndarray, v: np.ndarray, w: np.ndarray, config) -> tuple:
    """Eq. (9) for every row, compiled (:func:`gbsrl_sb3.safety.cblf.screen` calls it).

    :param r: ``[B, n_b]`` float64 scans in the sorted beam order, clipped to [0, r_max]
    :param v: ``[B]`` float64 nominal linear velocities (saturated here; NaN: the row is screened from the stop)
    :param w: ``[B]`` float64 nominal angular velocities
    :param config: a :class:`~gbsrl_sb3.safety.cblf.CBLFConfig`
    :return: ``(v*, w*, intervened, h)``, each ``[B]``
    """
    return _screen(np.ascontiguousarray(r, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64),
                   np.ascontiguousarray(w, dtype=np.float64), *config._kernel_args)


def screen_obs(obs: np.ndarray, cols: np.ndarray, r_scale: float, actions: np.ndarray, bounds: np.ndarray,
               config) -> tuple:
    """Read the scans from observation rows, map the actions to (v, w), screen and map back, in
    one compiled call (:class:`gbsrl_sb3.safety.adapter.ScreenAdapter` ``.screen_obs``).

    :param obs: ``[B, size]`` float32 rows
    :param cols: ``[n_b]`` the columns of the scan in the config's sorted beam order
    :param r_scale: metres per unit of those columns (the LiDAR's r_max)
    :param actions: ``[B, 2]`` float32 normalised actions
    :param bounds: ``[2, 2]`` rows ``(v_min, w_min)`` and ``(v_max, w_max)`` of the affine action map
    :param config: a :class:`~gbsrl_sb3.safety.cblf.CBLFConfig`
    :return: ``(executed actions [B, 2] float32, intervened [B], h [B])``; rows not intervened keep
        their actions bitwise
    """
    if obs.ndim != 2 or actions.shape != (len(obs), 2) or len(cols) != config.n_beams or cols.max(initial=-1) >= obs.shape[1]:
        raise ValueError(f"screen_obs: rows {obs.shape}, actions {actions.shape} and {len(cols)} scan columns do not fit "
                         f"a config of {config.n_beams} beams")
    return _screen_obs(obs, cols, r_scale, actions, bounds, *config._kernel_args)


__all__ = ["AVAILABLE", "MISS", "TOL", "kernel_args", "screen_obs", "screen_rows"]
