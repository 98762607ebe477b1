"""Neighbour search in a grid (envs.neighbours, the LiDAR's grid in envs.lidar_jit) and the sparse
engine of ``max_neighbours`` (envs.engine): the same results as the all-pairs computation, bit for bit,
and rows over the K nearest robots within R_c."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from envs import coop_nav_v0, lidar_jit
from envs.engine import WorldBatch
from envs.geometry import cast_rays
from envs.neighbours import CellList, box_of_points, grid_shape, near_pairs
from envs.scenario import load_scenario, tile_sides
from envs.worlds import WorldSampler


def brute_pairs(pos, radius):
    """Every ordered pair i != j of every world within radius, with the engine's dense distances."""
    d = np.hypot(pos[..., :, None, 0] - pos[..., None, :, 0], pos[..., :, None, 1] - pos[..., None, :, 1])
    w, i, j = np.nonzero((d <= radius) & ~np.eye(pos.shape[1], dtype=bool))
    return w, i, j, d[w, i, j]


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 3), st.integers(1, 60), st.floats(0.05, 5.0), st.floats(2.0, 40.0))
def test_near_pairs_are_the_all_pairs_within_radius(seed, w, n, radius, side):
    """Every pair within the radius, none beyond, the dense distances' bits; points outside the
    grid (and on cell borders) included."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-2.0, side + 2.0, (w, n, 2))
    pos[0, : n // 3] = np.round(pos[0, : n // 3] / radius) * radius  # on cell borders
    size = np.full((w, 2), side)
    got, want = near_pairs(pos, size, radius), brute_pairs(pos, radius)
    for g, e in zip(got, want):
        assert g.dtype.kind == e.dtype.kind and g.tobytes() == e.astype(g.dtype).tobytes()


def test_cell_list_hand_computed():
    """Boxes in a 2 x 2 grid of 1 m cells: a point finds exactly the boxes touching its cell."""
    side, nx, ny = grid_shape(np.array([2.0, 2.0]), 1.0)
    assert (side, nx, ny) == (1.0, 2, 2)
    boxes = np.array([[0.1, 0.1, 0.2, 0.2],  # cell (0, 0)
                      [0.5, 0.5, 1.5, 0.8],  # cells (0, 0), (1, 0)
                      [1.2, 1.2, 1.8, 1.8]])  # cell (1, 1)
    cells = CellList(boxes, np.zeros(3, dtype=int), side, nx, ny, ids=np.array([10, 11, 12]))
    box, point = cells.query(np.array([[0.9, 0.3], [1.5, 0.2], [1.5, 1.5], [5.0, 5.0], [-1.0, 0.5]]), np.zeros(5, dtype=int))
    assert list(zip(point.tolist(), box.tolist())) == [(0, 10), (0, 11), (1, 11), (2, 12), (3, 12), (4, 10), (4, 11)]
    assert box_of_points(np.array([[1.0, 2.0]]), 0.5).tolist() == [[0.5, 1.5, 1.5, 2.5]]
    with pytest.raises(ValueError, match="cell: a grid cell needs a side > 0"):
        grid_shape(np.array([2.0, 2.0]), 0.0)


def big_scene(seed, side):
    """A LiDAR scene in a large world: many robots, segments (a border wall among them), circles,
    far padding, robots outside the world and inside circles."""
    rng = np.random.default_rng(seed)
    w, r, s, c = rng.integers(1, 3), rng.integers(1, 50), rng.integers(0, 60), rng.integers(0, 40)
    origins = rng.uniform(-1, side + 1, (w, r, 2)).astype(np.float32)
    angles = rng.uniform(-np.pi, np.pi, (w, r, 36)).astype(np.float32)
    a = rng.uniform(0, side, (w, s, 1, 2))
    segments = np.concatenate([a, a + rng.uniform(-3, 3, (w, s, 1, 2))], axis=2).astype(np.float32)
    if s > 2:
        segments[0, 0] = [[0.0, 0.0], [side, 0.0]]  # a wall along the whole border
        segments[0, 1] = 1e6  # far padding
    circles = np.concatenate([rng.uniform(0, side, (w, c, 2)), rng.uniform(0, 1, (w, c, 1))], -1).astype(np.float32)
    if c:
        circles[0, 0, :2] = origins[0, 0]  # an origin inside a circle
    return origins, angles, segments, circles, np.full((w, 2), side)


@pytest.mark.skipif(not lidar_jit.AVAILABLE, reason="numba does not import here")
@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(3.0, 40.0), st.integers(1, 20))
def test_grid_lidar_is_the_dense_lidar_bit_for_bit(seed, side, min_cells):
    """The LiDAR through the grid returns the dense cast's ranges, with a mask, without, and with
    the robots' own footprints left out by ``own`` instead of a mask."""
    origins, angles, segments, circles, size = big_scene(seed, side)
    mask = np.random.default_rng(seed).random((origins.shape[1], circles.shape[1])) > 0.1
    for m in (mask, None):
        want = cast_rays(origins, angles, segments, circles, 3.5, m)
        got = lidar_jit.cast_rays_jit(origins, angles, segments, circles, 3.5, m, sizes=size, min_cells=min_cells)
        assert got.tobytes() == want.tobytes()
    r, c = origins.shape[1], circles.shape[1]
    if c >= r:
        own = np.ones((r, c), dtype=bool)
        own[np.arange(r), c - r + np.arange(r)] = False
        want = cast_rays(origins, angles, segments, circles, 3.5, own)
        for sizes in (size, None):
            got = lidar_jit.cast_rays_jit(origins, angles, segments, circles, 3.5, own=c - r, sizes=sizes, min_cells=1)
            assert got.tobytes() == want.tobytes()


@pytest.mark.skipif(not lidar_jit.AVAILABLE, reason="numba does not import here")
def test_grid_lidar_hand_computed_in_a_large_world():
    """A robot at (50, 50) of a 100 m world facing +x: a wall 2 m ahead, a circle of radius 0.5 at
    3 m behind (beam pi), nothing to its left; far shapes in other cells do not count."""
    origins = np.array([[[50.0, 50.0]]], dtype=np.float32)
    angles = np.array([[[0.0, np.pi / 2, np.pi]]], dtype=np.float32)
    segments = np.array([[[[52.0, 40.0], [52.0, 60.0]], [[10.0, 50.0], [10.0, 60.0]]]], dtype=np.float32)
    circles = np.array([[[47.0, 50.0, 0.5], [90.0, 90.0, 1.0]]], dtype=np.float32)
    got = lidar_jit.cast_rays_jit(origins, angles, segments, circles, 3.5, sizes=np.array([[100.0, 100.0]]), min_cells=1)
    np.testing.assert_allclose(got[0, 0], [2.0, 3.5, 2.5], atol=1e-5)


def sparse_and_dense(n, side, k, **extra):
    """The same random scenario with every robot in every row, and with K-nearest rows."""
    base = dict(n_agents=n, width=side, height=side, **extra)
    return (load_scenario("random", n_max=max(n, 8), **base),
            load_scenario("random", n_max=k + 1, max_neighbours=k, **base))


def drive_both(dense, sparse, n_worlds, steps, seed):
    """Step a dense and a sparse batch with the same worlds and actions; yield both after every step."""
    sampler = WorldSampler(dense)
    a, b = WorldBatch(dense, n_worlds), WorldBatch(sparse, n_worlds)
    rngs = [[np.random.default_rng(seed + k) for k in range(n_worlds)] for _ in range(2)]
    for batch, gens in zip((a, b), rngs):
        batch.noise_rngs = gens
        batch.load(list(range(n_worlds)), [sampler.draw(g) for g in gens])
    act = np.random.default_rng(seed)
    for _ in range(steps):
        u = act.uniform(-1, 1, (n_worlds, dense.n_agents, 2))
        u[..., 0] = np.abs(u[..., 0])
        out_a, out_b = a.step(u), b.step(u)
        yield a, b, out_a, out_b
        ended = np.flatnonzero(out_a[2] | out_a[3])
        for batch, gens in zip((a, b), rngs):
            if len(ended):
                batch.load(ended, [sampler.draw(gens[k]) for k in ended])


@pytest.mark.parametrize("n, side, k, extra", [
    (4, 6.0, 7, {}), (24, 14.7, 3, {"random": {"n_circles": 12, "n_rectangles": 12}}),
    (40, 19.0, 7, {"random": {"n_circles": 20, "n_rectangles": 20, "max_tries": 20000}}),
    (12, 10.4, 2, {"lidar": {"range_std": 0.05, "angle_std": 0.01}, "random": {"n_circles": 6, "n_rectangles": 6}}),
])
def test_sparse_engine_physics_is_the_dense_engine_bit_for_bit(n, side, k, extra):
    """Poses, ranges, rewards, collisions and what was hit, arrivals, ends and the smallest
    separation: the sparse engine (grid pairs and collision candidates) gives the dense one's bits,
    through resets of every outcome."""
    dense, sparse = sparse_and_dense(n, side, k, t_max=40, arrival_distance=2.5, **extra)
    outcomes = set()
    for a, b, out_a, out_b in drive_both(dense, sparse, 3, 120, seed=7):
        for x, y in zip(out_a, out_b):
            assert x.tobytes() == y.tobytes()
        assert a.pose.tobytes() == b.pose.tobytes() and a.ranges.tobytes() == b.ranges.tobytes()
        assert a.collided_with == b.collided_with and a.min_separation.tobytes() == b.min_separation.tobytes()
        assert a.infos(out_a[1]) == b.infos(out_b[1])
        outcomes |= {"collision" if out_a[1][w].any() else ("timeout" if out_a[3][w] else "success")
                     for w in np.flatnonzero(out_a[2] | out_a[3])}
    assert {"collision", "timeout"} <= outcomes


def test_separation_of_robots_far_apart_is_the_dense_one():
    """No pair within R_c: the sparse engine falls back to all pairs of that world."""
    dense, sparse = sparse_and_dense(2, 20.0, 1, random={"n_circles": 0, "n_rectangles": 0,
                                                         "min_goal_distance": 3.0, "max_goal_distance": 25.0})
    a, b = WorldBatch(dense, 1), WorldBatch(sparse, 1)
    world = WorldSampler(dense).draw(np.random.default_rng(0))
    world.starts[:, :2] = [[2.0, 2.0], [15.0, 15.0]]
    a.load([0], [world])
    b.load([0], [world])
    assert b.min_separation[0] == a.min_separation[0] == pytest.approx(13 * np.sqrt(2))


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 9))
def test_nearest_rows_hold_the_k_nearest_within_rc_as_the_dense_rows_do(seed, k):
    """Slot 0 the ego, then the K nearest robots within R_c by distance (ties by index), padding
    after; every slot's node, E_ij, masks and adjacency are the dense row's entries for that robot."""
    dense, sparse = sparse_and_dense(24, 12.0, k, random={"n_circles": 6, "n_rectangles": 6})
    a, b = WorldBatch(dense, 2), WorldBatch(sparse, 2)
    for batch in (a, b):
        batch.load([0, 1], [WorldSampler(dense).draw(np.random.default_rng(seed + s)) for s in range(2)])
    rows_a, rows_b = a.observe().reshape(48, -1), b.observe().reshape(48, -1)
    pa, pb = a.layout.split(rows_a), b.layout.split(rows_b)
    slots = b.neighbour_slots(slice(None))
    d = a.dists
    for row in range(48):
        w, i = divmod(row, 24)
        others = [j for j in np.argsort(d[w, i], kind="stable") if j != i and d[w, i, j] <= dense.comm_range][:k]
        assert slots[row].tolist() == [i, *others] + [-1] * (k - len(others))
        dense_slot = {j: int(np.flatnonzero(a._order[i] == j)[0]) for j in [i, *others]}
        for s, j in enumerate([i, *others]):
            assert pb.nodes[row, s].tobytes() == pa.nodes[row, dense_slot[j]].tobytes()
            assert pb.poses[row, s].tobytes() == pa.poses[row, dense_slot[j]].tobytes()
            for t, jj in enumerate([i, *others]):
                assert pb.adjacency[row, s, t] == pa.adjacency[row, dense_slot[j], dense_slot[jj]]
        m = len(others) + 1
        assert pb.comm[row, :m].all() and pb.present[row, :m].all()
        assert not pb.comm[row, m:].any() and not pb.present[row, m:].any() and not pb.nodes[row, m:].any()
        assert not pb.adjacency[row, m:].any() and not pb.adjacency[row, :, m:].any()


def test_a_full_row_policy_acts_the_same_on_nearest_rows():
    """The attention actor reads only the ego and the robots within R_c: on K-nearest rows with K at
    least every robot's neighbour count, a policy built for full rows acts as on the full rows."""
    import torch as th
    from stable_baselines3 import PPO

    from gbsrl_sb3.nn.policies import GraphActorCriticPolicy
    from gbsrl_sb3.run.scale import with_layout
    from gbsrl_sb3.vec_env import make_vec_env

    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=4), 1, seed=0)
    model = PPO(GraphActorCriticPolicy, venv, policy_kwargs={"d_model": 16}, n_steps=8, batch_size=8, seed=0)
    dense, sparse = sparse_and_dense(24, 12.0, 7, random={"n_circles": 6, "n_rectangles": 6})
    a, b = coop_nav_v0.parallel_env(dense), coop_nav_v0.parallel_env(sparse)
    obs_a, obs_b = a.reset(seed=3)[0], b.reset(seed=3)[0]
    assert (a.dists <= dense.comm_range).sum(axis=1).max() - 1 <= 7  # K covers every neighbourhood here
    big, near = with_layout(model.policy, a.layout), with_layout(model.policy, b.layout)
    with th.no_grad():
        act_a = big.predict(np.stack(list(obs_a.values())), deterministic=True)[0]
        act_b = near.predict(np.stack(list(obs_b.values())), deterministic=True)[0]
    np.testing.assert_allclose(act_b, act_a, atol=1e-5)


def test_nearest_rows_name_their_robots_and_the_critic_reads_each_world_once():
    """Nearest rows hold who is in each slot; the GAT critic puts a world back together from them: the
    graph whose edges join every robot to the K it holds (both ways), hand-built here from the engine's
    neighbour slots, and not the row-by-row GAT over each ego's neighbourhood."""
    import torch as th

    from gbsrl_sb3.layout import ObsLayout
    from gbsrl_sb3.nn.extractors import GraphCriticExtractor, nearest_rows_per_world

    dense, sparse = sparse_and_dense(10, 6.0, 2, comm_range=20.0)  # every robot within R_c, K = 2 of 9
    a, b = coop_nav_v0.parallel_env(dense), coop_nav_v0.parallel_env(sparse)
    full = np.stack(list(a.reset(seed=4)[0].values()))
    rows = np.stack(list(b.reset(seed=4)[0].values()))
    lay = ObsLayout(3, 36, nearest=True)
    assert b.layout == lay and rows.shape == (10, lay.size)
    slots = b.batch.neighbour_slots(slice(None))  # [10, 3] the ego, then its 2 nearest
    np.testing.assert_array_equal(lay.split(rows).robots, slots + 1)
    critic = GraphCriticExtractor(b.observation_space(b.agents[0]), layout=lay, d_model=8, n_heads=2, gat_layers=2)
    adjacency = np.zeros((10, 10), np.float32)
    adjacency[np.repeat(np.arange(10), 3), slots.ravel()] = 1.0
    adjacency = np.maximum(adjacency, adjacency.T)
    nodes = th.as_tensor(ObsLayout(10, 36).split(full).nodes[:1])  # [1, 10, F] every robot, from robot 0's full row
    with th.no_grad():
        want = critic.net.forward_nodes(nodes, th.ones(1, 10), th.as_tensor(adjacency)[None])[0]
        got = critic(th.as_tensor(rows))
        parts = critic.parts(th.as_tensor(rows))
        alone = critic.net(parts.nodes, parts.present, parts.adjacency)  # each ego's neighbourhood only
    np.testing.assert_allclose(got.numpy(), want.numpy(), atol=1e-5)
    assert not np.allclose(got.numpy(), alone.numpy(), atol=1e-3)
    two = th.as_tensor(np.concatenate([rows, rows]))
    assert nearest_rows_per_world(critic.parts(two)) == 10
    assert nearest_rows_per_world(critic.parts(two[th.randperm(20, generator=th.Generator().manual_seed(0))])) is None
    swapped = rows.copy()
    swapped[[3, 4]] = rows[[4, 3]]  # two robots' rows exchanged: their slots no longer name them
    assert nearest_rows_per_world(critic.parts(th.as_tensor(swapped))) is None
    assert nearest_rows_per_world(critic.parts(th.as_tensor(rows[:7]))) is None
    assert nearest_rows_per_world(critic.parts(th.as_tensor(rows)), 5) is None  # told N = 5: not worlds of 5
    critic.world_size = 10  # as MAPPO tells it: a batch of another size is refused, whatever its rows hold
    with pytest.raises(ValueError, match="reads whole worlds"):
        critic(th.as_tensor(rows[:5]))


def test_sparse_engine_holds_no_n_by_n_array():
    """Memory linear in N: no array of the sparse batch has N^2 entries (the dense one does)."""
    dense, sparse = sparse_and_dense(64, 24.0, 7, random={"n_circles": 32, "n_rectangles": 32})
    for cfg, quadratic in ((dense, True), (sparse, False)):
        env = coop_nav_v0.parallel_env(cfg)
        env.reset(seed=0)
        env.step({agent: np.array([1.0, 0.0]) for agent in env.agents})
        sizes = [v.size for v in vars(env.batch).values() if isinstance(v, np.ndarray)]
        assert (max(sizes) >= 64 * 64) == quadratic
        assert env.observation_space("robot_0").shape == (env.layout.size,)


@pytest.mark.parametrize("kwargs, match", [
    ({"max_neighbours": 0, "n_max": 1}, "max_neighbours: must be an integer >= 1"),
    ({"max_neighbours": 2.5}, "max_neighbours: 2.5 matches none of int"),
    ({"max_neighbours": 3}, "n_max: with max_neighbours=3 a row holds the ego and 3 neighbours, n_max must be 4, got 8"),
    ({"random": {"tile": [6.0]}}, r"random.tile: \[6.0\] matches none of tuple"),
    ({"random": {"tile": [6.0, -1.0]}}, "random.tile: must be two sides > 0"),
    ({"random": {"tile": [0.5, 0.5]}}, "random.tile: a tile needs both sides > 2"),
])
def test_bad_neighbour_and_tile_keys_name_the_key(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        load_scenario("random", **kwargs)


def test_many_robots_beyond_n_max_with_nearest_rows():
    cfg = load_scenario("random", n_agents=100, n_max=8, max_neighbours=7, width=30.0, height=30.0)
    assert cfg.n_agents == 100 and coop_nav_v0.parallel_env(cfg).layout.n_max == 8


@pytest.mark.parametrize("n, side", [(16, 12.0), (12, 6 * np.sqrt(3)), (5, 6.0)])
def test_tiled_world_draws_each_robot_in_its_tile_as_in_training(n, side):
    """Tile t holds robots t, t + T, ...; each start and goal inside it with the training margins
    and goal distances; its share of the obstacles inside it; own positions read about its centre."""
    cfg = load_scenario("random", n_agents=n, n_max=8, max_neighbours=7, width=side, height=side, position_scale=3.0,
                        random={"n_circles": n // 2, "n_rectangles": n - n // 2, "tile": [6.0, 6.0]})
    tw, th_, nx, ny = tile_sides(cfg)
    env = coop_nav_v0.parallel_env(cfg)
    obs, _ = env.reset(seed=11)
    world, p, margin = env.world, cfg.random, cfg.robot.radius + cfg.random.clearance
    tile = np.arange(n) % (nx * ny)
    lo = np.stack([tile % nx * tw, tile // nx * th_], axis=1)
    for pts in (world.starts[:, :2], world.goals):
        assert ((pts >= lo + margin - 1e-9) & (pts <= lo + np.array([tw, th_]) - margin + 1e-9)).all()
    d = np.linalg.norm(world.goals - world.starts[:, :2], axis=1)
    assert ((d >= p.min_goal_distance) & (d <= p.max_goal_distance)).all()
    np.testing.assert_allclose(world.origins, lo + np.array([tw / 2, th_ / 2]))
    assert len(world.circles) == n // 2 and len(world.polygons) == n - n // 2
    assert (world.clearance(np.concatenate([world.starts[:, :2], world.goals])) >= margin - 1e-9).all()
    nodes = env.layout.split(np.stack(list(obs.values()))).nodes[:, 0]
    own = nodes[:, env.layout.state_slice][:, :2] * 3.0  # metres about the tile's centre
    np.testing.assert_allclose(own, world.starts[:, :2] - world.origins, atol=1e-5)
