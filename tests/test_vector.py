"""The batched engine (envs.engine, envs.vector) against W PettingZoo worlds through SuperSuit.

Equivalence is bitwise: the same observations, rewards, episode ends and infos (terminal
observations included) under the same seeds, through automatic resets of all three outcomes.
"""

from __future__ import annotations

import numpy as np
import pytest
import supersuit as ss
from hypothesis import given, settings
from hypothesis import strategies as st

from envs import coop_nav_v0, lidar_jit
from envs.engine import WorldBatch
from envs.scenario import load_scenario
from envs.vector import CoopNavVectorEnv
from envs.worlds import World
from gbsrl_sb3.vec_env import make_vec_env

# short episodes and a wide arrival circle: within 150 steps of random actions the random worlds
# end by success, collision and timeout, and are reset
SHORT = {"t_max": 40, "arrival_distance": 3.5}


def supersuit_stack(n_worlds, **overrides):
    par = coop_nav_v0.parallel_env(**overrides)
    return ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(par), n_worlds, num_cpus=0, base_class="gymnasium")


def assert_same_infos(got, want):
    assert len(got) == len(want)
    for row, (g, w) in enumerate(zip(got, want)):
        assert g.keys() == w.keys(), f"row {row}"
        for key in w:
            if key == "terminal_observation":
                assert g[key].dtype == w[key].dtype and g[key].tobytes() == w[key].tobytes(), f"row {row}"
            else:
                assert g[key] == w[key] or (g[key] != g[key] and w[key] != w[key]), f"row {row} {key}"  # nan == nan


def drive(venv, actions):
    """Every step's (obs, rewards, terminations, truncations, infos) under the given actions."""
    return [venv.step(a) for a in actions]


NOISY = {"range_std": 0.05, "angle_std": 0.01, "offset": [0.05, 0.0, 0.0]}


@pytest.mark.parametrize("scenario, n, lidar", [("random", 4, {}), ("random", 1, {}), ("swap", 3, {}), ("corridor", 2, {}),
                                                ("sudden_stop", 3, {}), ("random", 3, NOISY), ("suite", 4, {}),
                                                ("dense", 8, {})])
def test_batched_engine_is_supersuit_bit_for_bit(scenario, n, lidar):
    w, steps = 3, 150
    kw = {"scenario": scenario, "n_agents": n, "lidar": lidar, **SHORT}
    ours, ref = CoopNavVectorEnv(load_scenario(**kw), w), supersuit_stack(w, **kw)
    o1, i1 = ours.reset(seed=11)
    o2, i2 = ref.reset(seed=11)
    assert o1.tobytes() == o2.tobytes() and i1 == i2
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.2, 1.2, size=(steps, w * n, 2)).astype(np.float32)
    actions[..., 0] = np.abs(actions[..., 0])  # mostly forward: arrivals and collisions, not only timeouts
    outcomes = set()
    for (obs, rew, term, trunc, infos), (obs2, rew2, term2, trunc2, infos2) in zip(drive(ours, actions), drive(ref, actions)):
        assert obs.dtype == obs2.dtype == np.float32 and obs.tobytes() == obs2.tobytes()
        assert rew.dtype == rew2.dtype == np.float32 and rew.tobytes() == rew2.tobytes()
        np.testing.assert_array_equal(term, term2.astype(bool))
        np.testing.assert_array_equal(trunc, trunc2.astype(bool))
        assert_same_infos(infos, infos2)
        outcomes |= {info["outcome"] for info in infos if "outcome" in info}
    if scenario == "random":
        assert outcomes == {"success", "collision", "timeout"}  # every kind of auto-reset was compared
    assert "timeout" in outcomes


@pytest.mark.parametrize("extra", [{}, {"random": {"tile": [6.0, 6.0], "n_circles": 4, "n_rectangles": 4}}])
def test_batched_engine_is_supersuit_bit_for_bit_with_nearest_rows(extra):
    """The sparse engine of max_neighbours (grid neighbours, K-nearest rows), and tiled worlds."""
    w, n, steps = 3, 8, 150
    kw = {"scenario": "random", "n_agents": n, "n_max": 4, "max_neighbours": 3, "width": 12.0, "height": 12.0,
          **SHORT, "arrival_distance": 4.2, **extra}
    ours, ref = CoopNavVectorEnv(load_scenario(**kw), w), supersuit_stack(w, **kw)
    assert ours.reset(seed=4)[0].tobytes() == ref.reset(seed=4)[0].tobytes()
    actions = np.abs(np.random.default_rng(1).uniform(-1.2, 1.2, size=(steps, w * n, 2))).astype(np.float32)
    outcomes = set()
    for (obs, rew, term, trunc, infos), (obs2, rew2, term2, trunc2, infos2) in zip(drive(ours, actions), drive(ref, actions)):
        assert obs.tobytes() == obs2.tobytes() and rew.tobytes() == rew2.tobytes()
        np.testing.assert_array_equal(term, term2.astype(bool))
        np.testing.assert_array_equal(trunc, trunc2.astype(bool))
        assert_same_infos(infos, infos2)
        outcomes |= {info["outcome"] for info in infos if "outcome" in info}
    assert len(outcomes) >= 2


def test_sb3_adapter_gives_the_same_rows_with_either_engine():
    fn = lambda: coop_nav_v0.parallel_env(n_agents=4, **SHORT)  # noqa: E731
    batched, ref = make_vec_env(fn, 4, seed=5), make_vec_env(fn, 4, seed=5, engine="supersuit")
    assert type(batched.venv).__name__ == "CoopNavVectorEnv" and type(ref.venv).__name__ == "ConcatVecEnv"
    assert batched.reset().tobytes() == ref.reset().tobytes()
    rng = np.random.default_rng(1)
    for _ in range(40):
        a = rng.uniform(-1, 1, size=(16, 2)).astype(np.float32)
        obs, rew, done, infos = batched.step(a)
        obs2, rew2, done2, infos2 = ref.step(a)
        assert obs.tobytes() == obs2.tobytes() and rew.tobytes() == rew2.tobytes()
        np.testing.assert_array_equal(done, done2)
        assert_same_infos(infos, infos2)
    # a later seed() applies at the next reset, world k with seed + k, in both
    batched.seed(9)
    ref.seed(9)
    assert batched.reset().tobytes() == ref.reset().tobytes()
    assert batched.get_attr("layout")[0] == ref.get_attr("layout")[0]


def test_make_vec_env_engine_choice_and_errors():
    assert type(make_vec_env(lambda: coop_nav_v0.parallel_env(), 2, seed=0).venv).__name__ == "CoopNavVectorEnv"
    rendering = make_vec_env(lambda: coop_nav_v0.parallel_env(render_mode="rgb_array"), 1, seed=0)
    assert type(rendering.venv).__name__ == "ConcatVecEnv"  # the batched engine does not render
    with pytest.raises(ValueError, match=r"engine='batched'.*render_mode"):
        make_vec_env(lambda: coop_nav_v0.parallel_env(render_mode="rgb_array"), 1, seed=0, engine="batched")
    with pytest.raises(ValueError, match="engine: 'gpu' is not one of"):
        make_vec_env(lambda: coop_nav_v0.parallel_env(), 1, engine="gpu")


def test_bad_actions_name_the_row():
    venv = CoopNavVectorEnv(load_scenario(n_agents=2), 2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(4, 2\)"):
        venv.step(np.zeros((3, 2)))
    a = np.zeros((4, 2))
    a[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"actions\[3\] \(world 1, robot_1\).*NaN"):
        venv.step(a)


def world(circles=(), polygons=(), starts=((1.0, 1.0, 0.0), (1.0, 2.0, 0.3)), goals=((5.0, 1.0), (5.0, 5.0))):
    return World(np.array(starts), np.array(goals), np.array(circles, dtype=float).reshape(-1, 3),
                 [np.asarray(p, dtype=float) for p in polygons], [], [f"c{k}" for k in range(len(circles))],
                 [f"p{k}" for k in range(len(polygons))])


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(0.5, 5.5), st.floats(0.5, 5.5), st.floats(0.05, 0.6)), max_size=4),
       st.integers(0, 3), st.integers(0, 2**31 - 1))
def test_a_world_does_not_depend_on_the_others_in_its_batch(circles, n_squares, seed):
    """Worlds with different numbers of obstacles share one padded batch; each reads exactly
    what it reads alone, over several steps."""
    cfg = load_scenario(n_agents=2, boundary_walls=False)
    rng = np.random.default_rng(seed)
    squares = [np.array([[0, 0], [0.4, 0], [0.4, 0.4], [0, 0.4]]) + rng.uniform(0.5, 5, 2) for _ in range(n_squares)]
    worlds = [world(), world(circles=circles, polygons=squares), world(circles=circles[:1])]
    batch = WorldBatch(cfg, len(worlds))
    alone = [WorldBatch(cfg, 1) for _ in worlds]
    batch.load([0, 2], [worlds[0], worlds[2]])
    batch.load([1], [worlds[1]])  # more shapes than the batch holds: it grows, padding the others
    for k, w in enumerate(worlds):
        alone[k].load([0], [w])
    actions = rng.uniform(-1, 1, size=(5, len(worlds), 2, 2))
    for a in actions:
        got = batch.step(a)
        want = [b.step(a[k][None]) for k, b in enumerate(alone)]
        assert batch.observe().tobytes() == b"".join(b.observe().tobytes() for b in alone)
        for part, values in enumerate(got):
            assert values.tobytes() == b"".join(w[part].tobytes() for w in want)
        assert batch.collided_with == [b.collided_with[0] for b in alone]


def random_scene(seed, n_beams, fov):
    """A LiDAR scene with every edge case: origins inside circles and on segments, degenerate and
    far padding shapes, masked circles; uneven beams for one seed in 5."""
    rng = np.random.default_rng(seed)
    w, r, s, c = rng.integers(1, 4), rng.integers(1, 6), rng.integers(0, 6), rng.integers(0, 6)
    psi = (np.linspace(-fov / 2, fov / 2, n_beams) if n_beams > 1 else np.zeros(1)).astype(np.float32)
    if seed % 5 == 0:
        psi = np.sort(rng.uniform(-fov / 2, fov / 2, n_beams)).astype(np.float32)  # uneven beams
    origins = rng.uniform(0, 6, (w, r, 2)).astype(np.float32)
    headings = rng.uniform(-np.pi, np.pi, (w, r)).astype(np.float32)
    segments = rng.uniform(0, 6, (w, s, 2, 2)).astype(np.float32)
    circles = np.concatenate([rng.uniform(0, 6, (w, c, 2)), rng.uniform(0.0, 1.5, (w, c, 1))], -1).astype(np.float32)
    if s:
        segments[0, 0, 0] = origins[0, 0]  # a segment starting at a ray origin
        segments[-1, -1] = 1e6 if seed % 2 else segments[-1, -1, :1]  # far padding, or a degenerate one
    if c:
        circles[0, 0, :2] = origins[0, 0]  # an origin inside a circle
        circles[-1, -1] = (1e6, 1e6, 0.0)  # far padding
    mask = rng.random((r, c)) > 0.2
    return origins, headings, psi, segments, circles, mask


@pytest.mark.skipif(not lidar_jit.AVAILABLE, reason="numba does not import here")
@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 40), st.floats(0.1, 2 * np.pi), st.booleans())
def test_compiled_lidar_is_the_dense_lidar_bit_for_bit(seed, n_beams, fov, per_world_mask):
    """The engine's compiled LiDAR loop returns exactly the numpy dense cast's ranges on any scene,
    with one circle mask for all worlds or one per world, and none."""
    from envs.geometry import cast_rays

    origins, headings, psi, segments, circles, mask = random_scene(seed, n_beams, fov)
    if per_world_mask:
        mask = np.random.default_rng(seed + 1).random((len(origins), *mask.shape)) > 0.2
    angles = headings[..., None] + psi
    for m in (mask, None):
        dense = cast_rays(origins, angles, segments, circles, 3.5, m)
        assert lidar_jit.cast_rays_jit(origins, angles, segments, circles, 3.5, m).tobytes() == dense.tobytes()


def test_the_numpy_lidar_drives_the_same_worlds_as_the_compiled_one(monkeypatch):
    """Without numba the engine casts with the numpy reference (at few worlds, many, and with
    angle noise): the same observations and rewards as the compiled loop, bit for bit."""
    for w, lidar in ((2, {}), (24, {}), (3, {"lidar": NOISY})):
        kw = {"scenario": "random", "n_agents": 4, **SHORT, **lidar}
        actions = np.random.default_rng(w).uniform(-1, 1, size=(30, w * 4, 2)).astype(np.float32)
        runs = []
        for available in (True, False):
            monkeypatch.setattr(lidar_jit, "AVAILABLE", available and lidar_jit.numba is not None)
            env = CoopNavVectorEnv(load_scenario(**kw), w)
            runs.append([env.reset(seed=5)[0].tobytes()] + [o.tobytes() + r.tobytes() for o, r, *_ in drive(env, actions)])
        assert runs[0] == runs[1], f"{w} worlds {lidar}"


def test_many_worlds_of_the_numpy_engine_still_match_supersuit(monkeypatch):
    monkeypatch.setattr(lidar_jit, "AVAILABLE", False)  # the numpy engine, as without numba

    w, n = 16, 4
    kw = {"scenario": "random", "n_agents": n, **SHORT}
    ours, ref = CoopNavVectorEnv(load_scenario(**kw), w), supersuit_stack(w, **kw)
    assert ours.reset(seed=2)[0].tobytes() == ref.reset(seed=2)[0].tobytes()
    actions = np.random.default_rng(3).uniform(-1, 1, size=(40, w * n, 2)).astype(np.float32)
    for (obs, rew, *_), (obs2, rew2, *_) in zip(drive(ours, actions), drive(ref, actions)):
        assert obs.tobytes() == obs2.tobytes() and rew.tobytes() == rew2.tobytes()
