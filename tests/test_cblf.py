"""Tests of the CBLF safety screen core (paper sec. IV-B, eq. 7-9): gbsrl_sb3.safety.cblf."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from envs.spec import LidarSpec, RobotSpec
from gbsrl_sb3.safety import cblf, cblf_jit
from gbsrl_sb3.safety.cblf import CBLFConfig, candidates, predict_arc, safety_value, screen

CFG = CBLFConfig()
"""Turtlebot3 defaults: 36 beams over 180 deg, r_safe 0.2, 10 x 0.1 s horizon."""
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def wall_ahead(config: CBLFConfig, dist: float) -> np.ndarray:
    """Ranges ``[n_beams]`` of a straight wall perpendicular to the heading at ``dist``."""
    cos = np.cos(config.angles)
    with np.errstate(divide="ignore"):
        r = np.where(cos > 1e-12, dist / np.where(cos > 1e-12, cos, 1.0), np.inf)
    return np.minimum(r, config.r_max)


def wall_left(config: CBLFConfig, y: float) -> np.ndarray:
    """Ranges of a straight wall parallel to the heading, ``y`` to the robot's left."""
    sin = np.sin(config.angles)
    r = np.where(sin > 1e-12, y / np.where(sin > 1e-12, sin, 1.0), np.inf)
    return np.minimum(r, config.r_max)


def paper_arc(x, y, theta, v, w, T):
    """Eq. (7) literally (both branches)."""
    if abs(w) >= 0.01:
        return (x - v / w * math.sin(theta) + v / w * math.sin(theta + w * T),
                y + v / w * math.cos(theta) - v / w * math.cos(theta + w * T), theta + w * T)
    return x + v * T * math.cos(theta), y + v * T * math.sin(theta), theta


# --- eq. (7) ----------------------------------------------------------------------------------
@given(x=st.floats(-5, 5), y=st.floats(-5, 5), theta=st.floats(-4, 4), v=st.floats(-1, 1),
       w=st.floats(-5, 5), T=st.floats(0, 3))
@SETTINGS
def test_predict_arc_matches_eq7(x, y, theta, v, w, T):
    got = predict_arc(x, y, theta, v, w, T)
    want = paper_arc(x, y, theta, v, w, T)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("v, w, T", [(0.22, 2.84, 1.0), (0.1, -1.0, 2.0), (0.5, 0.3, 0.7)])
def test_predict_arc_closed_form_circle(v, w, T):
    """The arc is a circle of radius v / w about (0, v / w); a full turn returns to the start."""
    x, y, th = predict_arc(0.0, 0.0, 0.0, v, w, T)
    assert math.hypot(x, y - v / w) == pytest.approx(abs(v / w), abs=1e-12)
    assert th == pytest.approx(w * T)
    x, y, _ = predict_arc(1.0, 2.0, 0.3, v, w, 2 * math.pi / abs(w))
    assert (x, y) == (pytest.approx(1.0, abs=1e-12), pytest.approx(2.0, abs=1e-12))


@pytest.mark.parametrize("v, T", [(0.22, 1.0), (1.0, 3.0)])
def test_predict_arc_branches_continuous_near_epsilon(v, T):
    """Just below epsilon the straight branch (theta kept, as in the paper); just above, the arc.
    The gap is the arc's sagitta, at most v T (eps T) / 2, and the heading jumps by eps T."""
    eps = 0.01
    xs, ys, ts = predict_arc(0.0, 0.0, 0.0, v, eps * (1 - 1e-9), T)
    xa, ya, ta = predict_arc(0.0, 0.0, 0.0, v, eps, T)
    assert (xs, ys, ts) == (pytest.approx(v * T), 0.0, 0.0)
    assert math.hypot(xa - xs, ya - ys) <= v * T * eps * T / 2 + 1e-12
    assert ta - ts == pytest.approx(eps * T)


def test_predict_arc_batched_shapes():
    v = np.linspace(0, 0.2, 6).reshape(2, 3)
    w = np.array([0.0, 0.005, 1.0])
    x, y, th = predict_arc(0.0, 0.0, 0.0, v, w, np.array([[0.5], [1.0]]))
    assert x.shape == y.shape == th.shape == (2, 3)
    assert np.all(np.isfinite(x))


# --- eq. (8): hand-computed cases ---------------------------------------------------------------
@pytest.mark.parametrize("n_beams", [36, 37])
@pytest.mark.parametrize("v", [0.22, 0.1])
@pytest.mark.parametrize("margin", [-0.05, -1e-4, 1e-4, 0.05, 1.0])
def test_wall_ahead_intervenes_exactly_when_the_disk_reaches_it(n_beams, v, margin):
    """Straight at a wall: the horizon disk reaches D = v dT + r_safe. With no beam straight ahead
    the wedge model is exact for the wall (perpendicular to the wedge's bisector): h = D_wall - D.
    With one, the wedges beside it see the wall at D_wall cos(gap / 2) (conservative)."""
    cfg = CBLFConfig(n_beams=n_beams)
    reach = v * cfg.horizon + cfg.r_safe
    ranges = wall_ahead(cfg, reach + margin)
    seen = (reach + margin) * (1.0 if n_beams % 2 == 0 else math.cos(math.pi / (n_beams - 1) / 2))
    assert safety_value(ranges, v, 0.0, cfg) == pytest.approx(seen - reach, abs=1e-12)
    v_s, w_s, intervened, h = screen(ranges, v, 0.0, cfg)
    assert intervened == (seen < reach)
    assert h >= 0 or v_s == 0.0
    if seen > reach:
        assert (v_s, w_s) == (v, 0.0)


@pytest.mark.parametrize("inside", [True, False])
@pytest.mark.parametrize("v", [0.22, 0.05])
def test_side_wall_just_inside_and_just_outside_the_disk(inside, v):
    """A wall parallel to the path: the swept disks reach y = max(r_safe, r_robot + v dt). Just
    inside is unsafe; outside is safe once past the wedge model's cost on a slanted wall (each
    wedge takes the wall's distance at its farther beam: about 2 cm here at 0.22 m/s)."""
    reach = max(CFG.r_safe, CFG.robot_radius + v * CFG.dt)
    y = reach - 1e-4 if inside else reach + 0.025
    h = safety_value(wall_left(CFG, y), v, 0.0, CFG)
    assert (h < 0) == inside


def test_disk_between_two_beams_is_checked():
    """Four beams 60 deg apart: a small disk straight ahead meets no beam, yet a wall just
    short of it makes it unsafe (far extent |c| + rho in the wedge that holds it)."""
    cfg = CBLFConfig(n_beams=4, r_safe=0.1, robot_radius=0.05, v_max=1.0, horizon_steps=10)
    far = 1.0 * cfg.horizon + max(cfg.r_safe, cfg.robot_radius + 1.0 * cfg.dt)  # 1.15
    assert math.asin(0.1 / 1.0) < math.radians(30)  # no beam meets the horizon disk
    assert safety_value(wall_ahead(cfg, far - 0.01), 1.0, 0.0, cfg) == pytest.approx(-0.01)
    assert safety_value(wall_ahead(cfg, far + 0.01), 1.0, 0.0, cfg) == pytest.approx(0.01)


def test_swept_path_catches_an_obstacle_the_end_disk_misses():
    """A long arc around a small obstacle on the path: the end disk is clear (its sector does
    not reach the obstacle's beams) but the swept checkpoints hit it."""
    cfg = CBLFConfig(n_beams=72, fov=2 * np.pi, horizon_steps=30, r_safe=0.15, robot_radius=0.1)
    v, w = 0.22, 1.0
    mid = 0.75  # bearing of the arc's midpoint, rad
    xm, ym, _ = predict_arc(0.0, 0.0, 0.0, v, w, cfg.horizon / 2)
    xe, ye, _ = predict_arc(0.0, 0.0, 0.0, v, w, cfg.horizon)
    ranges = np.full(cfg.n_beams, cfg.r_max)
    blob = np.abs(cfg.angles - mid) < math.radians(8)
    ranges[blob] = math.hypot(xm, ym)
    end_sector = math.asin(cfg.r_safe / math.hypot(xe, ye))
    assert abs(math.atan2(ye, xe) - mid) - end_sector > math.radians(8 + 10)  # end disk clear
    assert safety_value(ranges, v, w, cfg) < 0
    assert safety_value(np.full(cfg.n_beams, cfg.r_max), v, w, cfg) > 0


@pytest.mark.parametrize("w", [0.0, 1.0, -2.84])
def test_stop_is_safe_iff_clear_by_r_safe_over_the_fov(w):
    open_space = np.full(CFG.n_beams, CFG.r_max)
    assert safety_value(open_space, 0.0, w, CFG) == pytest.approx(CFG.r_max * math.cos(math.pi / 70) - CFG.r_safe)
    assert safety_value(wall_ahead(CFG, CFG.r_safe + 0.01), 0.0, w, CFG) == pytest.approx(0.01)
    assert safety_value(wall_ahead(CFG, CFG.r_safe - 0.01), 0.0, w, CFG) == pytest.approx(-0.01)


@pytest.mark.parametrize("v, w", [(0.01, 2.84), (0.149, 2.84), (0.22, -1.5), (0.0, 2.84)])
def test_forward_turns_pass_the_blind_cone_of_a_180_deg_lidar(v, w):
    assert safety_value(np.full(CFG.n_beams, CFG.r_max), v, w, CFG) > 0


@pytest.mark.parametrize("fov, v, safe", [(np.pi, -0.1, False), (2 * np.pi, -0.1, True), (np.pi / 2, 0.2, False),
                                          (np.pi / 2, 0.0, True)])
def test_blind_cone(fov, v, safe):
    """Reversing into the unseen half-plane is unsafe, with a 360-degree LiDAR it is not; a
    90-degree LiDAR cannot see the space its front shoulders sweep when driving forward."""
    cfg = CBLFConfig(fov=fov, v_min=-0.2)
    h = safety_value(np.full(cfg.n_beams, cfg.r_max), v, 0.0, cfg)
    assert (h >= 0) == safe


def test_single_beam_lidar():
    cfg = CBLFConfig(n_beams=1)
    assert safety_value(np.array([3.5]), 0.0, 0.0, cfg) >= 0  # stop: the footprint is free
    assert safety_value(np.array([3.5]), 0.1, 0.0, cfg) < 0  # moving: its sides are unseen


# --- eq. (8) against a direct evaluation of the definition ---------------------------------------
def reference_h(ranges, v, w, cfg: CBLFConfig) -> float:
    """h by brute force: for every checkpoint disk, the far extent t(psi) on a dense fan of rays
    (beam angles and the disk's bearing included) against the free radius of the wedge each ray
    lies in (the smaller one on a beam); the blind cone at the first checkpoint."""
    phi, rr = cfg.angles, cfg.robot_radius
    wraps = cfg.fov >= 2 * np.pi - 1e-9
    r = np.clip(np.nan_to_num(ranges, nan=0.0), 0, cfg.r_max)
    lo, hi = list(phi[:-1]), list(phi[1:])
    rad = [min(r[i], r[i + 1]) * math.cos((hi[i] - lo[i]) / 2) for i in range(len(lo))]
    if wraps or len(phi) == 1:
        gap = 2 * np.pi - (phi[-1] - phi[0]) if wraps else 0.0
        lo.append(phi[-1])
        hi.append(phi[-1] + gap)
        rad.append(min(r[-1], r[0]) * math.cos(gap / 2))
    rad = [max(m, rr + 1e-9) for m in rad]
    best = np.inf
    for k in range(1, cfg.horizon_steps + 1):
        cx, cy, _ = paper_arc(0.0, 0.0, 0.0, v, w, k * cfg.dt)
        rho = rr + abs(v) * cfg.dt + (cfg.obstacle_speed * cfg.dt if k == 1 else 0.0)
        if k == 1 and cfg.keep_r_safe and v != 0.0:  # a moving robot keeps r_safe and the one-step reach
            rho = max(rho, cfg.r_safe + cfg.obstacle_speed * cfg.dt)
        if k == cfg.horizon_steps:
            rho = max(rho, cfg.r_safe)
        d = math.hypot(cx, cy)
        best = min(best, cfg.r_max - d - rho)
        psis = np.concatenate([np.linspace(-np.pi, 3 * np.pi, 8001), phi, phi + 2 * np.pi, [math.atan2(cy, cx)],
                               [math.atan2(cy, cx) + 2 * np.pi]])
        cu = cx * np.cos(psis) + cy * np.sin(psis)
        disc = cu**2 + rho**2 - d**2
        t = cu + np.sqrt(np.maximum(disc, 0))
        for a, b, m in zip(lo, hi, rad):
            inside = (psis >= a - 1e-12) & (psis <= b + 1e-12) & (disc >= 0) & (t >= 0)
            if inside.any():
                best = min(best, m - t[inside].max())
        if k == 1 and not wraps:  # always: where the screen skips it, it must hold
            blind = (psis >= phi[-1] - 1e-12) & (psis <= phi[0] + 2 * np.pi + 1e-12)
            disc_r = cu**2 + rr**2 - d**2
            t_r = cu + np.sqrt(np.maximum(disc_r, 0))
            sel = blind & (disc_r >= 0) & (t_r >= 0)
            swing = rr * (1 / math.cos(min(abs(w) * cfg.dt / 2, np.pi / 3)) - 1)
            if sel.any() and t_r[sel].max() > rr + swing + 1e-9:
                best = min(best, rr + swing + 1e-9 - t_r[sel].max())
    return best


@st.composite
def scan_cases(draw, max_beams=40):
    n = draw(st.integers(1, max_beams))
    fov = draw(st.sampled_from([np.pi, 2 * np.pi, np.pi / 2, 1.5 * np.pi, 0.3]))
    cfg = CBLFConfig(n_beams=n, fov=fov, horizon_steps=draw(st.integers(1, 12)), v_min=draw(st.sampled_from([0.0, -0.2])),
                     r_safe=draw(st.floats(0.105, 0.5)), obstacle_speed=draw(st.sampled_from([0.0, 0.22])),
                     keep_r_safe=draw(st.booleans()), liveness=draw(st.sampled_from(["none", "escape"])),
                     stop_last=draw(st.booleans()))
    ranges = np.array(draw(st.lists(st.floats(0.0, cfg.r_max), min_size=n, max_size=n)))
    v = draw(st.floats(-0.3, 0.3))
    w = draw(st.floats(-3.0, 3.0))
    return cfg, ranges, v, w


@given(case=scan_cases())
@SETTINGS
def test_safety_value_matches_brute_force(case):
    cfg, ranges, v, w = case
    v = float(np.clip(v, cfg.v_min, cfg.v_max))
    h = float(safety_value(ranges, v, w, cfg))
    ref = reference_h(ranges, v, w, cfg)
    assert h <= ref + 1e-9  # never less conservative than the definition
    if ref < 1e8:
        assert h >= ref - 1e-5  # and not more, up to the fan's resolution (blind-cone depth only)


# --- eq. (9): properties ---------------------------------------------------------------------
def distance(v, w, v0, w0, cfg):
    return ((v - v0) / (cfg.v_max - cfg.v_min)) ** 2 + ((w - w0) / (cfg.w_max - cfg.w_min)) ** 2


@given(case=scan_cases(), rows=st.integers(1, 4), turn=st.one_of(st.none(), st.floats(-4.0, 4.0)))
@SETTINGS
def test_screen_properties(case, rows, turn):
    """Limits respected, safe actions unchanged, the nearest feasible candidate, else (liveness) the
    nearest feasible escape candidate, else the fallback (turning as asked, if asked), h of the
    executed action, no NaN."""
    cfg, ranges, v, w = case
    scans = np.stack([ranges * f for f in np.linspace(1.0, 0.5, rows)])  # [rows, n]
    v_in = np.full(rows, v)
    w_in = np.linspace(w, -w, rows)
    v_s, w_s, intervened, h = screen(scans, v_in, w_in, cfg, turn)
    assert v_s.shape == w_s.shape == intervened.shape == h.shape == (rows,)
    assert np.all(np.isfinite(v_s)) and np.all(np.isfinite(w_s)) and np.all(np.isfinite(h))
    assert np.all((cfg.v_min <= v_s) & (v_s <= cfg.v_max) & (cfg.w_min <= w_s) & (w_s <= cfg.w_max))
    v0, w0 = np.clip(v_in, cfg.v_min, cfg.v_max), np.clip(w_in, cfg.w_min, cfg.w_max)
    h0 = safety_value(scans, v0, w0, cfg)
    np.testing.assert_array_equal(intervened, h0 < 0)
    np.testing.assert_array_equal(h, safety_value(scans, v_s, w_s, cfg))
    safe = ~intervened
    assert np.array_equal(v_s[safe], v0[safe]) and np.array_equal(w_s[safe], w0[safe])  # bitwise
    v_c, w_c = candidates(v0, cfg)  # [rows, C]
    h_c = safety_value(scans, v_c, w_c, cfg)
    v_e, w_e = cblf.escape_candidates(rows, cfg)  # [rows, E]
    assert v_e.shape[1] == (0 if cfg.liveness == "none" else len(cfg.escape_speeds) * len(np.unique(w_c[0])))
    if not (cfg.stop_last or turn is not None):  # only a row that holds an escape (its turn given) tries them
        v_e, w_e = v_e[:, :0], w_e[:, :0]
    h_e = safety_value(scans, v_e, w_e, cfg) if v_e.shape[1] else np.zeros((rows, 0))
    for i in np.flatnonzero(intervened):
        for v_k, w_k, h_k in ((v_c[i], w_c[i], h_c[i]), (v_e[i], w_e[i], h_e[i])):  # eq. (9)'s, then the escape's
            feasible = h_k >= 0
            if feasible.any():
                assert h[i] >= 0
                assert np.any((v_k == v_s[i]) & (w_k == w_s[i]) & feasible)
                assert distance(v_s[i], w_s[i], v0[i], w0[i], cfg) <= distance(v_k[feasible], w_k[feasible], v0[i], w0[i],
                                                                                cfg).min() + 1e-15
                break
        else:
            assert v_s[i] == np.clip(0.0, cfg.v_min, cfg.v_max)  # stop, and turn as asked or toward a beam
            if turn is not None:
                assert w_s[i] == np.clip(turn, cfg.w_min, cfg.w_max)
            else:
                w_beam = np.clip(2 * cfg.angles / cfg.horizon, cfg.w_min, cfg.w_max)
                assert np.any(np.isclose(w_s[i], w_beam, rtol=0, atol=1e-12))


@pytest.mark.skipif(not cblf_jit.AVAILABLE, reason="numba does not import here")
@given(case=scan_cases(), seed=st.integers(0, 2**31 - 1), fallback=st.sampled_from(["open", "nominal"]),
       shuffled=st.booleans())
@SETTINGS
def test_compiled_screen_is_the_numpy_screen(case, seed, fallback, shuffled):
    """The compiled loop (what screen() runs with numba) and the batched numpy reference agree on
    every row of a batch: h to 1e-9 m, and the same executed actions and interventions wherever the
    nominal h is not within 1e-9 m of 0; NaN and infinite actions included, beams in any order, the
    fallback's turn per row given or not, keep_r_safe and the liveness layer's escape candidates."""
    cfg, ranges, v, w = case
    rng = np.random.default_rng(seed)
    if shuffled and cfg.n_beams > 1:  # the same LiDAR, its scan in another order
        perm = rng.permutation(cfg.n_beams)
        cfg = dataclasses.replace(cfg, beam_angles=tuple(cfg.angles[perm]), n_beams=None, fov=cfg.fov)
        ranges = ranges[perm]
    cfg = dataclasses.replace(cfg, fallback_turn=fallback)
    rows = 48
    scans = ranges * rng.uniform(0.3, 3.0, (rows, 1))  # [rows, n] cluttered to open
    scans[rows // 2:, : max(1, cfg.n_beams // 3)] = rng.uniform(0.15, 0.5)  # an obstacle on the right: turn away
    scans = np.clip(np.maximum(scans, rng.choice([0.0, 0.4, 1.0], (rows, 1))), 0.0, cfg.r_max)
    v_in = rng.uniform(cfg.v_min - 0.1, cfg.v_max + 0.1, rows)
    w_in = rng.uniform(cfg.w_min - 1.0, cfg.w_max + 1.0, rows)
    v_in[:3], w_in[3:5], v_in[5] = [np.nan, v, np.inf], [np.nan, w], -np.inf
    turn = np.where(rng.random(rows) < 0.5, np.nan, rng.uniform(cfg.w_min - 1.0, cfg.w_max + 1.0, rows))  # NaN: the rule
    r, v_r, w_r, _ = cblf._as_rows(scans, v_in, w_in, cfg)
    got = cblf_jit.screen_rows(r, v_r, w_r, cfg, turn)
    want = cblf._screen_reference(r, v_r, w_r, cfg, turn)
    np.testing.assert_allclose(got[3], want[3], rtol=0, atol=1e-9)
    bad = np.isnan(v_in) | np.isnan(w_in)  # screened from the stop
    v0 = np.where(bad, np.clip(0.0, cfg.v_min, cfg.v_max), np.clip(v_in, cfg.v_min, cfg.v_max))
    h0 = safety_value(scans, v0, np.where(bad, 0.0, np.clip(w_in, cfg.w_min, cfg.w_max)), cfg)
    clear = np.abs(h0) > 1e-9
    for g, x in zip(got[:3], want[:3]):
        np.testing.assert_array_equal(g[clear], x[clear])


@pytest.mark.skipif(not cblf_jit.AVAILABLE, reason="numba does not import here")
@given(case=scan_cases(), seed=st.integers(0, 2**31 - 1))
@SETTINGS
def test_compiled_search_shortcuts_are_the_full_checks_arithmetic(case, seed):
    """What the compiled search uses to reject a candidate early is the full check's own
    arithmetic, bit for bit: the candidates' turn table (built in Python) is the compiled turn of
    their w; ``_beam_term`` is ``_h_disk``'s term of that beam; and a term ``_fails_term`` finds
    negative makes the action's complete h negative."""
    cfg, ranges, _, _ = case
    p, beams, steps, cands, arcs = cfg._kernel_args
    tau, bump, n_w = steps[0], steps[1], int(p[cblf_jit.P_N_WEDGES])
    uv, phi_rel, cos_half_gap = beams[0:2], beams[2], beams[4, :n_w]
    uv_edge = np.array([[p[cblf_jit.P_FIRST_UX], p[cblf_jit.P_LAST_UX]], [p[cblf_jit.P_FIRST_UY], p[cblf_jit.P_LAST_UY]]])
    arc = np.empty((3, len(tau)))
    for k, w_k in enumerate(cands[1]):
        cblf_jit._arc(float(w_k), cfg.epsilon, tau, arc)
        assert arc.tobytes() == arcs[k].tobytes()
    rng = np.random.default_rng(seed)
    n_b, wraps = cfg.n_beams, p[cblf_jit.P_WRAPS] != 0.0
    wedge, beam, val = np.empty(n_w), np.empty(n_b), np.empty(n_b)
    cx, cy, rho, fail = np.empty(len(tau)), np.empty(len(tau)), np.empty(len(tau)), np.empty(2, dtype=np.int64)
    for scale in rng.uniform(0.3, 3.0, 2):
        r = np.clip(ranges * scale, 0.0, cfg.r_max)[None]  # [1, n_b]
        cblf_jit._free_space(r, 0, cos_half_gap, wraps, p[cblf_jit.P_ROBOT_RADIUS] + cblf_jit.TOL, wedge, beam)
        for v, w in zip([0.0, *rng.uniform(cfg.v_min, cfg.v_max, 4)], [0.0, *rng.uniform(cfg.w_min, cfg.w_max, 4)]):
            cblf_jit._arc(w, cfg.epsilon, tau, arc)
            h = cblf_jit._h_action(v, w, arc, False, False, wedge, beam, p, uv, uv_edge, phi_rel, tau, bump, cx, cy, rho,
                                   val, fail)
            for k in range(len(tau)):
                ck = cblf_jit._checkpoint(v, arc, k, p, tau, bump)
                cblf_jit._h_disk(*ck, wedge, beam, uv, phi_rel, p[cblf_jit.P_PHI0], wraps, p[cblf_jit.P_R_MAX], val, False,
                                 p[cblf_jit.P_INV_GAP])
                for i in rng.choice(n_b, min(n_b, 6), replace=False):
                    assert cblf_jit._beam_term(*ck, i, beam, uv) == val[i]
                    if cblf_jit._fails_term(v, arc, k, i, p, tau, bump, beam, uv):
                        assert h < 0.0


def test_screen_without_numba_runs_the_numpy_reference(monkeypatch):
    """screen() takes the batched numpy path when numba does not import, with the same result."""
    rng = np.random.default_rng(3)
    scans = np.where(rng.random((64, 36)) < 0.3, rng.uniform(0.15, 0.6, (64, 36)), 3.5)
    v, w = rng.uniform(0.0, 0.22, 64), rng.uniform(-2.84, 2.84, 64)
    compiled = screen(scans, v, w, CFG)
    calls = []
    monkeypatch.setattr(cblf_jit, "AVAILABLE", False)
    monkeypatch.setattr(cblf_jit, "screen_rows", lambda *a: calls.append(a))  # must not be called
    reference = screen(scans, v, w, CFG)
    assert not calls and compiled[2].any()
    for got, want in zip(compiled[:3], reference[:3]):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_allclose(compiled[3], reference[3], rtol=0, atol=1e-9)


@given(n=st.integers(1, 64), fov=st.floats(0.05, 2 * np.pi), data=st.data())
@SETTINGS
def test_screen_nan_free_for_any_scan(n, fov, data):
    cfg = CBLFConfig(n_beams=n, fov=fov)
    ranges = np.array(data.draw(st.lists(st.floats(0.0, cfg.r_max) | st.just(math.nan), min_size=n, max_size=n)))
    v, w = data.draw(st.floats(-10, 10)), data.draw(st.floats(-10, 10))
    out = screen(ranges[None], np.array([v]), np.array([w]), cfg)
    assert all(np.all(np.isfinite(np.asarray(x, dtype=float))) for x in out)


def test_screen_keeps_inputs_inside_the_box_bitwise():
    v = np.array([0.1, 0.1234567890123, 0.3])
    w = np.array([0.5, -2.0, 5.0])
    v_s, w_s, intervened, _ = screen(np.full((3, CFG.n_beams), CFG.r_max), v, w, CFG)
    assert not intervened.any()
    assert v_s[1] == v[1] and w_s[1] == w[1]
    assert (v_s[2], w_s[2]) == (CFG.v_max, CFG.w_max)  # saturated


def test_screen_turns_into_a_side_gap():
    """A wall ahead and a close wall on the right, an opening on the left: the screen turns left."""
    phi = CFG.angles
    ranges = wall_ahead(CFG, 0.35)
    ranges[phi < np.radians(-20)] = 0.25
    ranges[(phi > np.radians(20)) & (phi < np.radians(70))] = CFG.r_max
    v_s, w_s, intervened, h = screen(ranges, CFG.v_max, 0.0, CFG)
    assert intervened and h >= 0 and v_s > 0 and w_s > 0


def test_screen_falls_back_to_turning_in_place():
    ranges = wall_ahead(CFG, 0.15)  # inside r_safe already: nothing is verifiable
    v_s, w_s, intervened, h = screen(ranges, 0.2, 1.3, dataclasses.replace(CFG, fallback_turn="nominal"))
    assert intervened and (v_s, w_s) == (0.0, 1.3) and h < 0
    v_s, w_s, intervened, h = screen(ranges, 0.2, 1.3, CFG)  # "open": toward a side beam, the farthest wall
    assert intervened and v_s == 0.0 and abs(w_s) == CFG.w_max and h < 0


def test_candidates_are_beam_aligned():
    v_c, w_c = candidates(np.array([0.2]), CFG)
    assert set(np.round(v_c[0], 12)) == {0.2, 0.16}
    w_beam = np.clip(2 * CFG.angles / CFG.horizon, CFG.w_min, CFG.w_max)
    assert set(np.round(w_c[0], 12)) == set(np.round(w_beam, 12))
    # an unclipped candidate's chord over the horizon points along its beam
    x, y, _ = predict_arc(0.0, 0.0, 0.0, 0.2, w_c[0, 20], CFG.horizon)
    assert math.atan2(y, x) == pytest.approx(w_c[0, 20] * CFG.horizon / 2)
    assert np.any(np.isclose(w_c[0, 20] * CFG.horizon / 2, CFG.angles))


# --- config ----------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    (dict(r_safe=0.05), r"CBLFConfig\.r_safe: must be >= robot_radius"),
    (dict(robot_radius=0.0, r_safe=0.1), r"CBLFConfig\.robot_radius: must be > 0"),
    (dict(horizon_steps=0), r"CBLFConfig\.horizon_steps: must be an integer >= 1"),
    (dict(horizon_steps=2.5), r"CBLFConfig\.horizon_steps"),
    (dict(dt=0.0), r"CBLFConfig\.dt: must be > 0"),
    (dict(dt=float("nan")), r"CBLFConfig\.dt: must be a finite number"),
    (dict(r_max=-1.0), r"CBLFConfig\.r_max"),
    (dict(r_max=0.15), r"CBLFConfig\.r_max: must exceed r_safe"),
    (dict(v_min=0.3), r"CBLFConfig\.v_min: need v_min < v_max"),
    (dict(w_min=3.0), r"CBLFConfig\.w_min: need w_min < w_max"),
    (dict(n_beams=0), r"CBLFConfig\.n_beams: must be an integer >= 1"),
    (dict(fov=7.0), r"CBLFConfig\.fov: must be in \(0, 2 pi\]"),
    (dict(fov=0.0), r"CBLFConfig\.fov"),
    (dict(beam_angles=(0.0, 0.0, 1.0)), r"CBLFConfig\.beam_angles: two beams have the same angle 0\.0"),
    (dict(beam_angles=(1.0, 0.0, 1.0)), r"CBLFConfig\.beam_angles: two beams have the same angle 1\.0"),
    (dict(beam_angles=(0.0, 1.0, float("nan"))), r"CBLFConfig\.beam_angles: must be a non-empty 1-D sequence"),
    (dict(beam_angles=(0.0, 1.0), n_beams=3), r"CBLFConfig\.n_beams: is 3 but beam_angles has 2"),
    (dict(beam_angles=(0.0, 1.0), fov=0.5), r"CBLFConfig\.fov: must lie in"),
    (dict(beam_angles="abc"), r"CBLFConfig\.beam_angles"),
    (dict(v_factors=()), r"CBLFConfig\.v_factors"),
    (dict(v_factors=(1.0, -0.5)), r"CBLFConfig\.v_factors"),
    (dict(epsilon=0.0), r"CBLFConfig\.epsilon"),
    (dict(obstacle_speed=-1.0), r"CBLFConfig\.obstacle_speed"),
])
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CBLFConfig(**kwargs)


def test_config_warns_when_the_fallback_cannot_stop():
    with pytest.warns(UserWarning, match="fallback cannot stop"):
        CBLFConfig(v_min=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        CBLFConfig()


def test_config_beams_and_repr():
    assert CFG.n_beams == 36 and CFG.fov == pytest.approx(np.pi)
    np.testing.assert_allclose(CFG.angles, LidarSpec().angles)
    explicit = CBLFConfig(beam_angles=(-1.0, 0.0, 1.0))
    assert explicit.n_beams == 3 and explicit.fov == pytest.approx(2.0)
    full = CBLFConfig(beam_angles=tuple(np.linspace(-np.pi, np.pi, 8, endpoint=False)), fov=2 * np.pi)
    assert "(360)" in repr(full)
    text = repr(CFG)
    for part in ("r_safe=0.2", "robot_radius=0.105", "horizon=10x0.1s", "36 beams over 180.0 deg", "v_factors=(1.0, 0.8)"):
        assert part in text
    assert CBLFConfig(r_safe=0.3) != CFG and CBLFConfig() == CFG


def test_config_from_specs():
    robot = RobotSpec(radius=0.15, v_max=0.5, w_min=-1.0, w_max=1.0)
    lidar = LidarSpec(n_beams=24, fov=2 * np.pi, r_max=5.0)
    cfg = CBLFConfig.from_specs(robot, lidar, 0.05, r_safe=0.3, horizon_steps=4)
    assert (cfg.robot_radius, cfg.v_max, cfg.w_min, cfg.n_beams, cfg.r_max, cfg.dt) == (0.15, 0.5, -1.0, 24, 5.0, 0.05)
    assert (cfg.r_safe, cfg.horizon_steps, cfg.obstacle_speed) == (0.3, 4, 0.5)
    with pytest.raises(ValueError, match="r_safe"):
        CBLFConfig.from_specs(RobotSpec(radius=0.3), lidar, 0.1)


@pytest.mark.parametrize("shape", [(35,), (2, 35), (2, 36, 1)])
def test_scan_that_does_not_match_the_config(shape):
    with pytest.raises(ValueError, match=r"does not match the config: expected \[rows, 36\]"):
        screen(np.ones(shape), np.zeros(shape[0] if len(shape) > 1 else ()), np.zeros(shape[0] if len(shape) > 1 else ()), CFG)


def test_actions_that_do_not_match_the_rows():
    with pytest.raises(ValueError, match="same shape, starting with the scan's rows"):
        safety_value(np.ones((2, 36)), np.zeros(3), np.zeros(3), CFG)
    with pytest.raises(ValueError, match="one action per row"):
        screen(np.ones((2, 36)), np.zeros((2, 2)), np.zeros((2, 2)), CFG)



@pytest.mark.parametrize("side", [1.0, -1.0])
def test_fallback_turns_toward_open_space(side):
    # blocked 0.15 m all around the front, except the beams on one side, which are clear:
    # no candidate is feasible, so the robot stops and turns toward the open side
    cfg = CBLFConfig(n_beams=36, fov=np.pi)
    ranges = np.full(36, 0.15)
    open_side = cfg.angles * side > 1.2
    ranges[open_side] = 3.5
    v, w, intervened, _ = screen(ranges, 0.22, 0.0, cfg)
    assert intervened and v == 0.0 and w * side > 1.0
    nominal = CBLFConfig(n_beams=36, fov=np.pi, fallback_turn="nominal")
    v, w, intervened, _ = screen(ranges, 0.22, 0.3, nominal)
    assert intervened and v == 0.0 and w == 0.3


def test_fallback_turn_validated():
    with pytest.raises(ValueError, match="fallback_turn"):
        CBLFConfig(fallback_turn="left")


def test_fallback_turns_as_asked_per_row():
    """``turn``: the fallback's w per row (saturated), NaN rows by the config's rule; h computed with it."""
    ranges = np.tile(wall_ahead(CFG, 0.15), (3, 1))  # nothing is verifiable
    v, w, intervened, h = screen(ranges, np.full(3, 0.2), np.zeros(3), CFG, np.array([-1.0, np.nan, 9.0]))
    assert intervened.all() and (v == 0).all() and w[0] == -1.0 and w[2] == CFG.w_max
    assert w[1] == screen(ranges[1], 0.2, 0.0, CFG)[1]
    np.testing.assert_array_equal(h, safety_value(ranges, v, w, CFG))
    assert screen(ranges[0], 0.2, 0.0, CFG, -1.0)[1] == -1.0  # one scan, a scalar turn


@pytest.mark.parametrize("kwargs, match", [
    (dict(liveness="always"), r"CBLFConfig\.liveness: must be one of \['none', 'escape'\]"),
    (dict(escape_side="up"), r"escape_side: must be one of \['right', 'left', 'open'\]"),
    (dict(escape_open_ratio=0.9), r"escape_open_ratio: must be >= 1"),
    (dict(stall_count="ever"), r"stall_count: must be one of \['in_a_row', 'since_progress'\]"),
    (dict(stall_steps=0), r"stall_steps: must be an integer >= 1"),
    (dict(escape_steps=2.5), r"escape_steps: must be an integer >= 1"),
    (dict(stall_distance=0.0), r"stall_distance: must be > 0"),
    (dict(escape_speed=0.0), r"escape_speed: must be a fraction of v_max in \(0, 1\]"),
    (dict(escape_speed=1.5), r"escape_speed"),
    (dict(escape_angle=-0.1), r"escape_angle: must be in \[0, pi\]"),
    (dict(escape_turn=0.0), r"escape_turn: must be > 0"),
    (dict(escape_speeds=(0.5, 0.0)), r"escape_speeds: must be fractions of v_max"),
    (dict(escape_speeds=3), r"escape_speeds: must be a sequence"),
    (dict(keep_r_safe="yes"), r"keep_r_safe: must be True or False"),
    (dict(stop_last=1), r"stop_last: must be True or False"),
])
def test_liveness_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CBLFConfig(**kwargs)


def test_liveness_defaults_are_the_papers_screen():
    """``liveness="none"`` and ``keep_r_safe=False`` by default: no escape candidates, the same
    kernel settings as before but for the two new slots."""
    assert CFG.liveness == "none" and not CFG.keep_r_safe and CFG._beams.v_escape.size == 0
    live = CBLFConfig(liveness="escape", escape_speeds=[1.0, 0.5])
    assert live.escape_speeds == (1.0, 0.5) and live.escape_sign == -1.0 and CBLFConfig(escape_side="left").escape_sign == 1.0
    a = len(np.unique(CFG._beams.w_cand))
    np.testing.assert_array_equal(live._beams.v_escape, np.repeat([CFG.v_max, 0.5 * CFG.v_max], a))
    assert live != CFG and "liveness='escape'" in repr(live) and "liveness" not in repr(CFG)
    stop_last = cblf_jit.P_STOP_LAST
    assert live._kernel_args[0][stop_last] == 1.0 and CFG._kernel_args[0][stop_last] == 0.0  # stop_last: escape only
    assert "keep_r_safe=True" in repr(CBLFConfig(keep_r_safe=True))


def test_keep_r_safe_widens_a_moving_actions_first_step_only():
    """A side wall 0.21 m away: the paper's screen lets the robot drive along it (its first disk
    is 0.127 m + 0.022 m), keep_r_safe asks 0.2 m + 0.022 m and stops it; the stop is the same."""
    cfg = CBLFConfig(horizon_steps=5, obstacle_speed=0.22)
    keep = dataclasses.replace(cfg, keep_r_safe=True)
    ranges = wall_left(cfg, 0.21)
    assert safety_value(ranges, 0.22, 0.0, cfg) >= 0 > safety_value(ranges, 0.22, 0.0, keep)
    assert safety_value(ranges, 0.0, 1.0, cfg) == safety_value(ranges, 0.0, 1.0, keep)
    assert -0.02 < safety_value(ranges, 0.22, 0.0, keep) < 0.21 - 0.222  # its first disk pokes 12 - 20 mm into the wall


# --- beam order: any order, any wrapping, the same screen ------------------------------------------
TWO_PI = 2 * np.pi
CCW36 = tuple(np.arange(36) * TWO_PI / 36)
"""A common 360-degree layout: beam 0 straight ahead, then counter-clockwise, 10 degrees apart."""


def wall_at(angles, bearing: float, dist: float, r_max: float = 3.5) -> np.ndarray:
    """Ranges along ``angles`` (any order) of a straight wall perpendicular to ``bearing`` at ``dist``."""
    cos = np.cos(np.asarray(angles) - bearing)
    return np.minimum(np.where(cos > 1e-12, dist / np.where(cos > 1e-12, cos, 1.0), np.inf), r_max)


@pytest.mark.parametrize("n, fov", [(36, np.pi), (37, np.pi), (24, np.pi), (1, 0.1), (20, 1.5 * np.pi), (5, 6.0)])
def test_default_layout_below_2pi_is_irsims_bitwise(n, fov):
    """The default layout (coop_nav's, which the trained models and results depend on) is
    exactly ``linspace(-fov/2, fov/2, n)``, and from_specs, which now passes the LiDAR's own
    angles, builds the very same config as n_beams and fov did."""
    cfg = CBLFConfig(n_beams=n, fov=fov)
    want = np.zeros(1) if n == 1 else np.linspace(-fov / 2, fov / 2, n)
    assert cfg.angles.tobytes() == want.tobytes() and cfg._beams.perm is None
    lidar = LidarSpec(n_beams=n, fov=fov)
    assert cfg.angles.tobytes() == lidar.angles.tobytes()
    assert CBLFConfig.from_specs(RobotSpec(), lidar, 0.1, obstacle_speed=0.0) == cfg


@pytest.mark.parametrize("n", [4, 8, 35, 36, 360])
def test_360_default_layout_has_no_duplicate_beam(n):
    """fov = 2 pi: n distinct directions 2 pi / n apart, from -pi (straight behind) counter-clockwise;
    no beam at +pi (ir-sim's linspace(-pi, pi, n) has one at both)."""
    cfg = CBLFConfig(n_beams=n, fov=TWO_PI)
    a = cfg.angles
    assert a[0] == -np.pi and np.all(a < np.pi)
    directions = np.round((a + np.pi) / (TWO_PI / n)).astype(int) % n
    assert sorted(directions) == list(range(n))  # every direction once
    np.testing.assert_allclose(np.diff(a), TWO_PI / n, rtol=0, atol=1e-12)
    assert cfg._beams.cos_half_gap.min() == pytest.approx(math.cos(np.pi / n))  # no empty wedge
    assert "(360)" in repr(cfg)


def test_from_specs_reads_a_360_lidar_along_its_own_angles():
    """A LiDAR spec with ir-sim's 2 pi layout (a beam at -pi and at +pi) keeps its own angles:
    the screen reads its scan exactly as before (no shift by the new default layout)."""
    lidar = LidarSpec(n_beams=24, fov=TWO_PI)
    cfg = CBLFConfig.from_specs(RobotSpec(), lidar, 0.1)
    assert cfg.angles.tobytes() == lidar.angles.tobytes() and cfg.fov == TWO_PI
    assert CBLFConfig.from_specs(RobotSpec(), lidar, 0.1, n_beams=24).angles[-1] < np.pi  # overridden: default layout


def permuted_angles(angles: np.ndarray, perm: np.ndarray, style: str, shifts: np.ndarray) -> np.ndarray:
    """``angles[perm]``, written as ``style``: as is, wrapped into (-pi, pi], into [0, 2 pi), or shifted by 2 pi k."""
    a = angles[perm]
    if style == "(-pi, pi]":
        return np.where(a <= -np.pi, a + TWO_PI, np.where(a > np.pi, a - TWO_PI, a))
    if style == "[0, 2 pi)":
        return np.mod(a, TWO_PI)
    if style == "2 pi k":
        return a + TWO_PI * shifts
    return a


@st.composite
def permuted_cases(draw):
    n = draw(st.integers(1, 40))
    fov = draw(st.sampled_from([np.pi, TWO_PI, np.pi / 2, 1.5 * np.pi, 0.3]))
    cfg = CBLFConfig(n_beams=n, fov=fov, horizon_steps=draw(st.integers(1, 12)), v_min=draw(st.sampled_from([0.0, -0.2])),
                     r_safe=draw(st.floats(0.105, 0.5)), obstacle_speed=draw(st.sampled_from([0.0, 0.22])),
                     keep_r_safe=draw(st.booleans()), liveness=draw(st.sampled_from(["none", "escape"])),
                     stop_last=draw(st.booleans()))
    # rewrapped angles of a scan whose beam gap equals its blind cone (2 beams over 180 deg) have no
    # one blind cone: there, and only there, another order may put it elsewhere
    tie = n > 1 and fov < TWO_PI - 1e-9 and abs(fov / (n - 1) - (TWO_PI - fov)) < 1e-6
    perm = np.array(draw(st.permutations(range(n))))
    style = draw(st.sampled_from(["as is", "(-pi, pi]", "[0, 2 pi)", "2 pi k"]))
    shifts = np.array(draw(st.lists(st.integers(-2, 2), min_size=n, max_size=n)))
    rows = draw(st.integers(1, 4))
    scans = np.array(draw(st.lists(st.lists(st.floats(0.0, cfg.r_max) | st.just(math.nan), min_size=n, max_size=n),
                                   min_size=rows, max_size=rows)))
    v = np.array(draw(st.lists(st.floats(-0.3, 0.3), min_size=rows, max_size=rows)))
    w = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=rows, max_size=rows)))
    return cfg, tie, perm, style, shifts, scans, v, w


@given(case=permuted_cases())
@SETTINGS
def test_screen_is_the_same_for_permuted_beams_and_scan(case):
    """beam_angles and the scan permuted together (any permutation), wrapped or not: the same
    decisions. A pure permutation gives bitwise the same result; a rewrapped angle differs in its
    last bits, so there the executed action must be an equally good one: feasible iff the
    original's is, and as near to the nominal action (or the fallback toward an equally open beam)."""
    from hypothesis import assume

    cfg, tie, perm, style, shifts, scans, v, w = case
    assume(style == "as is" or not tie)
    angles = permuted_angles(cfg.angles, perm, style, shifts)
    other = dataclasses.replace(cfg, beam_angles=tuple(angles), n_beams=None, fov=cfg.fov)
    assert other.n_beams == cfg.n_beams and other._beams.wraps == cfg._beams.wraps
    got = screen(scans[:, perm], v, w, other)
    want = screen(scans, v, w, cfg)
    if style == "as is":
        for g, x in zip(got, want):
            assert np.asarray(g).tobytes() == np.asarray(x).tobytes()
        np.testing.assert_array_equal(safety_value(scans[:, perm], v, w, other), safety_value(scans, v, w, cfg))
        return
    h_nom = safety_value(scans, np.clip(v, cfg.v_min, cfg.v_max), np.clip(w, cfg.w_min, cfg.w_max), cfg)
    np.testing.assert_allclose(safety_value(scans[:, perm], v, w, other), safety_value(scans, v, w, cfg), rtol=0, atol=1e-9)
    v_s, w_s, intervened, h = got
    clear = np.abs(h_nom) > 1e-9
    np.testing.assert_array_equal(intervened[clear], want[2][clear])
    h_in_cfg = safety_value(scans, v_s, w_s, cfg)  # the permuted screen's choice, judged by the original
    np.testing.assert_allclose(h_in_cfg, h, rtol=0, atol=1e-9)
    v0, w0 = np.clip(v, cfg.v_min, cfg.v_max), np.clip(w, cfg.w_min, cfg.w_max)
    for i in np.flatnonzero(clear & intervened):
        if want[3][i] >= 1e-9:  # the original found a feasible candidate: so must this one, as near
            assert h[i] >= -1e-9
            assert distance(v_s[i], w_s[i], v0[i], w0[i], cfg) == pytest.approx(
                distance(want[0][i], want[1][i], v0[i], w0[i], cfg), abs=1e-9)
        elif h[i] < -1e-9 and want[3][i] < -1e-9:  # both stopped: each turns toward a beam, v the same
            assert v_s[i] == want[0][i]


def test_permuted_fallback_turns_toward_the_same_open_beam():
    """Blocked all round but one side beam: the fallback turns toward it whatever the order."""
    cfg = CBLFConfig(n_beams=36, fov=np.pi)
    ranges = np.full(36, 0.15)
    ranges[2:6] = 3.5  # -80 to -65 deg: to the right
    rng = np.random.default_rng(0)
    for _ in range(5):
        perm = rng.permutation(36)
        other = CBLFConfig(beam_angles=tuple(cfg.angles[perm]), fov=np.pi)
        assert other._beams.perm is not None and not np.array_equal(other._beams.perm, np.arange(36))
        assert screen(ranges[perm], 0.22, 0.0, other) == screen(ranges, 0.22, 0.0, cfg)
    v, w, intervened, _ = screen(ranges, 0.22, 0.0, cfg)
    assert intervened and v == 0.0 and w < -1.0


@pytest.mark.parametrize("style", ["[0, 2 pi)", "(-pi, pi]", "clockwise"])
def test_360_layouts_in_any_convention_screen_alike(style):
    """Beam 0 ahead and counter-clockwise in [0, 2 pi) or wrapped into (-pi, pi], or clockwise:
    36 beams evenly round the turn make a 360-degree scan by default, and a wall straight ahead
    (ranges in the layout's own order) stops the robot exactly as in the default 360 layout."""
    ccw = np.array(CCW36)
    angles = {"[0, 2 pi)": ccw, "(-pi, pi]": np.where(ccw > np.pi, ccw - TWO_PI, ccw), "clockwise": -ccw}[style]
    cfg = CBLFConfig(beam_angles=tuple(angles))
    assert cfg.fov == TWO_PI and "(360)" in repr(cfg)
    ref = CBLFConfig(n_beams=36, fov=TWO_PI)
    for dist, v in [(0.25, 0.22), (0.6, 0.22), (0.3, 0.05), (3.0, 0.22)]:
        assert safety_value(wall_at(angles, 0.0, dist), v, 0.0, cfg) == pytest.approx(
            safety_value(wall_at(ref.angles, 0.0, dist), v, 0.0, ref), abs=1e-12)
    left_wall = wall_at(angles, np.pi / 2, 0.25)
    v_s, w_s, intervened, _ = screen(left_wall, 0.22, 2.0, cfg)  # turning left into a wall on the left
    assert intervened and (v_s, w_s) != (0.22, 2.0)
    assert not screen(left_wall, 0.22, -1.0, cfg)[2]  # turning right, away from it: free


def test_fallback_of_a_0_to_2pi_layout_turns_the_short_way():
    """Beam angles in [0, 2 pi): the open beams at 290 to 310 deg are some 60 deg to the right, so
    the fallback turns right (w < 0), not 300 deg to the left."""
    cfg = CBLFConfig(beam_angles=CCW36)
    ranges = np.full(36, 0.15)
    ranges[29:32] = 3.5  # 290, 300, 310 deg
    v, w, intervened, _ = screen(ranges, 0.22, 0.0, cfg)
    turns = [2 * math.radians(d - 360) / cfg.horizon for d in (290, 300, 310)]
    assert intervened and v == 0.0 and w < 0 and any(w == pytest.approx(t, abs=1e-12) for t in turns)


def test_beam_angles_need_no_wrapping():
    cfg = CBLFConfig(beam_angles=(-4.0, 4.0))  # 130.8 and 229.2 deg: behind, both sides
    np.testing.assert_allclose(np.sort(np.mod(cfg._beams.phi, TWO_PI)), np.sort(np.mod([-4.0, 4.0], TWO_PI)))
    assert cfg.fov == pytest.approx(8.0 - TWO_PI) and cfg.angles.tolist() == [-4.0, 4.0]
    with pytest.raises(ValueError, match=r"CBLFConfig\.fov: must lie in"):
        CBLFConfig(beam_angles=(-4.0, 4.0), fov=1.0)


# --- the wiring check -------------------------------------------------------------------------------
@pytest.mark.parametrize("bearing", [0.0, np.pi / 2, -2.0, np.pi])
def test_check_wiring_passes_a_correctly_wired_scan(bearing):
    cfg = CBLFConfig(beam_angles=CCW36)
    assert cfg.check_wiring(wall_at(CCW36, bearing, 0.5), bearing) <= math.radians(5) + 1e-12
    front = CBLFConfig()  # 180 degrees, right to left
    if abs(bearing) <= np.pi / 2:
        assert front.check_wiring(wall_at(front.angles, bearing, 0.5), bearing) <= math.radians(180 / 35 / 2) + 1e-12


def test_check_wiring_catches_a_mis_wired_scan():
    """The reported failure: a 360-degree LiDAR with beam 0 ahead, counter-clockwise, given to
    CBLFConfig(n_beams=36, fov=2 pi), which reads beam 0 as straight behind."""
    wrong = CBLFConfig(n_beams=36, fov=TWO_PI)
    scan = wall_at(CCW36, 0.0, 0.5)  # the env's scan: the wall ahead, in the env's order
    with pytest.raises(ValueError, match=r"beam 0, which beam_angles put at -180\.0 deg, but the obstacle is at 0\.0 deg"):
        wrong.check_wiring(scan, 0.0)
    with pytest.raises(ValueError, match=r"pass your LiDAR's angles as CBLFConfig\(beam_angles=\.\.\.\)"):
        wrong.check_wiring(scan, 0.0)
    mirrored = CBLFConfig(beam_angles=tuple(-np.array(CCW36)))  # clockwise for counter-clockwise
    assert mirrored.check_wiring(scan, 0.0) == pytest.approx(0.0, abs=1e-12)  # ahead cannot tell a mirror
    with pytest.raises(ValueError, match=r"beam_angles put at -90\.0 deg"):
        mirrored.check_wiring(wall_at(CCW36, np.pi / 2, 0.5), np.pi / 2)  # the left can


def test_check_wiring_says_when_the_scan_cannot_tell():
    cfg = CBLFConfig()
    with pytest.raises(ValueError, match="no nearest obstacle"):
        cfg.check_wiring(np.full(36, 3.5), 0.0)
    with pytest.raises(ValueError, match="no nearest obstacle"):
        cfg.check_wiring(np.full(36, 1.0), 0.0)
    with pytest.raises(ValueError, match="blind cone"):
        cfg.check_wiring(wall_at(cfg.angles, np.pi, 0.5), np.pi)
    with pytest.raises(ValueError, match="expected one scan of 36 ranges"):
        cfg.check_wiring(np.ones(35), 0.0)


@pytest.mark.parametrize("angles", [(-0.75 * np.pi, 0.75 * np.pi), (0.75 * np.pi, 1.25 * np.pi), (1.25 * np.pi, 0.75 * np.pi)])
def test_the_blind_cone_is_the_gap_fov_leaves(angles):
    """Two beams at +-135 deg over 270 degrees, written in any way: the blind cone is the 90
    degrees behind (the gap that fov = 3 pi / 2 leaves), not the 270 degrees in front."""
    cfg = CBLFConfig(beam_angles=angles, fov=1.5 * np.pi)
    assert cfg._beams.phi[-1] - cfg._beams.phi[0] == pytest.approx(1.5 * np.pi)
    with pytest.raises(ValueError, match="blind cone"):
        cfg.check_wiring(np.array([0.5, 3.5]), np.pi)
    left = np.where(np.isclose(cfg.angles, 0.75 * np.pi), 0.5, 3.5)  # something at 135 deg: its beam is short
    assert cfg.check_wiring(left, 0.75 * np.pi) < 1e-12


@pytest.mark.parametrize("lidar", [{"offset": (0.05, 0.0, 0.0)}, {"range_std": 0.02}])
def test_off_centre_or_noisy_lidar_warns_that_the_guarantee_needs_a_margin(lidar):
    from gbsrl_sb3.safety.cblf import CBLFWiringWarning

    with pytest.warns(CBLFWiringWarning, match="add a margin to r_safe"):
        CBLFConfig.from_specs(RobotSpec(), LidarSpec(**lidar), 0.1)


@pytest.mark.skipif(not cblf_jit.AVAILABLE, reason="numba does not import here")
@given(angles=st.lists(st.floats(0.0, 2 * np.pi - 1e-6), min_size=1, max_size=40),
       x=st.lists(st.floats(0.0, 2 * np.pi, exclude_max=True), min_size=1, max_size=20), repeat=st.booleans())
@SETTINGS
def test_compiled_wedge_lookup_is_searchsorted(angles, x, repeat):
    """The compiled loop finds a centre's wedge as numpy's searchsorted does, for beams at any
    sorted angles (uneven, repeated, one beam) and any bearing, the beam angles themselves included."""
    phi_rel = np.sort(np.array([0.0, *angles]))  # angles from the first beam
    if repeat:
        phi_rel = np.sort(np.concatenate([phi_rel, phi_rel[: len(phi_rel) // 2]]))
    n_b = len(phi_rel)
    inv_gap = (n_b - 1) / phi_rel[-1] if n_b > 1 and phi_rel[-1] > 0 else 0.0
    for b in [*x, *phi_rel]:
        assert cblf_jit._wedge_of(b, phi_rel, inv_gap) == np.searchsorted(phi_rel, b, side="right") - 1
