"""coop_nav_v0: API compliance, geometry against hand-computed cases, episode rules, seeding."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.test import api_test, parallel_api_test
from stable_baselines3.common.env_checker import check_env

from envs import coop_nav_v0
from envs.geometry import cast_rays, integrate_unicycle, points_in_polygon, relative_poses
from envs.scenario import load_scenario, scenario_names
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.vec_env import make_vec_env

SAMPLE = Path(__file__).resolve().parent / "data" / "irsim_world.yaml"
STILL = np.array([-1.0, 0.0], dtype=np.float32)  # v = v_min = 0, w = 0


def fixed_env(robots, obstacles=(), **kw):
    """A fixed-layout env from plain dicts (no boundary walls unless asked)."""
    kw.setdefault("boundary_walls", False)
    return coop_nav_v0.parallel_env(
        "random", layout="fixed", n_agents=len(robots), fixed={"robots": list(robots), "obstacles": list(obstacles)}, **kw
    )


def parts(obs, env, agent="robot_0"):
    return env.layout.split(obs[agent][None])


# --- API compliance -------------------------------------------------------------------
@pytest.mark.parametrize("scenario", scenario_names())
def test_parallel_api(scenario):
    parallel_api_test(coop_nav_v0.parallel_env(scenario), num_cycles=300)


def test_aec_api():
    api_test(coop_nav_v0.env(), num_cycles=100)


def test_single_robot_env_passes_checkers():
    env = coop_nav_v0.single_robot_env()
    check_env(env)
    gym_check_env(coop_nav_v0.single_robot_env(), skip_render_check=True)


def test_single_robot_env_rejects_several_robots():
    with pytest.raises(ValueError, match="n_agents"):
        coop_nav_v0.single_robot_env(n_agents=2)


def test_supersuit_vec_env_rows_and_timeout_bootstrap():
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=3, t_max=5), n_worlds=2, seed=3)
    obs = venv.reset()
    assert obs.shape == (6, ObsLayout().size)
    for _ in range(5):
        obs, rew, dones, infos = venv.step(np.tile(STILL, (6, 1)))
    assert dones.all() and rew.shape == (6,)
    assert all(info["TimeLimit.truncated"] and info["outcome"] == "timeout" for info in infos)
    assert all("terminal_observation" in info for info in infos)


def test_seeded_vec_env_is_reproducible():
    def run():
        venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=2), n_worlds=2, seed=7)
        out = [venv.reset()]
        rng = np.random.default_rng(0)
        out += [venv.step(rng.uniform(-1, 1, (4, 2)))[0] for _ in range(30)]
        return np.stack(out)

    np.testing.assert_array_equal(run(), run())


# --- geometry --------------------------------------------------------------------------
def test_cast_rays_hand_computed():
    origin = np.array([[0.0, 0.0]])
    angles = np.array([[0.0, np.pi / 2, np.pi, np.pi / 4]])
    wall = np.array([[[2.0, -5.0], [2.0, 5.0]]])  # x = 2
    circle = np.array([[0.0, 3.0, 0.5]])  # dead ahead of the pi/2 beam
    r = cast_rays(origin, angles, wall, circle, r_max=3.5)
    np.testing.assert_allclose(r[0], [2.0, 2.5, 3.5, 2.0 * np.sqrt(2)])


def test_cast_rays_mask_and_inside():
    origin = np.array([[0.0, 0.0]])
    circles = np.array([[0.0, 0.0, 0.1], [1.0, 0.0, 0.2]])
    r = cast_rays(origin, np.array([[0.0]]), np.zeros((0, 2, 2)), circles, 3.5)
    assert r[0, 0] == 0.0  # origin inside a circle reads 0
    r = cast_rays(origin, np.array([[0.0]]), np.zeros((0, 2, 2)), circles, 3.5, np.array([[False, True]]))
    np.testing.assert_allclose(r[0, 0], 0.8)


def test_lidar_in_env_wall_circle_robot_and_nothing():
    # 3 beams: right, ahead, left. A wall 2 m ahead, a robot 1 m to the left, nothing right.
    env = fixed_env(
        [{"start": [1.0, 1.0, 0.0], "goal": [0.5, 0.5]}, {"start": [1.0, 2.0, 0.0], "goal": [1.5, 2.5]}],
        [{"shape": "linestring", "vertices": [[3.0, -1.0], [3.0, 1.5]]}],
        lidar={"n_beams": 3, "fov": np.pi, "r_max": 3.5}, width=10.0, height=10.0, arrival_distance=0.1,
    )
    obs, _ = env.reset(seed=0)
    ranges = parts(obs, env).nodes[0, 0, env.layout.lidar_slice] * 3.5
    np.testing.assert_allclose(ranges, [3.5, 2.0, 1.0 - 0.105], rtol=1e-6)


def test_lidar_circle_dead_ahead():
    env = fixed_env(
        [{"start": [1.0, 1.0, np.pi / 2], "goal": [0.5, 0.5]}],
        [{"shape": "circle", "center": [1.0, 2.5], "radius": 0.5, "name": "pillar"}],
        lidar={"n_beams": 1, "fov": 0.1, "r_max": 3.5}, arrival_distance=0.1,
    )
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(parts(obs, env).nodes[0, 0, 0] * 3.5, 1.0, rtol=1e-6)


def test_lidar_rotated_rectangle():
    env = fixed_env(
        [{"start": [1.0, 1.0, 0.0], "goal": [0.5, 1.0]}],
        [{"shape": "rectangle", "center": [3.0, 1.0], "length": 1.0, "width": 1.0, "theta": np.pi / 4}],
        lidar={"n_beams": 1, "fov": 0.1, "r_max": 3.5}, width=10.0, height=10.0, arrival_distance=0.1,
    )
    obs, _ = env.reset(seed=0)  # the diamond's left corner is at x = 2 - sqrt(2) / 2
    np.testing.assert_allclose(parts(obs, env).nodes[0, 0, 0] * 3.5, 2.0 - np.sqrt(0.5), rtol=1e-6)


def test_lidar_offset_moves_and_turns_the_beams():
    # 3 beams (right, ahead, left) of a sensor 0.1 m ahead of the centre, turned left by 90 deg:
    # its "ahead" beam looks along +y of a robot facing +x, at a wall y = 3
    wall = [{"shape": "linestring", "vertices": [[-5.0, 3.0], [9.0, 3.0]]},
            {"shape": "linestring", "vertices": [[4.0, -5.0], [4.0, 9.0]]}]
    env = fixed_env([{"start": [1.0, 1.0, 0.0], "goal": [0.5, 0.5]}], wall, width=10.0, height=10.0,
                    lidar={"n_beams": 3, "fov": np.pi, "r_max": 5.0, "offset": [0.1, 0.0, np.pi / 2]}, arrival_distance=0.1)
    obs, _ = env.reset(seed=0)
    ranges = parts(obs, env).nodes[0, 0, env.layout.lidar_slice] * 5.0
    np.testing.assert_allclose(ranges, [4.0 - 1.1, 2.0, 5.0], rtol=1e-6)  # right = +x wall, ahead = +y wall, left: nothing


def test_lidar_noise_hits_only_is_seeded_and_clipped():
    robots = [{"start": [1.0, 1.0, 0.0], "goal": [0.5, 0.5]}]
    wall = [{"shape": "linestring", "vertices": [[3.0, -9.0], [3.0, 9.0]]}]
    kw = {"width": 10.0, "height": 10.0, "arrival_distance": 0.1}
    exact = fixed_env(robots, wall, lidar={"n_beams": 90, "r_max": 3.5}, **kw)
    noisy = fixed_env(robots, wall, lidar={"n_beams": 90, "r_max": 3.5, "range_std": 0.05, "r_min": 2.0}, **kw)
    clean = exact.reset(seed=0)[0]["robot_0"][:90] * 3.5
    a, b = noisy.reset(seed=4)[0]["robot_0"][:90] * 3.5, noisy.reset(seed=4)[0]["robot_0"][:90] * 3.5
    assert a.tobytes() == b.tobytes()  # seeded
    hit = clean < 3.5
    assert hit.sum() > 40 and (~hit).sum() > 20
    np.testing.assert_array_equal(a[~hit], 3.5)  # misses stay at r_max, noise only on returns
    far = hit & (clean > 2.3)  # returns that noise cannot push below r_min
    err = a[far] - clean[far]
    assert 0.03 < err.std() < 0.07 and abs(err.mean()) < 0.02
    assert (a == np.float32(2.0)).sum() >= 2  # returns near 2 m straight ahead, pushed below r_min, read r_min
    assert (a >= 2.0).all() and (a <= 3.5).all()


@pytest.mark.parametrize("key, value, match", [("range_std", -0.1, "lidar.range_std"), ("r_min", 4.0, "lidar.r_min"),
                                               ("offset", [0.1, 0.0], "lidar.offset")])
def test_lidar_bad_noise_or_offset(key, value, match):
    with pytest.raises(ValueError, match=match):
        coop_nav_v0.parallel_env(lidar={key: value})


@pytest.mark.parametrize("w", [0.0, 1e-9, 0.3, -2.84, 2.84])
def test_kinematics_closed_form_arc(w):
    pose = np.array([[1.0, 2.0, 0.7]])
    v, dt = 0.22, 0.1
    out = integrate_unicycle(pose, np.array([v]), np.array([w]), dt)[0]
    if abs(w) < 1e-6:
        expect = [1.0 + v * dt * np.cos(0.7), 2.0 + v * dt * np.sin(0.7), 0.7]
    else:
        expect = [1.0 + v / w * (np.sin(0.7 + w * dt) - np.sin(0.7)), 2.0 - v / w * (np.cos(0.7 + w * dt) - np.cos(0.7)),
                  0.7 + w * dt]
    np.testing.assert_allclose(out, expect, atol=1e-12)


def test_env_integrates_saturated_actions():
    env = fixed_env([{"start": [1.0, 1.0, 0.0], "goal": [5.0, 5.0]}], width=10.0, height=10.0)
    env.reset(seed=0)
    env.step({"robot_0": np.array([5.0, 5.0])})  # saturates at (v_max, w_max)
    expect = integrate_unicycle(np.array([[1.0, 1.0, 0.0]]), np.array([0.22]), np.array([2.84]), 0.1)
    np.testing.assert_allclose(env.pose, expect)


def test_relative_poses():
    pose = np.array([[0.0, 0.0, np.pi / 2], [1.0, 0.0, 0.0]])
    E = relative_poses(pose)
    np.testing.assert_allclose(E[0, 1], [0.0, -1.0, -np.pi / 2], atol=1e-12)  # j is to i's right
    np.testing.assert_allclose(E[0, 0], 0.0)


def test_points_in_polygon():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert points_in_polygon(np.array([[0.5, 0.5], [1.5, 0.5]]), square).tolist() == [True, False]


# --- episode rules ---------------------------------------------------------------------
def test_robot_robot_collision_ends_episode_for_all():
    env = fixed_env([{"start": [1.0, 1.0, 0.0], "goal": [3.0, 3.0]}, {"start": [1.3, 1.0, np.pi], "goal": [3.0, 0.5]},
                     {"start": [1.0, 3.0, 0.0], "goal": [2.0, 3.5]}])
    env.reset(seed=0)
    go = np.array([1.0, 0.0])
    for _ in range(10):
        _, rew, term, trunc, info = env.step({"robot_0": go, "robot_1": go, "robot_2": STILL})
        if any(term.values()):
            break
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    assert info["robot_0"]["collided"] and info["robot_0"]["collided_with"] == "robot_1"
    assert info["robot_1"]["collided_with"] == "robot_0" and not info["robot_2"]["collided"]
    assert info["robot_2"]["outcome"] == "collision"
    assert rew["robot_0"] < -5 and rew["robot_2"] > -5  # only the colliding robots pay beta_C


def test_wall_and_obstacle_collisions_are_named():
    env = coop_nav_v0.parallel_env(
        "random", layout="fixed", n_agents=2, width=4.0, height=4.0,
        fixed={"robots": [{"start": [0.2, 2.0, np.pi], "goal": [3.0, 3.0]}, {"start": [2.0, 1.0, 0.0], "goal": [3.0, 0.5]}],
               "obstacles": [{"shape": "circle", "center": [2.5, 1.0], "radius": 0.2, "name": "pillar"}]},
    )
    env.reset(seed=0)
    go = np.array([1.0, 0.0])
    while env.agents:
        _, _, _, _, info = env.step({"robot_0": go, "robot_1": go})
    assert info["robot_0"]["collided_with"] == "wall"
    assert info["robot_1"]["collided_with"] in ("pillar", "")


def test_arrival_stop_and_stay_then_success():
    env = fixed_env([{"start": [1.0, 1.0, 0.0], "goal": [1.21, 1.0]}, {"start": [1.0, 3.0, 0.0], "goal": [2.0, 3.0]}],
                    arrival_distance=0.2)
    env.reset(seed=0)
    go = np.array([1.0, 0.0])
    _, rew, term, _, info = env.step({"robot_0": go, "robot_1": go})
    assert info["robot_0"]["arrived"] and not info["robot_1"]["arrived"] and not any(term.values())
    assert rew["robot_0"] > 5  # arrival bonus
    frozen = env.pose[0].copy()
    for _ in range(60):
        _, rew, term, _, info = env.step({"robot_0": np.array([1.0, 1.0]), "robot_1": go})
        np.testing.assert_array_equal(env.pose[0], frozen)  # stops and stays
        if any(term.values()):
            break
    assert info["robot_1"]["arrived"] and info["robot_0"]["outcome"] == "success" and all(term.values())


def test_arrived_robot_is_an_obstacle():
    env = fixed_env([{"start": [1.0, 1.0, 0.0], "goal": [1.0, 1.0]}, {"start": [0.5, 1.0, 0.0], "goal": [3.0, 1.0]}],
                    arrival_distance=0.1)
    env.reset(seed=0)
    go = np.array([1.0, 0.0])
    while env.agents:
        _, _, _, _, info = env.step({"robot_0": go, "robot_1": go})
    assert info["robot_1"]["collided_with"] == "robot_0" and info["robot_1"]["outcome"] == "collision"


def test_timeout_is_truncation_and_marked():
    env = coop_nav_v0.parallel_env(t_max=3)
    env.reset(seed=1)
    for _ in range(3):
        _, _, term, trunc, info = env.step(dict.fromkeys(env.agents, STILL))
    assert all(trunc.values()) and not any(term.values())
    assert info["robot_0"]["outcome"] == "timeout" and info["robot_0"]["TimeLimit.truncated"]
    assert info["robot_0"]["episode_length"] == 3
    with pytest.raises(RuntimeError, match="reset"):
        env.step(dict.fromkeys(env.possible_agents, STILL))


def test_missing_action_is_a_clear_error():
    env = coop_nav_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(KeyError, match="robot_1"):
        env.step({"robot_0": STILL})


@pytest.mark.parametrize("rc", [2.0])
def test_comm_mask_exactly_at_rc(rc):
    robots = [{"start": [1.0, 1.0, 0.0], "goal": [0.5, 0.5]}, {"start": [1.0 + rc, 1.0, 0.0], "goal": [3.5, 0.5]},
              {"start": [1.0, 1.0 + rc + 1e-6, 0.0], "goal": [0.5, 3.5]}]
    env = fixed_env(robots, comm_range=rc, width=6.0, height=6.0, arrival_distance=0.1)
    obs, _ = env.reset(seed=0)
    p = parts(obs, env)
    assert p.comm[0].tolist()[:3] == [1.0, 1.0, 0.0]  # ego, j at exactly R_c, k just beyond
    assert p.present[0].tolist() == [1.0] * 3 + [0.0] * 5
    adj = p.adjacency[0]
    np.testing.assert_array_equal(adj, adj.T)
    assert adj[:3, :3].tolist() == [[1, 1, 0], [1, 1, 0], [0, 0, 1]]
    assert not adj[3:].any() and not adj[:, 3:].any()


def test_observation_is_ego_first_and_in_own_frame():
    robots = [{"start": [1.0, 1.0, np.pi / 2], "goal": [1.0, 3.0]}, {"start": [2.0, 1.0, 0.0], "goal": [4.0, 1.0]}]
    env = fixed_env(robots, width=6.0, height=6.0, arrival_distance=0.1)
    obs, _ = env.reset(seed=0)
    p0, p1 = parts(obs, env, "robot_0"), parts(obs, env, "robot_1")
    lay = env.layout
    goal0 = p0.nodes[0, 0, lay.goal_slice]
    np.testing.assert_allclose(goal0, [2.0 / 3.0, 0.0, 0.0], atol=1e-6)  # goal straight ahead, 2 m / 3
    np.testing.assert_allclose(p0.poses[0, 1], [0.0, -1.0 / 3.0, -0.5], atol=1e-6)  # robot_1 1 m to its right
    np.testing.assert_array_equal(p0.nodes[0, 1], p1.nodes[0, 0])  # slot 1 of robot_0 is robot_1's node
    np.testing.assert_allclose(p0.poses[0, 0], 0.0)


def test_seed_reproduces_episode_bit_for_bit():
    def run(seed):
        env = coop_nav_v0.parallel_env(n_agents=5)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        rows = [np.stack(list(obs.values()))]
        while env.agents:
            obs, rew, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
            rows.append(np.concatenate([np.stack(list(obs.values())).ravel(), list(rew.values())]))
        return np.concatenate([r.ravel() for r in rows])

    np.testing.assert_array_equal(run(11), run(11))
    assert not np.array_equal(run(11)[:100], run(12)[:100])


@pytest.mark.parametrize("scenario", scenario_names())
@pytest.mark.parametrize("n", [1, 2, 5, 8])
def test_every_scenario_every_n_gives_valid_worlds(scenario, n):
    fixed_n = {"n_agents_choices": []} if load_scenario(scenario).n_agents_choices else {}  # N robots in every episode
    env = coop_nav_v0.parallel_env(scenario, n_agents=n, **fixed_n)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        w, r = env.world, env.robot.radius
        assert w.starts.shape == (n, 3) and w.goals.shape == (n, 2)
        assert (w.clearance(w.starts[:, :2]) >= r).all()
        assert (w.clearance(w.goals) > 0).all()
        if n > 1:
            d = np.linalg.norm(w.starts[:, None, :2] - w.starts[None, :, :2], axis=-1) + np.eye(n) * 9
            assert d.min() >= 2 * r
        assert len(obs) == n and all(o.shape == (env.layout.size,) for o in obs.values())
        assert all(np.isfinite(o).all() for o in obs.values())


def test_overrides_win_over_file():
    cfg = load_scenario("random", n_agents=6, reward={"beta_C": -20.0}, lidar={"n_beams": 24})
    assert cfg.n_agents == 6 and cfg.reward.beta_C == -20.0 and cfg.reward.beta_A == 10.0 and cfg.lidar.n_beams == 24
    env = coop_nav_v0.parallel_env(n_agents=6, lidar={"n_beams": 24})
    assert env.layout == ObsLayout(8, 24)


# --- ir-sim worlds ---------------------------------------------------------------------
def test_irsim_sample_world_loads():
    env = coop_nav_v0.parallel_env(str(SAMPLE))
    env.reset(seed=0)
    assert env.possible_agents == ["robot_0", "robot_1"]
    assert env.config.arrival_distance == 0.3 and env.config.width == 8.0 and not env.config.boundary_walls
    assert sorted(env.world.shape_names) == sorted(["box", "ramp", "wall_south", "wall_east", "wall_north", "wall_west"])
    np.testing.assert_allclose(env.world.starts[1], [1.0, 5.0, -0.5])
    box = env.world.polygons[env.world.shape_names.index("box")]
    np.testing.assert_allclose(box.mean(axis=0), [2.6, 4.3])  # rectangle placed by its state
    ramp = env.world.polygons[env.world.shape_names.index("ramp")]
    c, s = np.cos(0.2), np.sin(0.2)
    np.testing.assert_allclose(ramp[1], [5.3 + 1.1 * c, 0.7 + 1.1 * s])  # polygon vertices rotated, then moved
    parallel_api_test(env, num_cycles=50)


def test_irsim_beam_layout_right_to_left(tmp_path):
    # one robot facing +x with an obstacle on its left only: the last beams (left) see it
    text = SAMPLE.read_text().split("\nobstacle:")[0] + "\n"
    text = text.replace("state: [1.0, 5.0, -0.5]", "state: [7.0, 3.0, 0.0]")
    text += "obstacle:\n  - {name: 'box', shape: {name: 'circle', radius: 0.3}, state: [1.0, 1.8, 0.0]}\n"
    path = tmp_path / "w.yaml"
    path.write_text(text)
    env = coop_nav_v0.parallel_env(str(path))
    obs, _ = env.reset(seed=0)
    ranges = parts(obs, env).nodes[0, 0, env.layout.lidar_slice] * 3.5
    assert ranges[-1] < 1.0 and ranges[0] == pytest.approx(3.5)


@pytest.mark.parametrize(
    "edit, match",
    [
        (("shape: {name: 'circle', radius: 0.4}", "shape: {name: 'circle', radius: 0.4, colour: red}"), "colour"),
        (("kinematics: {name: 'diff'}", "kinematics: {name: 'omni'}"), "kinematics"),
        (("height: 6.0", "height: 6.0\n  foo: 1"), "foo"),
        (("goal: [7.0, 5.0, 0.0]", "goal: [4.0, 3.0, 0.0]"), r"robots\[0\]\.goal"),
    ],
)
def test_irsim_bad_input_names_the_key(tmp_path, edit, match):
    path = tmp_path / "bad.yaml"
    path.write_text(SAMPLE.read_text().replace(*edit, 1))
    with pytest.raises(ValueError, match=match):
        coop_nav_v0.parallel_env(str(path))


# --- bad scenario input ----------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_agnets": 3}, "unknown key 'n_agnets'; did you mean 'n_agents'"),
        ({"n_agents": 9}, "n_agents"),
        ({"reward": {"beta_c": 1.0}}, "did you mean 'beta_C'"),
        ({"robot": {"radius": -0.1}}, "radius"),
        ({"layout": "maze"}, "layout"),
        ({"t_max": "long"}, "t_max"),
        ({"layout": "fixed", "fixed": {"robots": [{"start": [1, 1, 0], "goal": [2, 2]}],
                                       "obstacles": [{"shape": "circle", "center": [2, 2], "radius": 0.5}]}},
         r"fixed.robots\[0\].goal"),
        ({"layout": "fixed", "fixed": {"robots": [{"start": [1, 1, 0], "goal": [2, 2]}],
                                       "obstacles": [{"shape": "circle", "center": [4, 4], "radius": -0.5}]}},
         "radius"),
    ],
)
def test_bad_scenario_input_names_the_key(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        coop_nav_v0.parallel_env(**kwargs)


def test_unknown_scenario_and_missing_file():
    with pytest.raises(ValueError, match="swap"):
        coop_nav_v0.parallel_env("swop")
    with pytest.raises(FileNotFoundError, match=r"nope\.yaml"):
        coop_nav_v0.parallel_env("nope.yaml")


def test_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        coop_nav_v0.parallel_env(render_mode="video")


# --- rendering -------------------------------------------------------------------------
def test_render_rgb_array_and_gif(tmp_path):
    from PIL import Image

    from envs.rendering import episode_gif

    env = coop_nav_v0.parallel_env(render_mode="rgb_array", t_max=6)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0
    out = tmp_path / "ep.gif"
    info = episode_gif(env, out, seed=0, every=1)
    assert info["outcome"] in ("timeout", "collision", "success")
    with Image.open(out) as gif:
        assert gif.n_frames >= 2
    env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"scenario": "sudden_stop", "n_agents": 8, "width": 6.0}, "sudden_stop"),
        ({"scenario": "swap", "width": 3.0, "height": 3.0}, "swap layout: robot 0's start"),
    ],
)
def test_generated_layouts_are_checked(kwargs, match):
    with pytest.raises(ValueError, match=match):
        coop_nav_v0.parallel_env(**kwargs)


def test_fixed_layout_file_keeps_its_own_n_agents(tmp_path):
    path = tmp_path / "two.yaml"
    path.write_text(yaml.safe_dump({"layout": "fixed", "n_agents": 1, "boundary_walls": False, "fixed": {"robots": [
        {"start": [1, 1, 0], "goal": [2, 2]}, {"start": [3, 3, 0], "goal": [4, 4]}]}}))
    assert coop_nav_v0.parallel_env(str(path)).possible_agents == ["robot_0"]
    assert len(coop_nav_v0.parallel_env(str(path), n_agents=2).possible_agents) == 2


def test_unseeded_vec_env_worlds_differ():
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=2), 3, seed=None)
    obs = venv.reset()
    assert not np.allclose(obs[0], obs[2]) and not np.allclose(obs[2], obs[4])


def test_single_robot_min_separation_is_nan():
    env = coop_nav_v0.parallel_env(n_agents=1, t_max=2)
    env.reset(seed=0)
    for _ in range(2):
        _, _, _, _, info = env.step({"robot_0": STILL})
    assert np.isnan(info["robot_0"]["min_separation"])
