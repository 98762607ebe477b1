"""The CBLF screen of :mod:`gbsrl_sb3.safety.cblf` as one compiled loop over rows (numba).

:func:`gbsrl_sb3.safety.cblf.screen` runs this loop whenever numba imports. It computes the same
quantities as the numpy reference with the same arithmetic: the wedge model's free space, the
checkpoint disks of eq. (7), h of eq. (8) with the blind-cone condition, and eq. (9)'s search
(the candidates nearest the nominal action first, the horizon disk as a cheap necessary test
before the full check, then the fallback). The numpy code works in large batched calls and
pays for calls and temporaries; the loop pays for arithmetic only, stops each row's search at
its first feasible candidate, and stops a check at its first negative term where only the sign
is used (a failed nominal or candidate check; the executed action's h is always complete). In the
search, each candidate is first tried on the last beam term that failed a check (of an earlier
candidate or of the nominal action), and the candidates' turns (the sines and cosines of eq. 7)
are computed once per config.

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

# The slots of ``p``, the scalar settings of the compiled loop (:func:`kernel_args`): one float64
# each, flags as 0.0 / 1.0 and counts as whole numbers. numba compiles these names as constants.
P_ROBOT_RADIUS = 0  # CBLFConfig.robot_radius
P_R_SAFE = 1  # r_safe
P_R_MAX = 2  # r_max
P_DT = 3  # dt
P_EPSILON = 4  # epsilon
P_PHI0 = 5  # the first sorted beam's angle
P_WRAPS = 6  # 1.0: a wedge joins the last beam to the first (360-degree scan)
P_CONE_VACUOUS = 7  # 1.0: the blind-cone condition holds for every admissible action
P_HORIZON_STEPS = 8  # horizon_steps
P_V_MIN = 9  # v_min
P_V_MAX = 10  # v_max
P_W_MIN = 11  # w_min
P_W_MAX = 12  # w_max
P_HORIZON = 13  # horizon_steps * dt
P_FALLBACK_OPEN = 14  # 1.0: fallback_turn == "open"
P_N_WEDGES = 15  # the number of wedges
P_FIRST_UX = 16  # unit vector of the first sorted beam, x
P_FIRST_UY = 17  # and y
P_LAST_UX = 18  # unit vector of the last sorted beam, x
P_LAST_UY = 19  # and y
P_INV_GAP = 20  # the inverse mean beam gap (first guess of a centre's wedge, _wedge_of)
P_KEEP_R_SAFE = 21  # 1.0: a moving action's first checkpoint disk is at least r_safe + obstacle_speed dt
P_N_REGULAR = 22  # the number of candidates of eq. (9); the ones after them are the escape's (absolute speeds)
P_STOP_LAST = 23  # 1.0: every row tries the escape candidates before its fallback (liveness "escape", stop_last)
N_P = 24
"""The number of slots of ``p``."""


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
    t = math.sqrt(max(disc, 0.0)) + cu
    return t, (disc < 0.0) | (t < 0.0)  # no branch: it runs in SIMD lanes inside a loop over beams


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


def _ray_term(cu, rho2_minus_d2, free):  # pragma: no cover - runs compiled
    """One beam's term of eq. (8) for one disk: its free radius ``free`` minus the far extent of
    the disk along the beam (``cu``: the centre's projection on the beam), or ``-MISS`` where the
    beam misses the disk."""
    t, miss = _far_extent(cu, rho2_minus_d2)
    return -MISS if miss else free - t


def _h_disk(cx, cy, rho, wedge, beam, uv, phi_rel, phi0, wraps, r_max, val, sign_only, inv_gap):  # pragma: no cover
    """Eq. (8) for one disk against one scan's free space (as cblf._h_disks), and whether the
    beam terms were computed (into ``val``). ``sign_only``: a negative value may be returned as
    soon as one is found (only whether h < 0 is asked)."""
    n_b, n_w = beam.shape[0], wedge.shape[0]
    d = math.hypot(cx, cy)
    far = d + rho
    j = _wedge_of(_bearing(cx, cy, phi0), phi_rel, inv_gap)  # the wedge that holds the centre
    term = wedge[min(j, n_w - 1)]
    if not wraps and j == n_b - 1:
        term = r_max  # the centre in the blind cone: no wedge holds it
    h = term - far
    if sign_only and h < 0.0:
        return h, False
    rho2_minus_d2 = rho * rho - d * d
    u0, u1 = uv[0], uv[1]
    for i in range(n_b):  # branch-free, so that the loop runs in SIMD lanes
        val[i] = _ray_term(cx * u0[i] + cy * u1[i], rho2_minus_d2, beam[i])
    # min over the terms in four independent chains (min is exact in any order; no term is NaN for
    # scans in [0, r_max], as screen_rows takes them)
    m0 = m1 = m2 = m3 = h
    i = 0
    while i + 4 <= n_b:
        m0, m1, m2, m3 = min(m0, val[i]), min(m1, val[i + 1]), min(m2, val[i + 2]), min(m3, val[i + 3])
        i += 4
    while i < n_b:
        m0 = min(m0, val[i])
        i += 1
    return min(min(m0, m1), min(m2, m3)), True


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


def _arc(w, eps, tau, arc):  # pragma: no cover - runs compiled
    """The turn of eq. (7)'s chords for angular velocity ``w`` at every checkpoint time ``tau[k]``:
    ``arc[0, k] = cos(w tau / 2)``, ``arc[1, k] = sin(w tau / 2)``, ``arc[2, k] = sinc(w tau / 2)``
    (the straight line below ``|w| < epsilon``). They depend on ``w`` alone: the candidates' are
    computed once per config (:func:`kernel_args`), with this same code."""
    half_w = 0.5 * w if abs(w) >= eps else 0.0
    for k in range(tau.shape[0]):
        half = half_w * tau[k]
        s = math.sin(half)
        arc[0, k], arc[1, k], arc[2, k] = math.cos(half), s, s / half if half != 0.0 else 1.0


def _checkpoint(v, arc, k, p, tau, bump):  # pragma: no cover - runs compiled
    """Centre and radius of checkpoint disk ``k`` of eq. (7): the chord ``v tau sinc(w tau / 2)``
    along ``w tau / 2``, radius ``robot_radius + |v| dt`` (+ the obstacles' reach at step 1; with
    ``keep_r_safe``, at least ``r_safe`` + that reach for ``v != 0``); the horizon disk ``k = n - 1``
    is ``C(s_{t+n}, r_safe)`` at least."""
    tk = tau[k]
    length = arc[2, k] * (v * tk)
    rho = (p[P_ROBOT_RADIUS] + abs(v) * p[P_DT]) + bump[k]
    if k == 0 and p[P_KEEP_R_SAFE] != 0.0 and v != 0.0:
        rho = max(rho, p[P_R_SAFE] + bump[0])
    return arc[0, k] * length, arc[1, k] * length, max(rho, p[P_R_SAFE]) if k == tau.shape[0] - 1 else rho


def _beam_term(cx, cy, rho, i, beam, uv):  # pragma: no cover - runs compiled
    """Term ``i`` of :func:`_h_disk`'s loop over the beams, alone (the same arithmetic)."""
    d = math.hypot(cx, cy)
    return _ray_term(cx * uv[0, i] + cy * uv[1, i], rho * rho - d * d, beam[i])


def _h_action(v, w, arc, horizon_only, sign_only, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho,
              val, fail):  # pragma: no cover - runs compiled
    """h of one action against one scan's free space (as cblf._h_actions, one row, one action).

    ``arc``: the turn of ``w`` (:func:`_arc`). ``horizon_only``: the horizon disk alone.
    ``sign_only``: stop at the first negative term (the value is then some negative number, not
    h), and say in ``fail`` which: ``(checkpoint, beam)`` for a beam's term, ``beam = -1`` for
    another. ``p``: the settings (the ``P_*`` slots); ``cx``, ``cy``, ``rho``, ``val``: work arrays.
    """
    rr, r_max, dt, phi0 = p[P_ROBOT_RADIUS], p[P_R_MAX], p[P_DT], p[P_PHI0]
    wraps, vacuous, n_steps = p[P_WRAPS] != 0.0, p[P_CONE_VACUOUS] != 0.0, int(p[P_HORIZON_STEPS])
    n = tau.shape[0]
    k0 = n - 1 if horizon_only else 0
    n_k = n - k0
    for k in range(n_k):  # checkpoint disks, eq. (7)
        cx[k], cy[k], rho[k] = _checkpoint(v, arc, k0 + k, p, tau, bump)
    last = n_k - 1
    h = np.inf
    fail[0], fail[1] = -1, -1
    if (n_k > 1 or n_steps == 1) and not vacuous:
        h = _blind_cone(cx[0], cy[0], w, uv_edge, phi_rel, phi0, rr, dt)
    for q in range(n_k):  # the horizon disk first: it fails most often
        k = last - q
        if sign_only and h < 0.0:
            return h
        if k == last or _reaches_out(cx[k], cy[k], rho[k], cx[last], cy[last], rho[last]):
            h_k, looped = _h_disk(cx[k], cy[k], rho[k], wedge, beam, uv, phi_rel, phi0, wraps, r_max, val, sign_only,
                                  p[P_INV_GAP])
            if sign_only and h_k < 0.0:
                fail[0] = k0 + k
                if looped:
                    for i in range(val.shape[0]):
                        if val[i] < 0.0:
                            fail[1] = i
                            break
            h = min(h, h_k)
    return h


def _reaches_out(cx, cy, rho, hx, hy, h_rho):  # pragma: no cover - runs compiled
    """Whether disk ``(cx, cy, rho)`` reaches outside the horizon disk ``(hx, hy, h_rho)``: only
    then does :func:`_h_action` check it (a checkpoint disk inside the horizon disk cannot lower h)."""
    return math.hypot(cx - hx, cy - hy) + rho > h_rho


def _screen(r, v_nom, w_nom, turn, p, beams, steps, cands, arcs):  # pragma: no cover - runs compiled
    """Every row: saturate the nominal action (a NaN one becomes the stop), keep it if safe, else
    the nearest feasible candidate, else the fallback. A row whose ``turn[row]`` is not NaN holds an
    escape (``liveness="escape"``): before its fallback it tries the nearest feasible escape
    candidate (with ``stop_last`` every row does), and its fallback turns at ``turn[row]`` (saturated).
    The settings come packed in five arrays (:func:`kernel_args`: a call's cost grows with its
    argument count).

    The search tries first, for each candidate, the last beam term that failed a check (of an
    earlier candidate, or of the nominal action): the same checkpoint disk against the same beam.
    Neighbouring candidates mostly fail on the same obstacle, so most of them are rejected after
    one term instead of a whole check. A negative term is a negative h, so the candidate chosen
    is the same as without it (:func:`_beam_term` and :func:`_fails_term` use the code of
    :func:`_h_disk` and :func:`_h_action`, :func:`_ray_term` and :func:`_reaches_out`;
    ``tests/test_cblf.py`` holds them bitwise alike)."""
    v_min, v_max, w_min, w_max, horizon = p[P_V_MIN], p[P_V_MAX], p[P_W_MIN], p[P_W_MAX], p[P_HORIZON]
    fallback_open, n_w, n_reg = p[P_FALLBACK_OPEN] != 0.0, int(p[P_N_WEDGES]), int(p[P_N_REGULAR])
    stop_last = p[P_STOP_LAST] != 0.0
    uv_edge = np.empty((2, 2))
    uv_edge[0, 0], uv_edge[1, 0], uv_edge[0, 1], uv_edge[1, 1] = p[P_FIRST_UX], p[P_FIRST_UY], p[P_LAST_UX], p[P_LAST_UY]
    uv, phi_rel, phi_turn, cos_half_gap = beams[0:2], beams[2], beams[3], beams[4, :n_w]
    tau, bump, f_cand = steps[0], steps[1], cands[0]
    n_rows, n_b = r.shape
    wraps = p[P_WRAPS] != 0.0
    wedge, beam, val = np.empty(n_w), np.empty(n_b), np.empty(n_b)
    n = tau.shape[0]
    cx, cy, rho, arc = np.empty(n), np.empty(n), np.empty(n), np.empty((3, n))
    fail = np.empty(2, dtype=np.int64)
    n_c = f_cand.shape[0]
    v_c, dist = np.empty(n_c), np.empty(n_c)
    v_out, w_out, h_out = np.empty(n_rows), np.empty(n_rows), np.empty(n_rows)
    intervened = np.zeros(n_rows, dtype=np.bool_)
    for row in range(n_rows):
        v, w = v_nom[row], w_nom[row]
        if np.isnan(v) or np.isnan(w):  # never executed: screened from the stop, always reported
            v, w, intervened[row] = min(max(0.0, v_min), v_max), 0.0, True
        else:  # actuator saturation (+-inf to the limits)
            v, w = min(max(v, v_min), v_max), min(max(w, w_min), w_max)
        _free_space(r, row, cos_half_gap, wraps, p[P_ROBOT_RADIUS] + TOL, wedge, beam)
        _arc(w, p[P_EPSILON], tau, arc)
        h = _h_action(v, w, arc, False, True, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho, val, fail)
        v_out[row], w_out[row], h_out[row] = v, w, h
        if h >= 0.0:
            continue
        intervened[row] = True
        probe_k, probe_i = fail[0], fail[1]  # the last beam term that failed: checkpoint, beam (-1: none yet)
        _distances(v, w, cands, n_reg, v_min, v_max, w_min, w_max, v_c, dist)
        found = False
        escaping = stop_last or not np.isnan(turn[row])  # a row given its fallback's turn holds an escape
        for lo, hi in ((0, n_reg), (n_reg, n_c if escaping else n_reg)):  # eq. (9)'s candidates, then the escape's
            if found:
                break
            for _ in range(hi - lo):  # the candidates nearest first, ties in candidate order (a stable sort, lazily)
                k = lo + np.argmin(dist[lo:hi])
                if dist[k] == np.inf:
                    break
                dist[k] = np.inf  # taken
                vk, wk, arc_k = v_c[k], cands[1, k], arcs[k]
                if probe_i >= 0 and _fails_term(vk, arc_k, probe_k, probe_i, p, tau, bump, beam, uv):
                    continue  # the last failing term fails this one too
                if _h_action(vk, wk, arc_k, True, True, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho, val,
                             fail) < 0.0:  # the horizon disk alone fails: a necessary condition
                    if fail[1] >= 0:
                        probe_k, probe_i = fail[0], fail[1]
                    continue
                hk = _h_action(vk, wk, arc_k, False, True, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho,
                               val, fail)
                if hk >= 0.0:
                    v_out[row], w_out[row], h_out[row], found = vk, wk, hk, True
                    break
                if fail[1] >= 0:
                    probe_k, probe_i = fail[0], fail[1]
        if not found:  # stop, and turn as asked (turn), toward the most open beam or as the policy asked
            w_fb = _fallback_w(turn[row], fallback_open, beam, phi_turn, horizon, w, w_min, w_max)
            v_fb = min(max(0.0, v_min), v_max)
            v_out[row], w_out[row] = v_fb, w_fb
            _arc(w_fb, p[P_EPSILON], tau, arc)
            h_out[row] = _h_action(v_fb, w_fb, arc, False, False, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy,
                                   rho, val, fail)
    return v_out, w_out, intervened, h_out


def _distances(v, w, cands, n_reg, v_min, v_max, w_min, w_max, v_c, dist):  # pragma: no cover - runs compiled
    """Every candidate's v into ``v_c`` (eq. 9's: ``v`` times its factor; the escape's, from
    ``n_reg`` on: its absolute speed; saturated) and its distance to the nominal ``(v, w)`` in
    normalised units into ``dist``."""
    for k in range(cands.shape[1]):
        v_c[k] = min(max(v * cands[0, k] if k < n_reg else cands[0, k], v_min), v_max)
        dist[k] = ((v_c[k] - v) / (v_max - v_min)) ** 2 + ((cands[1, k] - w) / (w_max - w_min)) ** 2


def _fallback_w(turn, fallback_open, beam, phi_turn, horizon, w, w_min, w_max):  # pragma: no cover - runs compiled
    """The fallback's w: ``turn`` where it is not NaN, else toward the beam beside the most free
    space (``fallback_open``) or the nominal ``w``; saturated."""
    if not np.isnan(turn):
        return min(max(turn, w_min), w_max)
    if fallback_open:
        return min(max(2.0 * phi_turn[np.argmax(beam)] / horizon, w_min), w_max)
    return w


def _fails_term(v, arc, k, i, p, tau, bump, beam, uv):  # pragma: no cover - runs compiled
    """Whether the term of beam ``i`` against checkpoint disk ``k`` is negative for the action
    ``(v, arc)``, and :func:`_h_action` would check that disk: then the action's h is negative."""
    last = tau.shape[0] - 1
    cx, cy, rho = _checkpoint(v, arc, k, p, tau, bump)
    if k != last:
        hx, hy, h_rho = _checkpoint(v, arc, last, p, tau, bump)
        if not _reaches_out(cx, cy, rho, hx, hy, h_rho):  # inside the horizon disk: not checked
            return False
    return _beam_term(cx, cy, rho, i, beam, uv) < 0.0


def _screen_obs(obs, cols, r_scale, actions, bounds, turn, p, beams, steps, cands, arcs):  # pragma: no cover - compiled
    """:func:`_screen` (the fallback's ``turn`` per row, NaN: the config's) on float32 observation
    rows whose columns ``cols`` hold the scan divided by
    ``r_scale`` (in the sorted beam order), with actions in [-1, 1]^2 mapped affinely onto
    ``bounds = (low, high)`` of (v, w) and back: the same arithmetic, in the same order, as the
    layout's ``scan_fn``, ``RobotSpec.to_unicycle`` / ``from_unicycle`` and
    :func:`gbsrl_sb3.safety.cblf._check_scan`. Returns ``(executed actions, intervened, h)``."""
    n_rows, n_b = obs.shape[0], cols.shape[0]
    r, v, w = np.empty((n_rows, n_b)), np.empty(n_rows), np.empty(n_rows)
    scale, r_max = np.float32(r_scale), p[P_R_MAX]
    lo_v, lo_w, hi_v, hi_w = bounds[0, 0], bounds[0, 1], bounds[1, 0], bounds[1, 1]
    half_v, half_w = 0.5 * (hi_v - lo_v), 0.5 * (hi_w - lo_w)
    for row in range(n_rows):
        for i in range(n_b):  # metres (a float32 product, as numpy's); NaN and below 0 read as 0
            x = np.float64(obs[row, cols[i]] * scale)
            r[row, i] = min(x if x > 0.0 else 0.0, r_max)
        a_v, a_w = np.float64(actions[row, 0]), np.float64(actions[row, 1])  # saturated; NaN stays NaN
        v[row] = a_v if np.isnan(a_v) else lo_v + (min(max(a_v, -1.0), 1.0) + 1.0) * half_v
        w[row] = a_w if np.isnan(a_w) else lo_w + (min(max(a_w, -1.0), 1.0) + 1.0) * half_w
    v_out, w_out, intervened, h = _screen(r, v, w, turn, p, beams, steps, cands, arcs)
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
    _arc, _checkpoint, _beam_term = _inline(_arc), _inline(_checkpoint), _inline(_beam_term)
    _ray_term, _reaches_out = _inline(_ray_term), _inline(_reaches_out)
    _fails_term, _distances, _fallback_w = _inline(_fails_term), _inline(_distances), _inline(_fallback_w)
    _screen = numba.njit(cache=True, error_model="numpy")(_screen)
    _screen_obs = numba.njit(cache=True, error_model="numpy")(_screen_obs)


def kernel_args(config) -> tuple:
    """The settings and beam geometry of a :class:`~gbsrl_sb3.safety.cblf.CBLFConfig` as the
    compiled loop takes them, built once with the config: ``(p, beams, steps, cands, arcs)`` with
    the scalars ``p`` (``[N_P]``, the ``P_*`` slots), the per-beam rows ``beams`` (unit vectors,
    angles from the first beam, turn angles, cos of the half gaps), ``steps`` (checkpoint times,
    bumps), ``cands`` (v factors, w; then the escape candidates' absolute v, w, from slot ``P_N_REGULAR``
    on) and ``arcs`` (``[C, 3, n]``, every candidate's turn, :func:`_arc`)."""
    b, c = config._beams, config
    n_b, n_w = len(b.phi), len(b.cos_half_gap)
    slots = {
        P_ROBOT_RADIUS: c.robot_radius, P_R_SAFE: c.r_safe, P_R_MAX: c.r_max, P_DT: c.dt, P_EPSILON: c.epsilon,
        P_PHI0: b.phi[0], P_WRAPS: float(b.wraps), P_CONE_VACUOUS: float(b.cone_vacuous),
        P_HORIZON_STEPS: float(c.horizon_steps), P_V_MIN: c.v_min, P_V_MAX: c.v_max, P_W_MIN: c.w_min,
        P_W_MAX: c.w_max, P_HORIZON: c.horizon, P_FALLBACK_OPEN: float(c.fallback_turn == "open"),
        P_N_WEDGES: float(n_w), P_FIRST_UX: b.uv_edge[0, 0], P_FIRST_UY: b.uv_edge[1, 0],
        P_LAST_UX: b.uv_edge[0, 1], P_LAST_UY: b.uv_edge[1, 1],
        P_INV_GAP: (n_b - 1) / b.phi_rel[-1] if n_b > 1 and b.phi_rel[-1] > 0 else 0.0,
        P_KEEP_R_SAFE: float(c.keep_r_safe), P_N_REGULAR: float(len(b.f_cand)),
        P_STOP_LAST: float(c.stop_last and c.liveness == "escape"),
    }
    p = np.array([slots[i] for i in range(N_P)])  # every slot once (a KeyError for a missing one)
    beams = np.ones((5, n_b))  # n_w <= n_b: n_b - 1 wedges, or n_b round a ring
    beams[0:2], beams[2], beams[3], beams[4, :n_w] = b.uv, b.phi_rel, b.phi_turn, b.cos_half_gap
    f_all, w_all = np.concatenate([b.f_cand, b.v_escape]), np.concatenate([b.w_cand, b.w_escape])  # eq. (9), the escape's
    arcs = np.empty((len(w_all), 3, len(b.tau)))
    arc = getattr(_arc, "py_func", _arc)  # in Python, with the C library's sin and cos as the compiled code
    for k, w in enumerate(w_all):  # (a config builds without starting numba; tests hold the two bitwise alike)
        arc(float(w), c.epsilon, b.tau, arcs[k])
    return p, beams, np.stack([b.tau, b.bump]), np.stack([f_all, w_all]), arcs


def _turns(turn, rows: int) -> np.ndarray:
    """The fallback's turn per row as the compiled loop takes it: ``[rows]`` float64, NaN = the config's rule."""
    if turn is None:
        return np.full(rows, np.nan)
    out = np.ascontiguousarray(np.broadcast_to(np.asarray(turn, dtype=np.float64), (rows,)))
    return out


def screen_rows(r: np.ndarray, v: np.ndarray, w: np.ndarray, config, turn: np.ndarray | None = None) -> tuple:
    """Eq. (9) for every row, compiled (:func:`gbsrl_sb3.safety.cblf.screen` calls it).

    :param r: ``[B, n_b]`` float64 scans in the sorted beam order, clipped to [0, r_max]
    :param v: ``[B]`` float64 nominal linear velocities (saturated here; NaN: the row is screened from the stop)
    :param w: ``[B]`` float64 nominal angular velocities
    :param config: a :class:`~gbsrl_sb3.safety.cblf.CBLFConfig`
    :param turn: ``[B]`` the fallback's angular velocity per row (saturated), NaN or None: the config's rule
    :return: ``(v*, w*, intervened, h)``, each ``[B]``
    """
    return _screen(np.ascontiguousarray(r, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64),
                   np.ascontiguousarray(w, dtype=np.float64), _turns(turn, len(r)), *config._kernel_args)


def screen_obs(obs: np.ndarray, cols: np.ndarray, r_scale: float, actions: np.ndarray, bounds: np.ndarray,
               config, turn: np.ndarray | None = None) -> tuple:
    """Read the scans from observation rows, map the actions to (v, w), screen and map back, in
    one compiled call (:class:`gbsrl_sb3.safety.adapter.ScreenAdapter` ``.screen_obs``).

    :param obs: ``[B, size]`` float32 rows
    :param cols: ``[n_b]`` the columns of the scan in the config's sorted beam order
    :param r_scale: metres per unit of those columns (the LiDAR's r_max)
    :param actions: ``[B, 2]`` float32 normalised actions
    :param bounds: ``[2, 2]`` rows ``(v_min, w_min)`` and ``(v_max, w_max)`` of the affine action map
    :param config: a :class:`~gbsrl_sb3.safety.cblf.CBLFConfig`
    :param turn: ``[B]`` the fallback's angular velocity per row, NaN or None: the config's rule
    :return: ``(executed actions [B, 2] float32, intervened [B], h [B])``; rows not intervened keep
        their actions bitwise
    """
    if obs.ndim != 2 or actions.shape != (len(obs), 2) or len(cols) != config.n_beams or cols.max(initial=-1) >= obs.shape[1]:
        raise ValueError(f"screen_obs: rows {obs.shape}, actions {actions.shape} and {len(cols)} scan columns do not fit "
                         f"a config of {config.n_beams} beams")
    return screen_obs_unchecked(obs, cols, r_scale, actions, bounds, config, turn)


def screen_obs_unchecked(obs: np.ndarray, cols: np.ndarray, r_scale: float, actions: np.ndarray, bounds: np.ndarray,
                         config, turn: np.ndarray | None = None) -> tuple:
    """:func:`screen_obs` without its checks of the shapes, for a caller that made them
    (:class:`gbsrl_sb3.safety.adapter.ScreenAdapter`, at every step)."""
    return _screen_obs(obs, cols, r_scale, actions, bounds, _turns(turn, len(obs)), *config._kernel_args)


__all__ = ["AVAILABLE", "MISS", "TOL", "kernel_args", "screen_obs", "screen_obs_unchecked", "screen_rows"]
