"""Tests of the CBLF screen wrappers (gbsrl_sb3.safety.wrappers) on a small self-made env and on
envs.coop_nav_v0."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.vec_env import DummyVecEnv

from envs.spec import LidarSpec, RobotSpec
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.safety import cblf_jit
from gbsrl_sb3.safety.adapter import ScreenAdapter, env_specs
from gbsrl_sb3.safety.cblf import CBLFConfig, screen
from gbsrl_sb3.safety.wrappers import (
    CBLFActionWrapper,
    CBLFVecEnvWrapper,
    CBLFWiringWarning,
    _collision_flag,
    _collision_rows,
    screen_rows,
)

HAS_COOP_NAV = importlib.util.find_spec("envs.coop_nav_v0") is not None
needs_coop_nav = pytest.mark.skipif(not HAS_COOP_NAV, reason="envs/coop_nav_v0.py is not in the tree")


class BoxRobotEnv(gym.Env):
    """A disk robot in a square box with round obstacles and an analytic 180-degree LiDAR.

    Observation: ranges / R_max, then (x, y, theta); ``info["ranges"]`` has the ranges in
    metres. Action: [-1, 1]^2 -> (v, w) as RobotSpec. Exact arc kinematics over dt = 0.1 s.
    Terminates on collision (``info["collision"]``), truncates after ``t_max`` steps.
    """

    metadata = {"render_modes": []}

    def __init__(self, size: float = 3.0, n_obstacles: int = 4, t_max: int = 150,
                 beam_angles: np.ndarray | None = None) -> None:
        self.robot, self.lidar, self.dt = RobotSpec(), LidarSpec(), 0.1
        self.size, self.n_obstacles, self.t_max = size, n_obstacles, t_max
        self.beam_angles = self.lidar.angles if beam_angles is None else np.asarray(beam_angles)  # [B] the scan's order
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.lidar.n_beams + 3,), np.float32)

    def _ranges(self) -> np.ndarray:
        x, y, th = self.pose
        ang = th + self.beam_angles  # [B]
        dx, dy = np.cos(ang), np.sin(ang)
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 0, (self.size - x) / dx, np.where(dx < 0, -x / dx, np.inf))
            ty = np.where(dy > 0, (self.size - y) / dy, np.where(dy < 0, -y / dy, np.inf))
        t = np.minimum(tx, ty)  # [B] walls
        for cx, cy, rad in self.obstacles:
            b = dx * (cx - x) + dy * (cy - y)
            disc = b * b - ((cx - x) ** 2 + (cy - y) ** 2 - rad * rad)
            near = b - np.sqrt(np.maximum(disc, 0.0))
            t = np.where((disc >= 0) & (near > 0), np.minimum(t, near), t)
        return np.minimum(t, self.lidar.r_max)

    def _clearance(self, x: float, y: float) -> float:
        walls = min(x, y, self.size - x, self.size - y)
        circles = [math.hypot(x - cx, y - cy) - r for cx, cy, r in self.obstacles]
        return min([walls, *circles])

    def _obs(self) -> tuple[np.ndarray, dict]:
        r = self._ranges()
        return np.concatenate([r / self.lidar.r_max, self.pose]).astype(np.float32), {"ranges": r}

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        rng = self.np_random
        self.obstacles = [(*rng.uniform(0.5, self.size - 0.5, 2), rng.uniform(0.15, 0.35)) for _ in range(self.n_obstacles)]
        while True:
            x, y = rng.uniform(0.3, self.size - 0.3, 2)
            if self._clearance(x, y) > 0.35:
                break
        self.pose = np.array([x, y, rng.uniform(-np.pi, np.pi)])
        self.t = 0
        return self._obs()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        v, w = self.robot.to_unicycle(action)
        half = 0.5 * w * self.dt
        chord = v * self.dt * (np.sin(half) / half if half != 0 else 1.0)
        x, y, th = self.pose
        self.pose = np.array([x + chord * np.cos(th + half), y + chord * np.sin(th + half), th + 2 * half])
        self.t += 1
        collision = self._clearance(*self.pose[:2]) < self.robot.radius
        obs, info = self._obs()
        info["collision"] = bool(collision)
        return obs, float(v), bool(collision), self.t >= self.t_max, info


def ranges_of(obs, info):
    return info["ranges"]


def vec_ranges_of(obs, infos):
    return np.asarray(obs)[:, :36] * 3.5


CONFIG = CBLFConfig.from_specs(RobotSpec(), LidarSpec(), 0.1, obstacle_speed=0.0)
TO_U, FROM_U = RobotSpec().to_unicycle, RobotSpec().from_unicycle


def wrapped(env: gym.Env | None = None) -> CBLFActionWrapper:
    return CBLFActionWrapper(env or BoxRobotEnv(), CONFIG, ranges_of, TO_U, FROM_U)


def run_random(env: gym.Env, episodes: int, seed: int) -> tuple[int, int]:
    """Collisions and steps of a uniformly random policy."""
    rng = np.random.default_rng(seed)
    collisions = steps = 0
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        done = False
        while not done:
            _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            collisions += info["collision"]
            steps += 1
            done = term or trunc
    return collisions, steps


# --- single-robot wrapper --------------------------------------------------------------------
def test_action_wrapper_passes_check_env():
    check_env(wrapped(), warn=False)


def test_screen_prevents_every_collision_of_a_random_policy():
    unscreened, _ = run_random(BoxRobotEnv(), 15, seed=0)
    env = wrapped()
    screened, steps = run_random(env, 15, seed=0)
    assert unscreened >= 5
    assert screened == 0
    assert env.n_steps == steps and 0 < env.n_interventions < steps
    assert env.intervention_rate == pytest.approx(env.n_interventions / steps)


def test_action_wrapper_info_and_passthrough():
    env = wrapped()
    assert env.intervention_rate == 0.0
    env.reset(seed=3)
    action = np.array([0.0, 0.1], dtype=np.float32)
    assert env.action(action) is action or env.last_intervened  # a safe action: the same object
    _, _, _, _, info = env.step(action)
    assert isinstance(info["cblf_intervened"], bool) and isinstance(info["cblf_h"], float)
    assert info["cblf_unverified"] is (info["cblf_h"] < 0.0)
    assert "ranges" in info  # the env's own keys stay
    text = repr(env)
    assert "CBLFActionWrapper" in text and "r_safe=0.2" in text and "interventions=" in text


def test_action_wrapper_screens_like_the_core():
    env = wrapped()
    _, info = env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(100):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        v, w = TO_U(a)
        v_s, w_s, intervened, h = screen(info["ranges"], v, w, CONFIG)
        out = env.action(a)
        assert env.last_intervened == intervened and env.last_h == pytest.approx(h)
        np.testing.assert_array_equal(out, FROM_U(v_s, w_s) if intervened else a)
        assert out.dtype == np.float32 and np.all(np.abs(out) <= 1)
        _, _, term, trunc, info = env.step(a)
        if term or trunc:
            _, info = env.reset()


def wall_scan(dist: float) -> np.ndarray:
    """A scan ``[36]`` of a wall ``dist`` metres straight ahead (perpendicular to the heading)."""
    cos = np.cos(LidarSpec().angles)
    return np.where(cos > 1e-9, dist / np.where(cos > 1e-9, cos, 1.0), 3.5).clip(max=3.5)


def test_unverified_steps_are_counted_by_both_wrappers():
    """A wall inside r_safe: no action is verified, not even the stop (h < 0); both wrappers say so
    per step and count it. A wall farther away: every step verified."""
    for dist, bad in ((0.15, True), (1.0, False)):
        env = CBLFActionWrapper(BoxRobotEnv(), CONFIG, lambda obs, info, d=dist: wall_scan(d), TO_U, FROM_U)
        env.reset(seed=0)
        for _ in range(3):
            _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
            assert info["cblf_unverified"] is bad and (info["cblf_h"] < 0) is bad
        assert env.n_unverified == 3 * bad and env.n_steps == 3
    venv = CBLFVecEnvWrapper(Recorder([BoxRobotEnv for _ in range(3)]), CONFIG,
                             lambda obs, infos: np.stack([wall_scan(0.15), wall_scan(1.0), wall_scan(0.15)]), TO_U, FROM_U)
    venv.reset()
    for _ in range(4):
        _, _, _, infos = venv.step(np.tile([1.0, 0.0], (3, 1)).astype(np.float32))
        assert [info["cblf_unverified"] for info in infos] == [True, False, True]
    assert venv.n_unverified == 8 and venv.n_steps == 12
    assert "unverified=8" in repr(venv)


def test_action_wrapper_needs_reset_first():
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        wrapped().step(np.zeros(2, dtype=np.float32))


class DiscreteEnv(BoxRobotEnv):
    def __init__(self) -> None:
        super().__init__()
        self.action_space = gym.spaces.Discrete(3)


class WideEnv(BoxRobotEnv):
    def __init__(self) -> None:
        super().__init__()
        self.action_space = gym.spaces.Box(-1, 1, (3,), np.float32)


def test_action_wrapper_type_checks_the_action_space():
    with pytest.raises(TypeError, match=r"needs a Box action space.*Discrete\(3\)"):
        CBLFActionWrapper(DiscreteEnv(), CONFIG, ranges_of, TO_U, FROM_U)
    with pytest.raises(TypeError, match=r"shape \(2,\).*got shape \(3,\).*pass to_unicycle= and from_unicycle="):
        CBLFActionWrapper(WideEnv(), CONFIG, ranges_of)
    CBLFActionWrapper(WideEnv(), CONFIG, ranges_of, lambda a: (a[..., 0], a[..., 1]), lambda v, w: np.stack([v, w, v]))


@pytest.mark.parametrize("missing", ["config", "scan_fn", "to_unicycle"])
def test_wrappers_say_what_to_pass_without_specs(missing):
    kwargs = dict(config=CONFIG, scan_fn=ranges_of, to_unicycle=TO_U, from_unicycle=FROM_U)
    kwargs[missing] = None
    bare = BoxRobotEnv()  # has robot, lidar and dt, but no observation layout
    with pytest.raises(ValueError, match=rf"pass .*{missing}.*no layout / robot / lidar / dt"):
        CBLFActionWrapper(bare, **kwargs)
    with pytest.raises(ValueError, match=rf"pass .*{missing}"):
        CBLFVecEnvWrapper(DummyVecEnv([lambda: bare]), **kwargs)


def test_a_scan_of_the_wrong_size_is_a_clear_error():
    env = CBLFActionWrapper(BoxRobotEnv(), CBLFConfig(n_beams=24), ranges_of, TO_U, FROM_U)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected \[rows, 24\]"):
        env.step(np.zeros(2, dtype=np.float32))


def test_config_must_be_a_cblf_config():
    with pytest.raises(TypeError, match=r"config must be a gbsrl_sb3\.safety\.cblf\.CBLFConfig"):
        CBLFActionWrapper(BoxRobotEnv(), {"r_safe": 0.2}, ranges_of, TO_U, FROM_U)


# --- VecEnv wrapper --------------------------------------------------------------------------
class Recorder(DummyVecEnv):
    """A DummyVecEnv that keeps the actions it was sent."""

    def step_async(self, actions):
        self.sent = actions
        super().step_async(actions)


def make_vec(n: int = 4) -> CBLFVecEnvWrapper:
    return CBLFVecEnvWrapper(Recorder([BoxRobotEnv for _ in range(n)]), CONFIG, vec_ranges_of, TO_U, FROM_U)


def test_vec_wrapper_screens_rows_in_one_call_like_the_core():
    venv = make_vec()
    venv.seed(0)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    collisions = unverified = 0
    for _ in range(300):
        a = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        v, w = TO_U(a)
        v_s, w_s, intervened, h = screen(vec_ranges_of(obs, None), v, w, CONFIG)
        obs, _, _, infos = venv.step(a)
        np.testing.assert_array_equal(venv.venv.sent[intervened], FROM_U(v_s[intervened], w_s[intervened]))
        np.testing.assert_array_equal(venv.venv.sent[~intervened], a[~intervened])
        np.testing.assert_array_equal(venv.last_intervened, intervened)
        np.testing.assert_allclose(venv.last_h, h)
        for i, info in enumerate(infos):
            assert info["cblf_intervened"] == bool(intervened[i]) and info["cblf_h"] == pytest.approx(h[i])
            assert info["cblf_unverified"] == bool(h[i] < 0)
            unverified += bool(h[i] < 0)
            collisions += info["collision"]
    assert collisions == 0
    assert venv.n_steps == 1200 and 0 < venv.n_interventions < 1200 and venv.n_unverified == unverified
    assert venv.intervention_rate == pytest.approx(venv.n_interventions / 1200)
    assert "CBLFVecEnvWrapper(num_envs=4" in repr(venv)


def test_vec_wrapper_keeps_safe_rows_bitwise():
    inner = Recorder([BoxRobotEnv for _ in range(3)])
    venv = CBLFVecEnvWrapper(inner, CONFIG, vec_ranges_of, TO_U, FROM_U)
    venv.reset()
    a = np.array([[0.1234567, 0.001], [-0.999, 0.0], [0.3, -0.25]], dtype=np.float32)
    venv.step(a)
    safe = ~venv.last_intervened
    assert safe.any()
    np.testing.assert_array_equal(inner.sent[safe], a[safe])
    assert inner.sent.dtype == np.float32


def test_vec_wrapper_passes_reset_infos_through():
    venv = make_vec(2)
    venv.reset()
    assert len(venv.reset_infos) == 2 and "ranges" in venv.reset_infos[0]


def test_vec_wrapper_type_checks():
    with pytest.raises(TypeError, match="wraps an SB3 VecEnv, got BoxRobotEnv"):
        CBLFVecEnvWrapper(BoxRobotEnv(), CONFIG, vec_ranges_of, TO_U, FROM_U)
    with pytest.raises(TypeError, match="needs a Box action space"):
        CBLFVecEnvWrapper(DummyVecEnv([DiscreteEnv]), CONFIG, vec_ranges_of, TO_U, FROM_U)
    with pytest.raises(RuntimeError, match=r"call reset\(\)"):
        make_vec().step(np.zeros((4, 2), dtype=np.float32))


# --- defaults for the coop_nav layout ------------------------------------------------------------
def test_layout_adapter_reads_the_ego_lidar():
    layout, robot, lidar = ObsLayout(n_max=3, n_beams=36), RobotSpec(), LidarSpec()
    rng = np.random.default_rng(0)
    nodes = rng.uniform(0, 1, (5, 3, layout.node_dim))
    rows = layout.build(nodes, np.zeros((5, 3, 3)), np.ones((5, 3)), np.ones((5, 3)), np.ones((5, 3, 3)))
    adapter = ScreenAdapter.for_layout(layout, robot, lidar)
    scan_fn, to_u, from_u = adapter.scan_fn, adapter.to_unicycle, adapter.from_unicycle
    np.testing.assert_allclose(scan_fn(rows, None), nodes[:, 0, :36].astype(np.float32) * 3.5, rtol=1e-6)
    assert scan_fn(rows[0], {}).shape == (36,)
    assert to_u is not None and from_u is not None
    np.testing.assert_allclose(to_u(from_u(np.array(0.1), np.array(-1.0))), (0.1, -1.0), atol=1e-6)


@needs_coop_nav
def test_coop_nav_single_robot_defaults_and_check_env():
    from envs import coop_nav_v0

    env = CBLFActionWrapper(coop_nav_v0.single_robot_env("random", t_max=50))
    assert env.config == CBLFConfig.from_specs(env.unwrapped.robot, env.unwrapped.lidar, env.unwrapped.dt)
    check_env(env, warn=False)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert {"cblf_intervened", "cblf_h", "min_lidar"} <= set(info)
    assert env.unwrapped.par_env.screen_flags is None  # the wrapper never writes to the env it wraps


def coop_nav_collisions(n_agents: int, screened: bool, steps: int, scenario: str = "random",
                        t_max: int = 80, n_worlds: int = 4) -> tuple[int, int, int]:
    """(collision episodes, episodes, interventions) of a random policy on ``n_worlds`` worlds."""
    from envs import coop_nav_v0
    from gbsrl_sb3.vec_env import make_vec_env

    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(scenario, n_agents=n_agents, t_max=t_max), n_worlds, seed=0)
    if screened:
        venv = CBLFVecEnvWrapper(venv)
    venv.reset()
    rng = np.random.default_rng(0)
    collisions = episodes = 0
    for _ in range(steps):
        _, _, dones, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))
        for i in range(0, venv.num_envs, n_agents):  # one row per world
            if dones[i]:
                episodes += 1
                collisions += infos[i]["outcome"] == "collision"
    return collisions, episodes, venv.n_interventions if screened else 0


@needs_coop_nav
@pytest.mark.parametrize("scenario, n_agents", [("random", 1), ("random", 4), ("corridor", 4)])
def test_coop_nav_random_policy_never_collides_with_the_screen(scenario, n_agents):
    """Static obstacles (and, with 4 robots, each other): a random policy collides in many of
    some 75 seeded episodes without the screen, in none with it."""
    bad, episodes, _ = coop_nav_collisions(n_agents, False, 1500, scenario)
    assert bad >= 10 and episodes >= bad
    bad, episodes, interventions = coop_nav_collisions(n_agents, True, 1500, scenario)
    assert bad == 0 and episodes >= 60 and interventions > 0


@needs_coop_nav
@pytest.mark.parametrize("scenario", ["sudden_stop", "swap"])
def test_coop_nav_random_policy_never_collides_with_the_screen_longer_episodes(scenario):
    """Robots that meet (swap) or stop in each other's way (sudden stop) need longer episodes."""
    bad, episodes, interventions = coop_nav_collisions(4, True, 3000, scenario, t_max=200)
    assert bad == 0 and episodes >= 56 and interventions > 0


@needs_coop_nav
def test_coop_nav_vec_wrapper_defaults_come_from_the_first_world():
    from envs import coop_nav_v0
    from gbsrl_sb3.vec_env import make_vec_env

    base = make_vec_env(lambda: coop_nav_v0.parallel_env("random", n_agents=3, lidar={"n_beams": 24}), 2, seed=0,
                        engine="supersuit")  # the worlds are PettingZoo envs: check nothing is written into them
    venv = CBLFVecEnvWrapper(base)
    specs = env_specs(base)
    assert specs.lidar.n_beams == 24 and specs.layout.n_beams == 24
    assert venv.config == CBLFConfig.from_specs(specs.robot, specs.lidar, specs.dt) == CBLFConfig.from_env(base)
    venv.reset()
    for _ in range(30):
        venv.step(np.tile([1.0, 0.0], (6, 1)).astype(np.float32))  # full speed ahead
    assert venv.n_interventions > 0
    assert all(e.par_env.screen_flags is None for e in base.venv.vec_envs)  # nothing written into the worlds


def test_foreign_env_without_specs_says_what_to_pass():
    assert env_specs(BoxRobotEnv()) is None
    with pytest.raises(ValueError, match="pass config, scan_fn, to_unicycle, from_unicycle: the env offers no layout"):
        CBLFActionWrapper(BoxRobotEnv())
    with pytest.raises(ValueError, match="offers no layout / robot / lidar / dt"):
        CBLFConfig.from_env(DummyVecEnv([BoxRobotEnv]))


@needs_coop_nav
@pytest.mark.slow
def test_coop_nav_random_policy_zero_collisions_over_1000_static_episodes():
    """Issue 3's bar: a uniformly random policy among static obstacles (one robot per world,
    random layouts) never collides in 1,000+ seeded episodes with the screen; without it, it often does."""
    bad, episodes, _ = coop_nav_collisions(1, False, 6300, "random", t_max=100, n_worlds=16)
    assert episodes >= 1000 and bad >= 50
    bad, episodes, interventions = coop_nav_collisions(1, True, 6300, "random", t_max=100, n_worlds=16)
    assert episodes >= 1000 and bad == 0 and interventions > 0


# --- beam order: a user's 360-degree LiDAR, beam 0 ahead, counter-clockwise ----------------------
CCW36 = np.arange(36) * (2 * np.pi / 36)
"""The common layout the README's n_beams / fov config got wrong: beam 0 ahead, counter-clockwise."""


class NoFlagEnv(BoxRobotEnv):
    """BoxRobotEnv whose info says nothing about collisions (the wrappers must read the scan)."""

    def step(self, action):
        obs, reward, term, trunc, info = super().step(action)
        self.last_collision = info.pop("collision")
        return obs, reward, term, trunc, info


def full_speed(env: gym.Env, episodes: int, seed: int = 0) -> tuple[int, list]:
    """Collision episodes of a full-speed policy (v = v_max, random turns), and the wiring warnings."""
    rng = np.random.default_rng(seed)
    collisions = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for ep in range(episodes):
            env.reset(seed=seed + ep)
            done = False
            while not done:
                _, _, term, trunc, info = env.step(np.array([1.0, rng.uniform(-1, 1)], dtype=np.float32))
                collisions += bool(info.get("collision", getattr(env.unwrapped, "last_collision", False)))
                done = term or trunc
    return collisions, [w for w in caught if issubclass(w.category, CBLFWiringWarning)]


def test_a_360_lidar_wired_with_its_beam_angles_never_collides_at_full_speed():
    """The reported failure, reproduced: 36 beams over 360 degrees, beam 0 ahead, counter-
    clockwise. CBLFConfig(n_beams=36, fov=2 pi) reads beam 0 as straight behind, and the screen
    lets most full-speed episodes collide (and warns, once, naming beam_angles); the same env
    wired with its true beam_angles collides in none."""
    wrong = CBLFConfig(n_beams=36, fov=2 * np.pi, obstacle_speed=0.0)
    right = CBLFConfig(beam_angles=tuple(CCW36), obstacle_speed=0.0)
    assert right.fov == 2 * np.pi  # evenly round the turn: a 360-degree scan without being told
    bad, warned = full_speed(CBLFActionWrapper(BoxRobotEnv(t_max=60, beam_angles=CCW36), wrong, ranges_of, TO_U, FROM_U), 20)
    assert bad >= 10
    assert len(warned) == 1 and "beam_angles" in str(warned[0].message) and "info['collision']" in str(warned[0].message)
    env = CBLFActionWrapper(BoxRobotEnv(t_max=60, beam_angles=CCW36), right, ranges_of, TO_U, FROM_U)
    bad, warned = full_speed(env, 20)
    assert bad == 0 and warned == [] and not env.wiring_warned and env.n_interventions > 0


@pytest.mark.parametrize("vec", [False, True])
def test_wiring_warning_reads_the_scan_when_info_has_no_collision_key(vec):
    """No ``collided`` / ``collision`` in the info: a range below robot_radius after a verified
    step is the collision. The VecEnv reads an ended row's scan from its terminal_observation."""
    wrong = CBLFConfig(n_beams=36, fov=2 * np.pi, obstacle_speed=0.0)
    if vec:
        venv = CBLFVecEnvWrapper(DummyVecEnv([lambda: NoFlagEnv(t_max=60, beam_angles=CCW36)] * 2), wrong, vec_ranges_of,
                                 TO_U, FROM_U)
        venv.seed(0)
        venv.reset()
        rng = np.random.default_rng(0)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            for _ in range(400):
                venv.step(np.stack([np.ones(2), rng.uniform(-1, 1, 2)], axis=1).astype(np.float32))
        warned = [w for w in caught if issubclass(w.category, CBLFWiringWarning)]
        assert venv.wiring_warned
    else:
        _, warned = full_speed(CBLFActionWrapper(NoFlagEnv(t_max=60, beam_angles=CCW36), wrong, ranges_of, TO_U, FROM_U), 10)
    assert len(warned) == 1
    assert "range below robot_radius" in str(warned[0].message) and "CBLFConfig.beam_angles" in str(warned[0].message)


def test_no_wiring_warning_without_a_collision_or_after_an_unverified_step():
    env = wrapped(NoFlagEnv())
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CBLFWiringWarning)
        env._watch(None, {"collided": False})
        env.last_h = -0.01  # the fallback could not be verified: a collision is no news
        env._watch(None, {"collided": True})
    env.last_h = 0.01
    with pytest.warns(CBLFWiringWarning, match=r"info\['collided'\]"):
        env._watch(None, {"collided": True})
    with warnings.catch_warnings():
        warnings.simplefilter("error", CBLFWiringWarning)
        env._watch(None, {"collided": True})  # once


_FLAG_VALUES = st.sampled_from([True, False, np.True_, np.False_, None, 1, 0.0, "yes"])
_INFO = st.dictionaries(st.sampled_from(["collided", "collision", "arrived"]), _FLAG_VALUES, max_size=3)


@settings(max_examples=200, deadline=None)
@given(infos=st.one_of(st.lists(st.fixed_dictionaries({"collided": st.booleans()}), min_size=1, max_size=8),
                       st.lists(_INFO, min_size=1, max_size=8)),
       data=st.data())
def test_collision_rows_read_every_info_as_collision_flag_does(infos, data):
    """The batched read of the collision flags (one dict read per row when every info holds a
    bool under ``collided``) says what :func:`_collision_flag` says row by row."""
    verified = np.array(data.draw(st.lists(st.booleans(), min_size=len(infos), max_size=len(infos))))
    rows = np.flatnonzero(verified).tolist()
    flags = [_collision_flag(infos[i]) for i in rows]
    want = ([(i, f[1]) for i, f in zip(rows, flags) if f and f[0]], [i for i, f in zip(rows, flags) if f is None])
    assert _collision_rows(infos, verified) == want


def test_permuted_scan_and_beam_angles_screen_bitwise_alike_through_both_wrappers():
    """An env whose LiDAR scans in a scrambled order, wired with its beam_angles in that order:
    every executed action and h is bitwise that of the ordered env (CBLFActionWrapper, and
    CBLFVecEnvWrapper through screen_rows)."""
    perm = np.random.default_rng(0).permutation(36)
    angles = LidarSpec().angles[perm]
    scrambled = CBLFConfig.from_specs(RobotSpec(), LidarSpec(), 0.1, obstacle_speed=0.0, beam_angles=tuple(angles))
    assert scrambled._beams.perm is not None
    a_env, b_env = wrapped(), CBLFActionWrapper(BoxRobotEnv(beam_angles=angles), scrambled, ranges_of, TO_U, FROM_U)
    a_env.reset(seed=4)
    b_env.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(150):
        act = rng.uniform(-1, 1, 2).astype(np.float32)
        out_a, out_b = a_env.action(act), b_env.action(act)
        assert out_a.tobytes() == out_b.tobytes() and a_env.last_h == b_env.last_h
        _, _, term, trunc, _ = a_env.step(act)
        b_env.step(act)
        if term or trunc:
            a_env.reset()
            b_env.reset()
    assert a_env.n_interventions == b_env.n_interventions > 0

    def scrambled_ranges(obs, infos):
        return np.asarray(obs)[:, :36] * 3.5

    venvs = [CBLFVecEnvWrapper(Recorder([BoxRobotEnv] * 3), CONFIG, vec_ranges_of, TO_U, FROM_U),
             CBLFVecEnvWrapper(Recorder([lambda: BoxRobotEnv(beam_angles=angles)] * 3), scrambled, scrambled_ranges, TO_U,
                               FROM_U)]
    for venv in venvs:
        venv.seed(1)
        venv.reset()
    rng = np.random.default_rng(1)
    for _ in range(150):
        act = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        for venv in venvs:
            venv.step(act)
        assert venvs[0].venv.sent.tobytes() == venvs[1].venv.sent.tobytes()
        assert venvs[0].last_h.tobytes() == venvs[1].last_h.tobytes()
    assert venvs[0].n_interventions == venvs[1].n_interventions > 0


@needs_coop_nav
def test_coop_nav_with_a_reversed_scan_screens_alike_when_told():
    """coop_nav's single-robot env with its scan handed over clockwise (left to right): wired
    with the reversed beam_angles the screen decides exactly as on the env's own order."""
    from envs import coop_nav_v0

    plain = CBLFActionWrapper(coop_nav_v0.single_robot_env("random", t_max=60))
    spec = plain.unwrapped
    own = ScreenAdapter.for_layout(spec.layout, spec.robot, spec.lidar).scan_fn
    reversed_cfg = CBLFConfig.from_specs(spec.robot, spec.lidar, spec.dt, beam_angles=tuple(spec.lidar.angles[::-1]))
    flipped = CBLFActionWrapper(coop_nav_v0.single_robot_env("random", t_max=60), reversed_cfg,
                                lambda obs, info: own(obs, info)[..., ::-1], spec.robot.to_unicycle, spec.robot.from_unicycle)
    plain.reset(seed=2)
    flipped.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(200):
        act = np.array([1.0, rng.uniform(-0.3, 0.3)], dtype=np.float32)  # full speed: the screen has work
        assert plain.action(act).tobytes() == flipped.action(act).tobytes() and plain.last_h == flipped.last_h
        _, _, term, trunc, _ = plain.step(act)
        flipped.step(act)
        if term or trunc:
            plain.reset()
            flipped.reset()
    assert plain.n_interventions == flipped.n_interventions > 0


# --- the fused path: scan read, action maps and screen in one compiled call ----------------------
@pytest.mark.skipif(not cblf_jit.AVAILABLE, reason="numba does not import here")
@pytest.mark.parametrize("case", ["sorted", "scrambled", "r_max 2", "r_max 5", "other limits"])
def test_fused_screen_is_the_three_maps_and_screen_rows_bitwise(case):
    """ScreenAdapter.screen_obs gives bitwise the executed actions, interventions and h of
    scan_fn + to_unicycle + screen_rows + from_unicycle: ranges beyond r_max, below 0 and NaN,
    actions outside [-1, 1], infinite and NaN, beams in the config's order or another, a config
    whose r_max or limits are not the LiDAR's or the robot's."""
    layout, robot, lidar = ObsLayout(n_max=3, n_beams=36), RobotSpec(), LidarSpec()
    config = CONFIG
    if case == "scrambled":  # the same scan columns, wired with beam angles in another order
        perm = np.random.default_rng(5).permutation(36)
        config = CBLFConfig.from_specs(robot, lidar, 0.1, obstacle_speed=0.0, beam_angles=tuple(lidar.angles[perm]))
        assert config._beams.perm is not None
    elif case.startswith("r_max"):  # the config clips where the LiDAR does not
        config = dataclasses.replace(CONFIG, r_max=float(case.split()[1]))
    elif case == "other limits":  # the robot maps actions onto other limits than the config saturates to
        robot = RobotSpec(v_min=-0.1, v_max=0.3, w_min=-2.0, w_max=3.5)
    adapter = ScreenAdapter.for_layout(layout, robot, lidar)
    rng = np.random.default_rng(0)
    rows_n = 400
    nodes = rng.uniform(0.0, 1.0, (rows_n, 3, layout.node_dim)) * rng.choice([0.05, 0.15, 1.0], (rows_n, 1, 1))
    lid = nodes[:, 0, :36]
    lid[rng.random(lid.shape) < 0.01] = np.nan
    lid[rng.random(lid.shape) < 0.01] = -0.2
    lid[rng.random(lid.shape) < 0.01] = 1.7  # beyond r_max
    rows = layout.build(nodes, np.zeros((rows_n, 3, 3)), np.ones((rows_n, 3)), np.ones((rows_n, 3)), np.ones((rows_n, 3, 3)))
    actions = rng.uniform(-1.5, 1.5, (rows_n, 2)).astype(np.float32)
    actions[rng.random(actions.shape) < 0.02] = np.nan
    actions[:4] = [[np.inf, 0.0], [-np.inf, 0.5], [0.5, np.inf], [0.2, -np.inf]]
    got = adapter.screen_obs(rows, actions, config)
    want = screen_rows(actions, adapter.scan_fn(rows, None), config, adapter.to_unicycle, adapter.from_unicycle)
    assert got[1].any() and not got[1].all()
    assert got[0].dtype == np.float32 and got[0].tobytes() == want[0].tobytes()
    np.testing.assert_array_equal(got[1], want[1])
    assert got[2].tobytes() == want[2].tobytes()
    assert adapter.screen_obs(rows.astype(np.float64), actions, config) is None  # not its rows: the maps run
    assert adapter.screen_obs(rows, actions[:-1], config) is None
    assert adapter.screen_obs(rows, actions, CBLFConfig(n_beams=18, fov=np.pi)) is None  # the maps say it does not fit


@pytest.mark.skipif(not cblf_jit.AVAILABLE, reason="numba does not import here")
def test_only_a_robot_with_its_own_affine_maps_and_numba_fuse(monkeypatch):
    """The adapter offers the fused call when the robot's action map is RobotSpec's own and numba
    imports; a subclass that changes a map (and does not say so) or no numba: the maps run."""
    layout, robot, lidar = ObsLayout(n_max=1, n_beams=36), RobotSpec(), LidarSpec()
    assert ScreenAdapter.for_layout(layout, robot, lidar).screen_obs is not None

    @dataclasses.dataclass(frozen=True)
    class CubicRobot(RobotSpec):
        def to_unicycle(self, action):
            return super().to_unicycle(np.asarray(action) ** 3)

    assert not CubicRobot().affine_actions
    assert ScreenAdapter.for_layout(layout, CubicRobot(), lidar).screen_obs is None
    monkeypatch.setattr(cblf_jit, "AVAILABLE", False)
    assert ScreenAdapter.for_layout(layout, robot, lidar).screen_obs is None


@needs_coop_nav
@pytest.mark.skipif(not cblf_jit.AVAILABLE, reason="numba does not import here")
@pytest.mark.parametrize("passed", ["scan_fn", "action maps", "all"])
def test_coop_nav_vec_wrapper_fuses_only_its_own_maps_and_steps_alike(passed):
    """The coop_nav VecEnv behind the screen fuses the maps when it is given none of them, and
    not when it is given any (here the env's own): the same executed actions, h and
    observations, step for step."""
    from envs import coop_nav_v0
    from gbsrl_sb3.vec_env import make_vec_env

    fn = lambda: coop_nav_v0.parallel_env(n_agents=4)  # noqa: E731
    fused = CBLFVecEnvWrapper(make_vec_env(fn, 3, seed=2))
    adapter = ScreenAdapter.from_specs(env_specs(fused.venv))
    maps = dict(scan_fn=adapter.scan_fn, to_unicycle=adapter.to_unicycle, from_unicycle=adapter.from_unicycle)
    if passed == "scan_fn":
        maps = dict(scan_fn=adapter.scan_fn)
    elif passed == "action maps":
        del maps["scan_fn"]
    unfused = CBLFVecEnvWrapper(make_vec_env(fn, 3, seed=2), fused.config, **maps)
    assert fused._screen_obs is not None and unfused._screen_obs is None
    obs_f, obs_m = fused.reset(), unfused.reset()
    rng = np.random.default_rng(2)
    for _ in range(60):
        act = rng.uniform(-1, 1, (12, 2)).astype(np.float32)
        obs_f, obs_m = fused.step(act)[0], unfused.step(act)[0]
        assert fused.last_h.tobytes() == unfused.last_h.tobytes()
        np.testing.assert_array_equal(obs_f, obs_m)
    assert fused.n_interventions == unfused.n_interventions > 0


@needs_coop_nav
def test_coop_nav_vec_wrapper_with_a_config_of_other_beams_says_so():
    """A config whose beam count is not the env's scan is a clear error at the first step, fused or not."""
    from envs import coop_nav_v0
    from gbsrl_sb3.vec_env import make_vec_env

    venv = CBLFVecEnvWrapper(make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=2), 1, seed=0),
                             CBLFConfig(n_beams=18, fov=np.pi))
    venv.reset()
    with pytest.raises(ValueError, match="does not match the config"):
        venv.step(np.zeros((2, 2), dtype=np.float32))
