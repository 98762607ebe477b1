"""The screen in a jam (issues 31 and 27): a scripted jam of three robots in a corridor mouth,
built with envs.coop_nav_v0 on a fixed layout and screened by CBLFVecEnvWrapper; the liveness
layer (gbsrl_sb3.safety.liveness) on its own and behind both wrappers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from envs import coop_nav_v0
from gbsrl_sb3.safety import cblf_jit
from gbsrl_sb3.safety.cblf import CBLFConfig, safety_value
from gbsrl_sb3.safety.liveness import Liveness
from gbsrl_sb3.safety.wrappers import CBLFActionWrapper, CBLFVecEnvWrapper
from gbsrl_sb3.vec_env import make_vec_env

CORRIDOR = [  # a wall across a 5 x 3 m world at x in [2, 3], with a corridor 0.8 m wide at y in [1.1, 1.9]
    {"shape": "rectangle", "name": "south", "center": [2.5, 0.55], "length": 1.0, "width": 1.1},
    {"shape": "rectangle", "name": "north", "center": [2.5, 2.45], "length": 1.0, "width": 1.1},
]
JAM = [  # one robot from the west, two from the east: they meet in the corridor's west mouth
    {"start": [1.2, 1.5, 0.0], "goal": [4.5, 1.5]},
    {"start": [3.8, 1.4, np.pi], "goal": [0.5, 1.3]},
    {"start": [4.3, 1.7, np.pi], "goal": [0.5, 1.8]},
]


def jam_env(t_max: int = 400):
    """The jam's world: fixed starts and goals, the corridor's walls, no boundary walls."""
    return coop_nav_v0.parallel_env("random", layout="fixed", n_agents=len(JAM), width=5.0, height=3.0,
                                    boundary_walls=False, fixed={"robots": JAM, "obstacles": CORRIDOR}, t_max=t_max,
                                    arrival_distance=0.3)


def goal_seeking(venv: CBLFVecEnvWrapper, obs: np.ndarray) -> np.ndarray:
    """The scripted policy: full speed, turning toward the goal (3 x its bearing, saturated); it
    never yields, as the trained policy in a jam."""
    world = venv.get_attr("layout", indices=[0])[0]
    bearing = world.split(obs).nodes[:, 0, world.goal_slice][:, 2].astype(np.float64) * np.pi  # [rows] robot frame
    return np.stack([np.ones_like(bearing), np.clip(3.0 * bearing / 2.84, -1.0, 1.0)], axis=-1).astype(np.float32)


def run_jam(steps: int = 400, **screen: object) -> tuple[CBLFVecEnvWrapper, list[dict], list[float]]:
    """The jam under the screen of ``zoo/ours.yml`` (horizon 5) and ``screen``, one episode.

    :return: the wrapper, the last infos, and for every unverified robot-step the shortest range
        of the scan the screen read
    """
    venv = CBLFVecEnvWrapper(make_vec_env(jam_env, 1, seed=0), CBLFConfig.from_env(jam_env(), horizon_steps=5, **screen))
    obs = venv.reset()
    near = []
    for _ in range(steps):
        scans = venv.scan_fn(obs, None)
        obs, _, dones, infos = venv.step(goal_seeking(venv, obs))
        for i, info in enumerate(infos):
            assert info["cblf_unverified"] == (info["cblf_h"] < 0.0)
            assert not info["collided"]
            if info["cblf_unverified"] and not info["arrived"]:
                near.append(float(scans[i].min()))
        if dones[0]:
            break
    return venv, infos, near


def test_the_paper_screen_cannot_verify_every_step_of_a_jam():
    """Issue 31, the paper's screen (the default, ``liveness="none"``, ``keep_r_safe=False``): robots
    that squeeze past a robot the screen has stopped come nearer its centre than r_safe, so its
    stop is not verified (h < 0) for a few steps. The one-step reach of a neighbour (robot_radius +
    obstacle_speed dt) is never entered: no collision. The counter and the info key see every
    such step. This is what the fix below (keep_r_safe with the liveness layer) removes."""
    venv, infos, near = run_jam()
    assert infos[0]["outcome"] == "success"
    assert venv.n_unverified == len(near) > 0 and venv.n_escapes == 0
    cfg = venv.config
    assert all(cfg.robot_radius + cfg.obstacle_speed * cfg.dt <= d < cfg.r_safe for d in near)


def test_the_fix_verifies_every_step_of_the_jam_and_clears_it():
    """Issues 31 and 27 part 1: with ``keep_r_safe`` no robot passes another nearer than r_safe plus
    a neighbour's one-step reach, so every stop stays verified (0 unverified steps); the jam that
    this makes one lane wide is cleared by the liveness layer's escapes (every robot arrives)."""
    venv, infos, near = run_jam(liveness="escape", keep_r_safe=True)
    assert infos[0]["outcome"] == "success"
    assert venv.n_unverified == 0 and near == [] and venv.n_escapes > 0


def test_the_zoo_screen_keeps_the_one_step_reach_in_every_unverified_step():
    """Issue 31's stated bound for ``zoo/ours.yml``'s screen (liveness, no keep_r_safe): the jam
    clears, and a stop that is not verified at r_safe still has nothing within a neighbour's
    one-step reach (robot_radius + obstacle_speed dt) of its centre."""
    venv, infos, near = run_jam(liveness="escape")
    assert infos[0]["outcome"] == "success"
    cfg = venv.config
    assert all(cfg.robot_radius + cfg.obstacle_speed * cfg.dt <= d < cfg.r_safe for d in near)


def test_keep_r_safe_alone_verifies_every_step_but_deadlocks():
    """Why the fix needs both: keep_r_safe alone keeps every step verified, and the three robots
    stand in the corridor's mouth until the episode times out."""
    venv, infos, _ = run_jam(keep_r_safe=True)
    assert infos[0]["outcome"] == "timeout" and not all(info["arrived"] for info in infos)
    assert venv.n_unverified == 0 and venv.n_escapes == 0


@pytest.mark.parametrize("steps", [1, 5])
def test_the_counters_start_at_zero_and_count_rows(steps):
    venv = CBLFVecEnvWrapper(make_vec_env(jam_env, 2, seed=0))
    assert venv.n_unverified == 0
    obs = venv.reset()
    for _ in range(steps):
        obs, _, _, infos = venv.step(goal_seeking(venv, obs))
    assert venv.n_steps == 6 * steps and 0 <= venv.n_unverified <= venv.n_steps
    assert all(isinstance(info["cblf_unverified"], bool) for info in infos)


def test_until_a_row_stalls_the_screen_is_the_papers_bitwise():
    """liveness="escape" with stop_last=False changes nothing before a stall: with stalls out of
    reach the jam runs as under the paper's screen, step for step. (stop_last, the default, lets
    every robot try the escape speeds before it is stopped.)"""
    paper, _, _ = run_jam(steps=120)
    never, _, _ = run_jam(steps=120, liveness="escape", stall_steps=10**6, stop_last=False)
    assert never.n_escapes == 0
    np.testing.assert_array_equal(paper._obs, never._obs)
    assert (paper.n_interventions, paper.n_unverified) == (never.n_interventions, never.n_unverified)


# --- the liveness state on its own -------------------------------------------------------------
LIVE = CBLFConfig(horizon_steps=5, liveness="escape")


def stuck(live: Liveness, steps: int, rows: np.ndarray | None = None) -> list[np.ndarray]:
    """``steps`` steps of rows the screen stops (intervened, v = 0, a turn); the stalls of each."""
    n = live.rows if rows is None else len(rows)
    out = []
    for _ in range(steps):
        _, _, turn, esc = live.plan(np.full(n, 0.22), np.zeros(n), rows)
        out.append(live.update(np.zeros(n), np.where(esc, turn, 1.0), np.ones(n, dtype=bool), esc, rows))
    return out


def test_a_row_stopped_for_stall_steps_escapes_for_escape_steps():
    live = Liveness(LIVE, 3)
    stalls = stuck(live, LIVE.stall_steps)
    assert not any(s.any() for s in stalls[:-1]) and stalls[-1].all() and live.n_escapes == 3
    v, w, turn, esc = live.plan(np.array([0.22, 0.1, 0.0]), np.array([2.0, -2.0, 0.0]))
    assert esc.all() and np.all(v == LIVE.escape_speed * LIVE.v_max)
    assert np.all(turn == -LIVE.escape_turn)  # the fallback turns right, the same way every step
    assert np.all(w == -LIVE.escape_turn)  # toward the heading escape_angle to the right (clipped)
    for _ in range(LIVE.escape_steps - 1):
        live.update(v, w, np.ones(3, dtype=bool), esc)
        v, w, turn, esc = live.plan(v, w)
        assert esc.all() and np.all(turn == -LIVE.escape_turn)
    live.update(v, w, np.ones(3, dtype=bool), esc)
    v, w, turn, esc = live.plan(np.full(3, 0.2), np.full(3, 0.5))  # held for escape_steps, then the policy's again
    assert not esc.any() and np.all(v == 0.2) and np.all(w == 0.5) and np.isnan(turn).all()


def test_the_escape_turns_toward_its_heading_and_never_reverses():
    cfg = dataclasses.replace(LIVE, v_min=-0.2, escape_side="left", escape_angle=0.3)
    live = Liveness(cfg, 1)
    stuck(live, cfg.stall_steps)
    v, w, _, esc = live.plan(np.array([-0.2]), np.array([0.0]))
    assert esc[0] and v[0] > 0  # forward, never into the blind cone behind
    assert w[0] == pytest.approx(2 * 0.3 / cfg.horizon)  # the screen's alignment: the chord along the target
    live.update(v, np.array([0.3 / cfg.dt]), np.array([True]), esc)  # turned by exactly 0.3 rad in one step
    assert live.plan(v, w)[1][0] == pytest.approx(0.0, abs=1e-12)


def test_the_open_side_is_the_left_only_where_the_left_half_is_clearly_more_open():
    """``escape_side="open"``: hand-made scans (36 beams over the front 180 degrees): a doorway on
    the left (long ranges there, a wall 0.3 m away on the right) turns left; the mirror image, an
    open scan and one only slightly more open on the left keep the convention's right."""
    cfg = dataclasses.replace(LIVE, escape_side="open")
    left = cfg.angles > 0  # [36]
    door_left = np.where(left, 3.0, 0.3)
    slightly = np.where(left, 1.4, 1.0)  # 1.4 < 1.5 x 1.0
    scans = np.stack([door_left, door_left[::-1], np.full(36, 3.5), slightly])
    assert cfg.escape_signs(scans).tolist() == [1.0, -1.0, -1.0, -1.0]
    assert CBLFConfig(escape_side="left").escape_signs(scans).tolist() == [1.0] * 4
    assert LIVE.escape_signs(scans).tolist() == [-1.0] * 4


def test_an_open_side_escape_turns_toward_the_open_half_and_holds_it():
    """Two rows stall together, one with a doorway on its left and one on its right: the first
    escapes to the left (its fallback turns left, its heading target escape_angle to the left), the
    second to the right, each for its whole escape; without the scans the state says what it needs."""
    cfg = dataclasses.replace(LIVE, escape_side="open")
    left = cfg.angles > 0
    scans = np.stack([np.where(left, 3.0, 0.3), np.where(left, 0.3, 3.0)])  # [2, 36]
    live = Liveness(cfg, 2)
    for _ in range(cfg.stall_steps):
        _, _, turn, esc = live.plan(np.full(2, 0.22), np.zeros(2))
        stalled = live.update(np.zeros(2), np.zeros(2), np.ones(2, dtype=bool), esc, scans=lambda k: scans[k])
    assert stalled.all() and live.sign.tolist() == [1.0, -1.0]
    np.testing.assert_allclose(live.target, [cfg.escape_angle, -cfg.escape_angle])
    for _ in range(cfg.escape_steps):
        _, _, turn, esc = live.plan(np.zeros(2), np.zeros(2))
        assert esc.all() and turn.tolist() == [cfg.escape_turn, -cfg.escape_turn]
        live.update(np.zeros(2), np.zeros(2), np.ones(2, dtype=bool), esc, scans=lambda k: scans[k])
    fresh = Liveness(cfg, 1)
    with pytest.raises(ValueError, match="escape_side='open' needs the stalled rows' scans"):
        stuck(fresh, cfg.stall_steps)


def test_progress_or_an_unscreened_step_is_no_stall():
    live = Liveness(LIVE, 2)
    for _ in range(5 * LIVE.stall_steps):  # screened, but moving at full speed; not screened, standing still
        live.plan(np.zeros(2), np.zeros(2))
        assert not live.update(np.array([0.22, 0.0]), np.zeros(2), np.array([True, False]), np.zeros(2, dtype=bool)).any()
    passes = np.zeros(2, dtype=bool)
    for _ in range(3):
        live.update(np.zeros(2), np.zeros(2), passes, passes)  # a step the policy's action passes: a new run
        assert not any(s.any() for s in stuck(live, LIVE.stall_steps - 1))
    assert live.n_escapes == 0 and stuck(live, 1)[0].all()


def test_since_progress_counts_screened_steps_between_passed_ones():
    """A robot that stands and turns, its action screened every other step (the policy turns it
    one way, the screen back): in a row that is no stall, ever; counted since the last progress it
    stalls at its stall_steps-th screened step. Progress, on a screened step or not, starts afresh."""
    since = dataclasses.replace(LIVE, stall_count="since_progress")
    zeros, turn = np.zeros(1), np.ones(1)
    for cfg, stalls_at in ((LIVE, None), (since, 2 * LIVE.stall_steps - 2)):
        live, first = Liveness(cfg, 1), None
        for t in range(6 * LIVE.stall_steps):
            _, _, _, esc = live.plan(zeros, zeros)
            if live.update(zeros, (-1) ** t * turn, np.array([t % 2 == 0]), esc).any() and first is None:
                first = t
        assert first == stalls_at
    live = Liveness(since, 1)
    for t in range(4 * LIVE.stall_steps):  # screened every other step, moving 0.022 m on the others
        _, _, _, esc = live.plan(zeros, zeros)
        screened = t % 2 == 0
        assert not live.update(np.full(1, 0.0 if screened else 0.22), zeros, np.array([screened]), esc).any()
    assert live.n_escapes == 0


def test_rows_subsets_and_resets():
    whole, parts = Liveness(LIVE, 4), Liveness(LIVE, 4)
    stuck(whole, LIVE.stall_steps)
    stuck(parts, LIVE.stall_steps, np.array([0, 1]))
    stuck(parts, LIVE.stall_steps, np.array([3, 2]))
    for name in Liveness.STATE:
        np.testing.assert_array_equal(getattr(whole, name), getattr(parts, name))
    whole.reset(np.array([False, True, False, True]))
    assert list(whole.escaping) == [True, False, True, False] and not whole.pose[[1, 3]].any()
    grown = whole.resized(6)
    assert grown.rows == 6 and list(grown.escaping) == [True, False, True, False, False, False] and grown.n_escapes == 4
    with pytest.raises(ValueError, match="would drop"):
        whole.resized(3)
    whole.reset()
    assert not whole.escaping.any() and whole.n_escapes == 4
    with pytest.raises(ValueError, match="liveness is 'none'"):
        Liveness(CBLFConfig(), 1)


# --- the liveness layer behind the wrappers ------------------------------------------------------
MAPS = {"scan_fn": lambda obs, infos: scan_of(obs), "to_unicycle": lambda a: jam_env().robot.to_unicycle(a),
        "from_unicycle": lambda v, w: jam_env().robot.from_unicycle(v, w)}
"""The maps a user would pass: the wrappers then screen with them instead of the fused compiled call."""


def scan_of(obs: np.ndarray) -> np.ndarray:
    lay = jam_env().layout
    return lay.split(np.asarray(obs)).nodes[..., 0, lay.lidar_slice] * 3.5


@pytest.mark.parametrize("fused", [True, False])
def test_the_vec_wrapper_escapes_and_starts_a_world_afresh(fused):
    """The jam under the liveness layer, two worlds: stalled rows escape (flagged in the info,
    counted as intervened), nothing collides, and the rows of a world that ends start afresh."""
    cfg = CBLFConfig.from_env(jam_env(), horizon_steps=5, liveness="escape")
    venv = CBLFVecEnvWrapper(make_vec_env(lambda: jam_env(t_max=120), 2, seed=0), cfg, **({} if fused else MAPS))
    assert (venv._screen_obs is not None) == (fused and cblf_jit.AVAILABLE)
    obs = venv.reset()
    escaped = np.zeros(6, dtype=bool)
    for t in range(120):
        obs, _, dones, infos = venv.step(goal_seeking(venv, obs))
        esc = np.array([info["cblf_escape"] for info in infos])
        escaped |= esc
        assert np.all(venv.last_intervened[esc]) and not any(info["collided"] for info in infos)
        if t < cfg.stall_steps:
            assert not esc.any()
    assert dones.all() and escaped.any() and venv.n_escapes >= escaped.sum()
    assert not venv.liveness.escaping.any() and not venv.liveness.pose.any()  # the worlds ended: every row afresh


def test_fused_and_mapped_liveness_execute_the_same_actions():
    cfg = CBLFConfig.from_env(jam_env(), horizon_steps=5, liveness="escape")
    runs = []
    for maps in ({}, MAPS):
        venv = CBLFVecEnvWrapper(make_vec_env(jam_env, 1, seed=0), cfg, **maps)
        obs, seen = venv.reset(), []
        for _ in range(150):
            obs, _, _, _ = venv.step(goal_seeking(venv, obs))
            seen.append(obs.copy())
        runs.append((np.stack(seen), venv.n_escapes))
    assert runs[0][1] > 0
    np.testing.assert_array_equal(runs[0][0], runs[1][0])


def pocket_env():
    """One robot 0.25 m from the walls of a dead end (ahead, left, right): it can only turn in place."""
    walls = [{"shape": "rectangle", "name": "end", "center": [1.35, 1.5], "length": 0.2, "width": 0.9},
             {"shape": "rectangle", "name": "south", "center": [0.9, 1.15], "length": 1.1, "width": 0.2},
             {"shape": "rectangle", "name": "north", "center": [0.9, 1.85], "length": 1.1, "width": 0.2}]
    return coop_nav_v0.single_robot_env("random", layout="fixed", n_agents=1, width=4.0, height=3.0, t_max=200,
                                        fixed={"robots": [{"start": [1.0, 1.5, 0.0], "goal": [3.0, 1.5]}], "obstacles": walls})


def test_the_action_wrapper_escapes_a_dead_end():
    """Full speed ahead into a dead end, the fallback turning as the policy asks (not at all): the
    paper's screen stops the robot for good; the liveness layer's escape turns it round, always to
    the right (with ``escape_side="open"`` too: the dead end is as closed on both sides), and it
    drives out. Every step verified."""
    for liveness, side in (("none", "right"), ("escape", "right"), ("escape", "open")):
        env = CBLFActionWrapper(pocket_env(), CBLFConfig.from_env(pocket_env(), horizon_steps=5, fallback_turn="nominal",
                                                                  liveness=liveness, escape_side=side))
        env.reset(seed=0)
        flags = []
        for _ in range(60):
            _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
            assert info["cblf_h"] >= 0
            flags.append(info.get("cblf_escape", False))
        x = env.unwrapped.par_env.pose[0, 0]
        if liveness == "none":
            assert x == pytest.approx(1.0) and env.n_escapes == 0 and "cblf_escape" not in info
        else:
            assert not any(flags[: env.config.stall_steps]) and flags[env.config.stall_steps] and env.n_escapes >= 1
            assert x < 0.9  # out of the dead end, backwards from where it faced
            assert env.liveness.sign[0] == -1.0  # to the right
            env.reset(seed=0)
            assert not env.liveness.escaping.any()


DEPLOYED = dict(escape_side="open", r_safe=0.15, stall_count="since_progress", fallback_turn="nominal")
"""The screen the shipped models are deployed with, over zoo/ours.yml's (docs/evaluation.md)."""


@pytest.mark.parametrize("scenario, screen", [
    ("swap", {}), ("corridor", {}), ("door", dict(escape_side="open")), ("corridor", dict(escape_side="open")),
    ("door", dict(escape_side="open", r_safe=0.15)), ("corridor", dict(escape_side="open", r_safe=0.15)),
    ("door", DEPLOYED), ("dense", DEPLOYED)])
def test_no_collision_with_liveness_under_a_policy_that_never_yields(scenario, screen):
    """The escape is a nominal action the same screen checks: robots that drive at their goals at
    full speed, never yielding, do not collide with the liveness layer on, whichever side it
    escapes to, however its stalls are counted, whichever way its fallback turns, and with the
    smaller safety radius the shipped models are deployed with (0.15 m: the footprint's check does
    not read it); every executed action is verified (h >= 0) or the fallback stop."""
    fn = lambda: coop_nav_v0.parallel_env(scenario, t_max=150)  # noqa: E731
    venv = CBLFVecEnvWrapper(make_vec_env(fn, 4, seed=0),
                             CBLFConfig.from_env(fn(), horizon_steps=5, liveness="escape", **screen))
    obs = venv.reset()
    for _ in range(450):
        scans = venv.scan_fn(obs, None)
        actions = goal_seeking(venv, obs)
        obs, _, _, infos = venv.step(actions)
        assert not any(info["collided"] for info in infos)
        stopped = venv.last_h < 0
        if stopped.any():  # an unverified step is the fallback: v = 0 (its h is the stop's)
            h_stop = safety_value(scans[stopped], np.zeros(stopped.sum()), np.zeros(stopped.sum()), venv.config)
            np.testing.assert_allclose(venv.last_h[stopped], h_stop, atol=1e-9)
    assert venv.n_escapes > 0


def test_the_intervention_penalty_takes_c_times_the_squared_gap_and_changes_nothing_executed():
    """``intervention_penalty``: each row's reward is the env's minus c ||clip(a) - a*||^2 (0 where
    the screen kept the action), in ``info["cblf_penalty"]``; observations (what was executed) are
    the paper screen's, bitwise."""
    c = 0.05
    runs = []
    for penalty in (0.0, c):
        venv = CBLFVecEnvWrapper(make_vec_env(jam_env, 1, seed=0),
                                 CBLFConfig.from_env(jam_env(), horizon_steps=5, intervention_penalty=penalty))
        obs, seen, rewards, taken = venv.reset(), [], [], []
        for _ in range(120):
            actions = goal_seeking(venv, obs)
            actions[:, 0] = 1.5  # outside the action space: clipped before the gap, never penalised as such
            before = obs
            obs, reward, _, infos = venv.step(actions)
            seen.append(obs.copy())
            rewards.append(reward.copy())
            if penalty:
                executed = np.clip(actions, -1, 1)
                screened = venv.screen_actions(before, None, actions)[0]
                executed[venv.last_intervened] = screened[venv.last_intervened]
                gap = ((np.clip(actions, -1, 1) - executed) ** 2).sum(axis=1)
                np.testing.assert_allclose([i["cblf_penalty"] for i in infos], c * gap, rtol=1e-5, atol=1e-7)
                taken.append(c * gap)
            else:
                assert "cblf_penalty" not in infos[0]
        runs.append((np.stack(seen), np.stack(rewards), taken))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    taken = np.stack(runs[1][2])
    assert taken.max() > 0 and (taken == 0).any()
    np.testing.assert_allclose(runs[0][1] - runs[1][1], taken, rtol=1e-5, atol=1e-6)


def test_the_action_wrapper_takes_the_penalty_from_its_reward():
    cfg = dict(horizon_steps=5, fallback_turn="nominal")
    plain = CBLFActionWrapper(pocket_env(), CBLFConfig.from_env(pocket_env(), **cfg))
    paid = CBLFActionWrapper(pocket_env(), CBLFConfig.from_env(pocket_env(), intervention_penalty=0.1, **cfg))
    plain.reset(seed=0), paid.reset(seed=0)
    a = np.array([1.0, 0.0], dtype=np.float32)
    for _ in range(5):
        _, r0, _, _, i0 = plain.step(a)
        _, r1, _, _, i1 = paid.step(a)
    assert i1["cblf_intervened"] and "cblf_penalty" not in i0
    stop = paid.from_unicycle(0.0, 0.0)  # the fallback: v = 0, no turn
    assert i1["cblf_penalty"] == pytest.approx(0.1 * float(((a - stop) ** 2).sum()))
    assert r0 - r1 == pytest.approx(i1["cblf_penalty"])


def test_a_negative_penalty_is_refused():
    with pytest.raises(ValueError, match="intervention_penalty"):
        CBLFConfig(intervention_penalty=-0.1)
