"""Zero-shot to more robots (gbsrl_sb3.run.scale): grown worlds keep the training density,
rebuilt policies keep their weights and act exactly as before on the same robots."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import PPO

from envs import coop_nav_v0
from envs.scenario import load_scenario
from gbsrl_sb3.cli import main as gbsrl_main
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.policies import GraphActorCriticPolicy
from gbsrl_sb3.run.scale import grown_world, trip_bounds, with_layout
from gbsrl_sb3.store.rundir import read_csv
from gbsrl_sb3.vec_env import make_vec_env

ROOT = Path(__file__).resolve().parents[1]
OURS = ROOT / "results" / "random" / "runs" / "ours" / "seed0"  # trained on random, whose world grows with N


@pytest.mark.parametrize("n", [5, 16, 32])
def test_grown_world_keeps_robot_and_obstacle_density(n):
    train = load_scenario("random")  # 4 robots, 2 + 2 obstacles, 6 x 6 m
    world = load_scenario("random", **grown_world(train, n))
    area, area0 = world.width * world.height, train.width * train.height
    assert world.n_agents == n and world.n_max == max(n, train.n_max)
    assert n / area == pytest.approx(train.n_agents / area0)
    obstacles = world.random.n_circles + world.random.n_rectangles
    assert abs(obstacles / area - 4 / area0) <= 0.5 / area + 1e-12  # rounded to whole obstacles
    assert world.position_scale == 3.0  # half the training side: relative goals read as in training
    assert world.comm_range == train.comm_range and world.lidar == train.lidar
    env = coop_nav_v0.parallel_env(world)
    env.reset(seed=0)  # the random layout can place them (feasible by construction)
    assert len(env.world.circles) == world.random.n_circles


def test_grown_world_observation_keeps_the_training_scale():
    train = load_scenario("random")
    env = coop_nav_v0.parallel_env(load_scenario("random", **grown_world(train, 16)))
    obs, _ = env.reset(seed=3)
    nodes = env.layout.split(np.stack(list(obs.values()))).nodes  # [N, n_max, node_dim]
    gx, gy = nodes[:, 0, env.layout.goal_slice][:, :2].T * 3.0  # metres, robot frame
    np.testing.assert_allclose(np.hypot(gx, gy), np.linalg.norm(env.world.goals - env.pose[:, :2], axis=1), rtol=1e-5)


@pytest.mark.parametrize("layout", ["corridor", "sudden_stop"])
def test_fixed_geometry_layouts_do_not_grow(layout):
    with pytest.raises(ValueError, match="fixed geometry"):
        grown_world(load_scenario(layout), 16)
    with pytest.raises(ValueError, match="more robots than training"):
        grown_world(load_scenario("random"), 4)


def rows_of(n_max, seed=5):
    env = coop_nav_v0.parallel_env(n_agents=4, n_max=n_max)
    obs, _ = env.reset(seed=seed)
    return np.stack(list(obs.values()))


@pytest.mark.parametrize("kwargs", [{}, {"gat_layers": 2, "critic_graph": "comm"}])
def test_rebuilt_policy_acts_and_values_exactly_as_before(kwargs):
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=4), 1, seed=0)
    model = PPO(GraphActorCriticPolicy, venv, policy_kwargs={"d_model": 16, **kwargs}, n_steps=8, batch_size=8, seed=0)
    big = with_layout(model.policy, ObsLayout(16, 36))
    assert big.observation_space.shape == (ObsLayout(16, 36).size,) and big.layout.n_max == 16
    small_rows, big_rows = rows_of(8), rows_of(16)  # the same 4 robots, 4 or 12 padding slots
    a, _ = model.policy.predict(small_rows, deterministic=True)
    b, _ = big.predict(big_rows, deterministic=True)
    np.testing.assert_allclose(a, b, atol=1e-6)
    import torch as th

    with th.no_grad():
        v_small = model.policy.predict_values(th.as_tensor(small_rows))
        v_big = big.predict_values(th.as_tensor(big_rows))
    np.testing.assert_allclose(v_small.numpy(), v_big.numpy(), atol=1e-5)
    with pytest.raises(ValueError, match="the policy reads 36 beams"):
        with_layout(model.policy, ObsLayout(16, 24))


def test_mlp_actor_cannot_grow_mlp_critic_is_left_out():
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=4), 1, seed=0)
    mlp_actor = PPO(GraphActorCriticPolicy, venv, policy_kwargs={"actor": "mlp", "d_model": 16}, n_steps=8, batch_size=8)
    with pytest.raises(ValueError, match="needs the attention actor"):
        with_layout(mlp_actor.policy, ObsLayout(16, 36))
    mlp_critic = PPO(GraphActorCriticPolicy, venv, policy_kwargs={"critic": "mlp", "d_model": 16}, n_steps=8, batch_size=8)
    with pytest.warns(UserWarning, match="critic's weights depend on n_max"):
        big = with_layout(mlp_critic.policy, ObsLayout(16, 36))
    a, _ = mlp_critic.policy.predict(rows_of(8), deterministic=True)
    np.testing.assert_allclose(big.predict(rows_of(16), deterministic=True)[0], a, atol=1e-6)
    with pytest.raises(ValueError, match="no observation layout"):
        with_layout(PPO("MlpPolicy", venv, n_steps=8, batch_size=8).policy, ObsLayout(16, 36))


@pytest.mark.skipif(not (OURS / "model.zip").is_file(), reason="the shipped ours run is not in this checkout")
def test_evaluate_beyond_n_max_grows_the_world_and_writes_its_size(tmp_path, capsys):
    out = tmp_path / "eval.csv"
    gbsrl_main(["evaluate", str(OURS), "--n-agents", "4", "12", "--arrival", "1.0", "--episodes", "2", "--out", str(out)])
    rows = read_csv(out)
    assert [(int(r["n_agents"]), float(r["width"])) for r in rows] == [(4, 6.0), (12, pytest.approx(6 * math.sqrt(3)))]
    assert " 12 10.4x10.4 " in capsys.readouterr().out
    episodes = read_csv(tmp_path / "eval_episodes.csv")
    assert len(episodes) == 4 and sorted(float(e["height"]) for e in episodes) == pytest.approx([6.0, 6.0, 6 * math.sqrt(3),
                                                                                                  6 * math.sqrt(3)])


@pytest.mark.parametrize("n", [16, 64, 128])
def test_task_rule_keeps_every_robots_training_task(n):
    """The task rule: the density rule's world, tiled into training worlds (every trip within the
    training distances, own positions about the tile's centre), the training time limit (the
    longest trip does not grow), nearest rows of the trained slot count."""
    train = load_scenario("random")
    keys = grown_world(train, n, rule="task")
    dense = grown_world(train, n)
    assert {k: v for k, v in keys.items() if k not in ("random", "t_max", "max_neighbours", "n_max")} == \
        {k: v for k, v in dense.items() if k not in ("random", "n_max")}
    assert keys["t_max"] == train.t_max and keys["max_neighbours"] == 7 and keys["n_max"] == 8
    assert keys["random"] == {**dense["random"], "tile": [6.0, 6.0]}
    world = load_scenario("random", **keys)
    env = coop_nav_v0.parallel_env(world)
    env.reset(seed=1)
    trips = np.linalg.norm(env.world.goals - env.world.starts[:, :2], axis=1)
    assert ((trips >= 2.0) & (trips <= 5.0)).all() and trip_bounds(world) == (2.0, 5.0)
    assert env.layout == ObsLayout(8, 36, nearest=True)
    assert np.abs(env.world.starts[:, :2] - env.world.origins).max() <= 3.0 * math.sqrt(2)


def test_task_rule_time_limit_grows_with_the_swap_ring_and_bad_rules_are_named():
    train = load_scenario("swap")
    keys = grown_world(train, 16, rule="task", max_neighbours=3)
    assert keys["t_max"] == math.ceil(train.t_max * 2.0) and keys["max_neighbours"] == 3 and keys["n_max"] == 4
    assert trip_bounds(load_scenario("swap", **keys)) == (2 * train.swap.radius * 2, 2 * train.swap.radius * 2)
    assert grown_world(load_scenario("random"), 16, max_neighbours=5)["n_max"] == 6  # density rule, nearest rows
    world_time = grown_world(train, 16, rule="task_world")
    assert world_time["t_max"] == keys["t_max"]  # the ring's diameter grows as the side: the same limit
    random = grown_world(load_scenario("random"), 64, rule="task_world")
    assert random["t_max"] == 400 * 4 and random["random"]["tile"] == [6.0, 6.0] and random["max_neighbours"] == 7
    with pytest.raises(ValueError, match=r"rule: 'tiles' is not one of \['density', 'task', 'task_world'\]"):
        grown_world(train, 16, rule="tiles")
    tiled = load_scenario("random", random={"tile": [3.0, 3.0]})
    with pytest.raises(ValueError, match="already tiled"):
        grown_world(tiled, 16, rule="task")


@pytest.mark.parametrize("kwargs", [{}, {"gat_layers": 2, "critic_graph": "comm"}])
def test_nearest_layout_rebuild_keeps_the_actor_and_reads_values_per_world(kwargs):
    """A policy rebuilt for nearest rows acts with the same weights; its GAT critic puts a world back
    together from the rows and gives the values of the full rows (K covers every robot here), and a
    batch that is not whole worlds is an error, not another function's values."""
    import torch as th

    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=4), 1, seed=0)
    model = PPO(GraphActorCriticPolicy, venv, policy_kwargs={"d_model": 16, **kwargs}, n_steps=8, batch_size=8, seed=0)
    near = with_layout(model.policy, ObsLayout(8, 36, nearest=True))
    env = coop_nav_v0.parallel_env(n_agents=4, n_max=8, max_neighbours=7, comm_range=20.0)  # every robot near
    rows = np.stack(list(env.reset(seed=5)[0].values()))
    full = np.stack(list(coop_nav_v0.parallel_env(n_agents=4, n_max=8, comm_range=20.0).reset(seed=5)[0].values()))
    np.testing.assert_allclose(near.predict(rows, deterministic=True)[0], model.policy.predict(full, deterministic=True)[0],
                               atol=1e-6)  # the slots nearest first instead of in robot order: float rounding
    assert model.policy.rows_per_world(th.as_tensor(full)) == 4 and near.rows_per_world(th.as_tensor(rows)) == 4
    assert near.needs_whole_worlds and not model.policy.needs_whole_worlds
    with th.no_grad():
        np.testing.assert_allclose(near.predict_values(th.as_tensor(np.concatenate([rows, rows]))).numpy(),
                                   np.tile(model.policy.predict_values(th.as_tensor(full)).numpy(), (2, 1)), atol=1e-5)
        with pytest.raises(ValueError, match="reads whole worlds"):
            near.predict_values(th.as_tensor(rows[1:]))
        near.know_values(rows, np.arange(4.0))  # what MAPPO hands over for SB3's one-row bootstrap
        assert float(near.predict_values(th.as_tensor(rows[2:3]))) == 2.0
        with pytest.raises(ValueError, match="reads whole worlds"):
            near.predict_values(th.as_tensor(rows[2:3] + 1.0))
