"""Tests of the attention actor, the GAT critic and GraphActorCriticPolicy (sec. IV-C, IV-D)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn import batch_last
from gbsrl_sb3.nn.actor import AttentionActor, actor_keep
from gbsrl_sb3.nn.batch_last import aggregate, permute_contiguous
from gbsrl_sb3.nn.critic import DenseGATLayer
from gbsrl_sb3.nn.extractors import GraphActorExtractor, GraphCriticExtractor
from gbsrl_sb3.nn.policies import GraphActorCriticPolicy

th.set_num_threads(1)

LAYOUT = ObsLayout(n_max=5, n_beams=8)
"""Small layout for most tests (node_dim 16)."""
R_C = 1.5
"""Communication radius of the fake geometry."""
VARIANTS = [("attention", "gat"), ("attention", "mlp"), ("mlp", "gat"), ("mlp", "mlp")]


# --- fake geometry ---------------------------------------------------------------------------
def geometry(p: np.ndarray, theta: np.ndarray, present: np.ndarray, r_c: float = R_C) -> tuple[np.ndarray, ...]:
    """Poses, comm and adjacency blocks from positions ``[B, N, 2]`` and headings ``[B, N]``."""
    dist = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)  # [B, N, N]
    adjacency = (dist <= r_c) & present[:, :, None] & present[:, None]  # [B, N, N]
    comm = adjacency[:, 0].copy()  # [B, N]
    rel = p - p[:, :1]  # [B, N, 2]
    c, s = np.cos(theta[:, :1]), np.sin(theta[:, :1])  # [B, 1]
    dtheta = np.angle(np.exp(1j * (theta - theta[:, :1])))  # [B, N]
    poses = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1], dtheta], -1)  # [B, N, 3]
    return poses * present[..., None], comm, adjacency


def random_blocks(layout: ObsLayout, batch: int, n: int | np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random blocks of ``batch`` rows with ``n`` agents each (an int or one per row)."""
    n_max = layout.n_max
    n = np.broadcast_to(np.asarray(n), (batch,))
    present = np.arange(n_max)[None] < n[:, None]  # [B, N]
    p = rng.uniform(0.0, 3.0, (batch, n_max, 2)) * present[..., None]
    theta = rng.uniform(-math.pi, math.pi, (batch, n_max)) * present
    poses, comm, adjacency = geometry(p, theta, present)
    nodes = rng.normal(size=(batch, n_max, layout.node_dim))
    nodes[..., layout.lidar_slice] = rng.uniform(0.0, 1.0, (batch, n_max, layout.n_beams))
    nodes[..., layout.state_slice][..., :3] = np.concatenate([p, theta[..., None]], -1)
    nodes *= present[..., None]
    return dict(nodes=nodes, poses=poses, comm=comm, present=present, adjacency=adjacency)


def rows(layout: ObsLayout, blocks: dict[str, np.ndarray]) -> th.Tensor:
    return th.as_tensor(layout.build(**blocks))


def spaces_for(layout: ObsLayout) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    return gym.spaces.Box(-np.inf, np.inf, (layout.size,), np.float32), gym.spaces.Box(-1.0, 1.0, (2,), np.float32)


def make_policy(layout: ObsLayout = LAYOUT, actor: str = "attention", critic: str = "gat", **kwargs) -> GraphActorCriticPolicy:
    obs_space, act_space = spaces_for(layout)
    return GraphActorCriticPolicy(obs_space, act_space, lambda _: 3e-4, layout=layout, actor=actor, critic=critic, **kwargs)


def dist_and_value(policy: GraphActorCriticPolicy, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    with th.no_grad():
        d = policy.get_distribution(obs).distribution
        return d.mean, d.stddev, policy.predict_values(obs)


class TrackEnv(gym.Env):
    """Toy task on ObsLayout rows: the action should equal the ego's relative goal (dx_g, dy_g),
    which lies in [-1, 1]^2. Each step draws a fresh random geometry; 16 steps per episode."""

    def __init__(self, layout: ObsLayout = LAYOUT) -> None:
        self.layout = layout
        self.observation_space, self.action_space = spaces_for(layout)
        self.rng = np.random.default_rng(0)
        self._t = 0

    def _obs(self) -> np.ndarray:
        blocks = random_blocks(self.layout, 1, self.rng.integers(1, self.layout.n_max + 1), self.rng)
        self.target = self.rng.uniform(-1.0, 1.0, 2)
        blocks["nodes"][0, 0, self.layout.goal_slice][:2] = self.target
        return self.layout.build(**blocks)[0]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = -float(np.mean((np.clip(action, -1, 1) - self.target) ** 2))
        self._t += 1
        return self._obs(), reward, False, self._t >= 16, {}


def tracking_error(model: PPO, rng: np.random.Generator, n_obs: int = 256) -> float:
    env = TrackEnv(model.policy.layout)
    env.rng = rng
    errs = []
    for _ in range(n_obs):
        obs = env._obs()
        action, _ = model.predict(obs, deterministic=True)
        errs.append(np.mean((np.clip(action, -1, 1) - env.target) ** 2))
    return float(np.mean(errs))


# --- modules --------------------------------------------------------------------------------
@pytest.mark.parametrize("way", ["product", "matmul", "multiply-adds"])  # the three ways of aggregate for 7 rows
@pytest.mark.parametrize("h_omega,h_x", [(2, 2), (2, 1), (1, 2)])
def test_batch_last_aggregate_is_the_weighted_sum_with_its_gradient(h_omega: int, h_x: int, way: str,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """sum_j omega[h, i, j, b] x[h, c, j, b], broadcast over h, against a loop; the hand-written
    backward against finite differences (first and second derivatives, a strided incoming gradient)."""
    _aggregate_way(way, monkeypatch)
    th.manual_seed(0)
    omega = th.rand(h_omega, 2, 3, 7, dtype=th.float64, requires_grad=True)
    x = th.randn(h_x, 2, 3, 7, dtype=th.float64, requires_grad=True)
    want = sum(omega[:, None, :, j] * x[:, :, None, j] for j in range(3))  # [H, C, N_q, B]
    assert th.allclose(aggregate(omega, x), want, atol=1e-12)
    with th.no_grad():
        assert th.allclose(aggregate(omega, x), want, atol=1e-12)
    assert th.autograd.gradcheck(aggregate, (omega, x))
    assert th.autograd.gradcheck(lambda o, v: aggregate(o, v).transpose(0, 3), (omega, x))  # strided grad
    assert th.autograd.gradgradcheck(aggregate, (omega, x))  # twice, as a gradient penalty
    only_omega = x.detach()
    g = th.autograd.grad(aggregate(omega, only_omega).sum(), omega)[0]
    assert g.shape == omega.shape and th.allclose(g, th.autograd.grad(want.sum(), omega)[0])


def test_attention_modules_trace_with_gradients_on() -> None:
    """torch.jit.trace (gradients enabled, as by default) records plain ops, not the Python
    autograd Functions of the batch-last path, and the traced modules answer as the eager ones."""
    th.manual_seed(0)
    actor, layer = AttentionActor(12, d_model=8, n_heads=2), DenseGATLayer(12, 4, heads=2, edge_feature=True)
    nodes, poses, mask = th.randn(5, 3, 12), th.randn(5, 3, 3), th.ones(5, 3)
    adj = (th.rand(5, 3, 3) > 0.5).float()
    traced = th.jit.trace(actor, (nodes, poses, mask, mask))
    assert th.allclose(traced(nodes, poses, mask, mask), actor(nodes, poses, mask, mask))

    class FullGraph(th.nn.Module):  # the layer over the complete graph, traceable with its parameters
        def __init__(self) -> None:
            super().__init__()
            self.layer = layer

        def forward(self, x: th.Tensor, a: th.Tensor) -> th.Tensor:
            return self.layer(x, None, th.ones(x.shape[:2]), edge_attr=a)

    gat = th.jit.trace(FullGraph(), (nodes, adj))
    assert th.allclose(gat(nodes, adj), layer(nodes, None, mask, edge_attr=adj))


def test_permute_contiguous_permutes_and_hands_back_a_contiguous_gradient() -> None:
    x = th.randn(2, 3, 4, requires_grad=True)
    y = permute_contiguous(x, 2, 0, 1)
    assert y.is_contiguous() and th.equal(y, x.permute(2, 0, 1))
    seen = []
    x.register_hook(lambda g: seen.append(g.is_contiguous()))
    (y * th.arange(24.0).view(4, 2, 3)).sum().backward()
    assert seen == [True] and th.equal(x.grad, th.arange(24.0).view(4, 2, 3).permute(1, 2, 0))


def gat_reference(layer: DenseGATLayer, x: th.Tensor, adj: th.Tensor | None, mask: th.Tensor,
                  edge_attr: th.Tensor | None = None) -> th.Tensor:
    """Eq. (11) (or GATv2's score) node by node, edge by edge; ``adj=None`` is the complete graph."""
    b_size, n, _ = x.shape
    hd, c = layer.heads, layer.out_channels
    w = layer.lin.weight.view(hd, c, -1)
    leaky = th.nn.functional.leaky_relu
    out = th.zeros(b_size, n, layer.out_dim, dtype=x.dtype)
    for b in range(b_size):
        for i in range(n):
            if not mask[b, i]:
                continue
            nbrs = [j for j in range(n) if j == i or ((adj is None or adj[b, i, j]) and mask[b, j])]
            heads = []
            for h in range(hd):
                xs = {j: w[h] @ x[b, j] for j in nbrs}
                if layer.version == 1:
                    score = [leaky(layer.att[1, h] @ xs[i] + layer.att[0, h] @ xs[j], 0.2) for j in nbrs]
                else:
                    xd = layer.lin_dst.weight.view(hd, c, -1)[h] @ x[b, i]
                    score = [layer.att[h] @ leaky(xd + xs[j], 0.2) for j in nbrs]
                if edge_attr is not None:
                    score = [sc + layer.edge_weight[h] * edge_attr[b, i, j] for sc, j in zip(score, nbrs)]
                scores = th.stack(score)
                alpha = th.softmax(scores, 0)
                heads.append(sum(alpha[k] * xs[j] for k, j in enumerate(nbrs)))
            agg = th.cat(heads) if layer.concat else th.stack(heads).mean(0)
            out[b, i] = layer.act(agg + layer.bias)
    return out


def _aggregate_way(way: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Make :func:`~gbsrl_sb3.nn.batch_last.aggregate` take one of its three ways for the small
    test batches (by default they take the first): one product tensor summed, one batched
    matmul, or the multiply-adds of large batches."""
    if way == "matmul":
        monkeypatch.setattr(batch_last, "SMALL_PRODUCT", 0)
    elif way == "multiply-adds":
        monkeypatch.setattr(batch_last, "SMALL_BATCH", 0)


@pytest.fixture(params=["product", "matmul", "multiply-adds"])
def pooling(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every way of :func:`~gbsrl_sb3.nn.batch_last.aggregate` for the small test batches."""
    _aggregate_way(request.param, monkeypatch)
    return request.param


@pytest.mark.parametrize("concat", [True, False])
@pytest.mark.parametrize("n_query", [None, 1])
@pytest.mark.parametrize("version,graph", [(1, "comm"), (1, "full"), (2, "comm"), (2, "full")])
def test_dense_gat_matches_loop_reference(concat: bool, n_query: int | None, version: int, graph: str,
                                          pooling: str) -> None:
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    full = graph == "full"
    layer = DenseGATLayer(6, 4, heads=3, concat=concat, activation_fn=th.nn.ELU, version=version,
                          edge_feature=full).double()
    with th.no_grad():
        layer.bias.normal_()
        if full:
            layer.edge_weight.normal_()
    x = th.randn(7, 5, 6, dtype=th.float64)
    adj = th.as_tensor(rng.random((7, 5, 5)) < 0.5)  # directed, no self-loops on purpose
    mask = th.as_tensor(rng.random((7, 5)) < 0.7)
    mask[:, 0] = True
    edges, attr = (None, adj.double()) if full else (adj, None)
    got = layer(x, edges, mask, n_query=n_query, edge_attr=attr)
    want = gat_reference(layer, x, edges, mask, attr)[:, : n_query or 5]
    assert got.shape == want.shape
    assert th.allclose(got, want, atol=1e-10)
    assert th.all(got[~mask[:, : n_query or 5]] == 0)


@pytest.mark.parametrize("local_layers", [1, 2])
def test_attention_actor_matches_loop_reference(local_layers: int, pooling: str) -> None:
    """Eq. (10) with explicit per-slot keys and values, against the reassociated module."""
    th.manual_seed(0)
    rng = np.random.default_rng(1)
    actor = AttentionActor(LAYOUT.node_dim, d_model=8, n_heads=2, local_layers=local_layers).double()
    b = random_blocks(LAYOUT, 6, rng.integers(1, LAYOUT.n_max + 1, 6), rng)
    nodes, poses, comm, present = (th.as_tensor(b[k]).double() for k in ("nodes", "poses", "comm", "present"))
    got = actor(nodes, poses, comm, present)
    for r in range(6):
        nbrs = [j for j in range(LAYOUT.n_max) if j == 0 or (comm[r, j] and present[r, j])]
        z = actor.local(nodes[r, nbrs])  # [n_i, D]
        heads = []
        for h in range(2):
            sl = slice(4 * h, 4 * h + 4)
            q = (actor.w_q.weight @ z[0])[sl]
            k = (z @ actor.w_k.weight.T)[:, sl]
            v = (poses[r, nbrs] @ actor.w_v.weight.T)[:, sl]
            heads.append(th.softmax(k @ q / 2.0, 0) @ v)
        assert th.allclose(got[r], th.cat([z[0], *heads]), atol=1e-10)


def test_actor_keep_always_keeps_the_ego() -> None:
    comm = th.tensor([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0]])
    present = th.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    assert actor_keep(comm, present).tolist() == [[1.0, 1.0, 0.0], [1.0, 0.0, 1.0]]


# --- policy: shapes, invariances, masking ------------------------------------------------------
@pytest.mark.parametrize("actor,critic", VARIANTS)
@pytest.mark.parametrize("batch", [1, 64])
def test_shapes_and_dtypes_for_every_n(actor: str, critic: str, batch: int) -> None:
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    policy = make_policy(actor=actor, critic=critic)
    for n in range(1, LAYOUT.n_max + 1):  # built for N_max, runs with 1..N_max present
        obs = rows(LAYOUT, random_blocks(LAYOUT, batch, n, rng))
        with th.no_grad():
            actions, values, log_prob = policy(obs)
            values2, log_prob2, entropy = policy.evaluate_actions(obs, actions)
        assert actions.shape == (batch, 2) and values.shape == (batch, 1) and log_prob.shape == (batch,)
        assert entropy is not None and entropy.shape == (batch,)
        for t in (actions, values, log_prob, values2, log_prob2):
            assert t.dtype == th.float32 and th.isfinite(t).all()
        assert th.allclose(values, values2) and th.allclose(log_prob, log_prob2)
        np_actions, _ = policy.predict(obs.numpy(), deterministic=True)
        assert np_actions.shape == (batch, 2) and np_actions.dtype == np.float32


def test_default_layout_shapes() -> None:
    """The paper's sizes: 36 beams (44-d nodes), N_max = 8, layout recovered from n_beams."""
    layout = ObsLayout(8, 36)
    obs_space, act_space = spaces_for(layout)
    policy = GraphActorCriticPolicy(obs_space, act_space, lambda _: 3e-4, n_beams=36)
    assert policy.layout == layout
    obs = rows(layout, random_blocks(layout, 3, [1, 5, 8], np.random.default_rng(0)))
    mean, _, value = dist_and_value(policy, obs)
    assert mean.shape == (3, 2) and value.shape == (3, 1)
    assert policy.pi_features_extractor.features_dim == 128 and policy.vf_features_extractor.features_dim == 64


def permute_slots(blocks: dict[str, np.ndarray], perm: np.ndarray) -> dict[str, np.ndarray]:
    """Permute the non-ego slots; ``perm`` is a permutation of 1..N-1."""
    idx = np.concatenate([[0], perm])
    return dict(
        nodes=blocks["nodes"][:, idx],
        poses=blocks["poses"][:, idx],
        comm=blocks["comm"][:, idx],
        present=blocks["present"][:, idx],
        adjacency=blocks["adjacency"][:, idx][:, :, idx],
    )


@pytest.mark.parametrize("gat_layers,graph,gat_version", [(1, "full", 1), (2, "full", 1), (2, "comm", 1), (2, "full", 2)])
def test_permutation_of_non_ego_slots(gat_layers: int, graph: str, gat_version: int) -> None:
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    policy = make_policy(gat_layers=gat_layers, critic_graph=graph, gat_version=gat_version)
    blocks = random_blocks(LAYOUT, 32, rng.integers(1, LAYOUT.n_max + 1, 32), rng)
    base = dist_and_value(policy, rows(LAYOUT, blocks))
    for _ in range(3):  # also moves padding in between real agents
        perm = rng.permutation(np.arange(1, LAYOUT.n_max))
        for a, b in zip(base, dist_and_value(policy, rows(LAYOUT, permute_slots(blocks, perm)))):
            assert th.allclose(a, b, atol=1e-6)


def world_rows(worlds: dict[str, np.ndarray], n: int) -> th.Tensor:
    """Every robot's row of every world, world-major, robots in order (as a VecEnv steps them).

    :param worlds: blocks of robot 0's row of each world (slot j = robot j), ``n`` robots each
    """
    out = []
    for w in range(len(worlds["nodes"])):
        for i in range(n):
            order = [i] + [j for j in range(LAYOUT.n_max) if j != i]  # ego-first slot order
            nodes, present = worlds["nodes"][w:w + 1, order], worlds["present"][w:w + 1, order]
            state = nodes[..., LAYOUT.state_slice]
            poses, comm, adjacency = geometry(state[..., :2], state[..., 2], present)
            out.append(rows(LAYOUT, dict(nodes=nodes, poses=poses, comm=comm, present=present, adjacency=adjacency)))
    return th.cat(out)


@pytest.mark.parametrize("n", [2, 4, 5])
@pytest.mark.parametrize("gat_layers,graph,gat_version", [(1, "full", 1), (2, "full", 1), (2, "comm", 1), (2, "full", 2)])
def test_critic_reads_whole_worlds_once_with_the_values_of_row_by_row(n: int, gat_layers: int, graph: str,
                                                                      gat_version: int) -> None:
    th.manual_seed(0)
    rng = np.random.default_rng(n)
    policy = make_policy(gat_layers=gat_layers, critic_graph=graph, gat_version=gat_version)
    obs = world_rows(random_blocks(LAYOUT, 6, n, rng), n)  # [6 n, size]
    assert policy.rows_per_world(obs) == n
    with th.no_grad():
        whole = policy.predict_values(obs)  # the GAT once per world
        one_by_one = th.cat([policy.predict_values(obs[k:k + 1]) for k in range(len(obs))])
    assert th.allclose(whole, one_by_one, atol=1e-5)
    assert whole.std() > 1e-3  # not a constant


@pytest.mark.parametrize("actor,critic", VARIANTS)
def test_one_split_gives_the_features_of_both_extractors(actor: str, critic: str) -> None:
    """The policy's extract_features (one split, one trim) gives bitwise the features of SB3's
    two extractor calls: padded rows, whole worlds and shuffled rows."""
    th.manual_seed(0)
    rng = np.random.default_rng(1)
    policy = make_policy(actor=actor, critic=critic, gat_layers=2)
    padded = rows(LAYOUT, random_blocks(LAYOUT, 12, rng.integers(1, 4, 12), rng))  # slots 3, 4 padding everywhere
    worlds = world_rows(random_blocks(LAYOUT, 3, 4, rng), 4)
    for obs in (padded, worlds, worlds[rng.permutation(12)]):
        with th.no_grad():
            pi, vf = policy.extract_features(obs)
            assert th.equal(pi, policy.pi_features_extractor(obs)) and th.equal(vf, policy.vf_features_extractor(obs))
            assert th.equal(policy.predict_values(obs), policy.value_net(policy.mlp_extractor.forward_critic(vf)))


def test_rows_that_are_not_whole_worlds_are_read_row_by_row() -> None:
    rng = np.random.default_rng(0)
    policy = make_policy()
    obs = world_rows(random_blocks(LAYOUT, 6, 4, rng), 4)  # [24, size]
    assert policy.rows_per_world(obs) == 4
    assert policy.rows_per_world(obs[:22]) is None  # not a multiple of 4
    assert policy.rows_per_world(obs[rng.permutation(24)]) is None  # shuffled
    assert policy.rows_per_world(obs[:1]) is None  # one row
    changed = obs.clone()
    changed[5, 0] += 1e-6  # robot 1 of world 1 no longer matches slot 1 of its world's first row
    assert policy.rows_per_world(changed) is None
    assert make_policy(critic="mlp").rows_per_world(obs) is None  # the MLP critic reads rows


def blocks_with_far_slot(rng: np.random.Generator, batch: int = 16) -> tuple[dict[str, np.ndarray], int]:
    """Rows with 4 agents where slot 2 is present but outside R_c of the ego."""
    blocks = random_blocks(LAYOUT, batch, 4, rng)
    p = blocks["nodes"][..., LAYOUT.state_slice][..., :2].copy()  # [B, N, 2]
    theta = blocks["nodes"][..., LAYOUT.state_slice][..., 2].copy()
    p[:, 2] = p[:, 0] + [10.0, 0.0]
    blocks["nodes"][..., LAYOUT.state_slice][..., :2] = p * blocks["present"][..., None]
    blocks["poses"], blocks["comm"], blocks["adjacency"] = geometry(p, theta, blocks["present"])
    assert not blocks["comm"][:, 2].any() and blocks["present"][:, 2].all()
    return blocks, 2


@pytest.mark.parametrize("actor,local_layers,act", [
    ("attention", 1, th.nn.Tanh), ("attention", 2, th.nn.ReLU), ("mlp", 1, th.nn.Tanh)])
def test_actor_ignores_slots_outside_comm(actor: str, local_layers: int, act: type[th.nn.Module]) -> None:
    """Whatever finite values a slot outside R_c holds, the actor's outputs and gradients are
    those of the same rows without them (an unbounded hidden layer would turn them into inf)."""
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    policy = make_policy(actor=actor, local_layers=local_layers, activation_fn=act)
    blocks, far = blocks_with_far_slot(rng)
    mean, std, _ = dist_and_value(policy, rows(LAYOUT, blocks))
    changed = {k: v.copy() for k, v in blocks.items()}
    changed["nodes"][:, far] = rng.normal(size=changed["nodes"][:, far].shape) * 100
    changed["poses"][:, far] = rng.normal(size=changed["poses"][:, far].shape) * 100
    big = np.finfo(np.float32).max  # finite, but its scores and products overflow to inf and NaN
    changed["nodes"][::2, far] = big * np.sign(rng.normal(size=changed["nodes"][::2, far].shape))
    changed["poses"][::2, far] = big
    mean2, std2, _ = dist_and_value(policy, rows(LAYOUT, changed))
    assert th.equal(mean, mean2) and th.equal(std, std2)
    extractor = policy.pi_features_extractor

    def grads(obs: th.Tensor) -> list[th.Tensor]:
        extractor.zero_grad()
        extractor(obs).square().sum().backward()
        return [p.grad.clone() for p in extractor.parameters()]

    assert all(th.equal(a, b) for a, b in zip(grads(rows(LAYOUT, blocks)), grads(rows(LAYOUT, changed))))
    # ... but a neighbour inside R_c does matter
    near = int(np.flatnonzero(blocks["comm"][0, 1:])[0]) + 1 if blocks["comm"][0, 1:].any() else None
    if near is not None:
        changed["nodes"][0, near] += 1.0
        assert not th.equal(mean[0], dist_and_value(policy, rows(LAYOUT, changed))[0][0])


@pytest.mark.parametrize("actor,critic", VARIANTS)
def test_padded_slots_change_nothing(actor: str, critic: str) -> None:
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    policy = make_policy(actor=actor, critic=critic)
    blocks = random_blocks(LAYOUT, 16, 3, rng)  # slots 3, 4 are padding
    base = dist_and_value(policy, rows(LAYOUT, blocks))
    garbage = {k: v.astype(np.float32) for k, v in blocks.items()}
    garbage["nodes"][:, 3] = rng.normal(size=garbage["nodes"][:, 3].shape) * 1e3
    garbage["nodes"][:, 4] = 1e30
    garbage["poses"][:, 3:] = -1e30
    garbage["comm"][:, 3:] = 1.0  # a wrong comm bit for a padded slot is ignored too
    garbage["adjacency"][:, 3:, :] = 1.0
    garbage["adjacency"][:, :, 3:] = 1.0
    for a, b in zip(base, dist_and_value(policy, rows(LAYOUT, garbage))):
        assert th.isfinite(b).all() and th.equal(a, b)


def chain_blocks(rng: np.random.Generator, batch: int = 8) -> dict[str, np.ndarray]:
    """Rows with 3 agents in a line, 1 m apart: slot 1 is the ego's neighbour, slot 2 only slot 1's."""
    blocks = random_blocks(LAYOUT, batch, 3, rng)
    p = np.zeros((batch, LAYOUT.n_max, 2))
    p[:, :3, 0] = [0.0, 1.0, 2.0]
    p[:, :3] += rng.uniform(0.0, 2.0, (batch, 1, 2))
    theta = np.zeros((batch, LAYOUT.n_max))
    blocks["poses"], blocks["comm"], blocks["adjacency"] = geometry(p, theta, blocks["present"])
    assert blocks["comm"][:, 1].all() and not blocks["comm"][:, 2].any() and blocks["adjacency"][:, 1, 2].all()
    return blocks


@pytest.mark.parametrize("critic,graph,gat_layers,sees_slot_2", [
    ("gat", "comm", 1, False), ("gat", "comm", 2, True), ("gat", "full", 1, True), ("mlp", "full", 1, True)])
def test_critic_receptive_field(critic: str, graph: str, gat_layers: int, sees_slot_2: bool) -> None:
    """critic_graph="comm": one GAT layer stops at R_c, two reach the 2-hop slot; "full" and the MLP see it."""
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    policy = make_policy(critic=critic, gat_layers=gat_layers, critic_graph=graph)
    blocks = chain_blocks(rng)
    value = dist_and_value(policy, rows(LAYOUT, blocks))[2]
    for slot, changes in ((1, True), (2, sees_slot_2)):
        changed = {k: v.copy() for k, v in blocks.items()}
        changed["nodes"][:, slot] += rng.normal(size=changed["nodes"][:, slot].shape)
        assert th.equal(value, dist_and_value(policy, rows(LAYOUT, changed))[2]) != changes, slot


def isolated_world(rng: np.random.Generator, batch: int = 16) -> dict[str, np.ndarray]:
    """Rows with 4 robots 10 m apart: nobody is within R_c of anybody."""
    blocks = random_blocks(LAYOUT, batch, 4, rng)
    p = np.zeros((batch, LAYOUT.n_max, 2))
    p[:, :4] = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]]
    theta = blocks["nodes"][..., LAYOUT.state_slice][..., 2].copy()
    blocks["nodes"][..., LAYOUT.state_slice][..., :2] = p * blocks["present"][..., None]
    blocks["poses"], blocks["comm"], blocks["adjacency"] = geometry(p, theta, blocks["present"])
    assert (blocks["adjacency"].sum(axis=(1, 2)) == 4).all()  # self-loops only
    return blocks


@pytest.mark.parametrize("gat_version", [1, 2])
@pytest.mark.parametrize("gat_layers", [1, 2])
def test_full_critic_depends_on_every_present_robot(gat_version: int, gat_layers: int) -> None:
    """The centralised value reads every robot of the world, however far; the actor does not."""
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    blocks = isolated_world(rng)
    for graph, changes in (("full", True), ("comm", False)):
        policy = make_policy(critic_graph=graph, gat_layers=gat_layers, gat_version=gat_version)
        mean, _, value = dist_and_value(policy, rows(LAYOUT, blocks))
        for slot in (1, 2, 3):
            changed = {k: v.copy() for k, v in blocks.items()}
            changed["nodes"][:, slot] += rng.normal(size=changed["nodes"][:, slot].shape)
            mean2, _, value2 = dist_and_value(policy, rows(LAYOUT, changed))
            assert th.equal(mean, mean2), (graph, slot)  # the actor ignores robots outside R_c
            assert bool((value != value2).all()) == changes, (graph, slot)


@pytest.mark.parametrize("actor,critic", VARIANTS)
def test_no_nan_without_neighbours(actor: str, critic: str) -> None:
    th.manual_seed(0)
    policy = make_policy(actor=actor, critic=critic)
    rng = np.random.default_rng(0)
    alone = random_blocks(LAYOUT, 4, 1, rng)
    isolated = random_blocks(LAYOUT, 4, 4, rng)
    isolated["comm"][:, 1:] = False
    isolated["adjacency"][:] = np.eye(LAYOUT.n_max, dtype=bool) & isolated["present"][:, None]
    zeros = th.zeros(2, LAYOUT.size)  # not even the ego marked present
    for obs in (rows(LAYOUT, alone), rows(LAYOUT, isolated), zeros):
        for t in dist_and_value(policy, obs):
            assert th.isfinite(t).all()


@pytest.mark.parametrize("deterministic", [True, False])
def test_rollout_forward_without_gradients_gives_the_numbers_of_the_forward_with_them(deterministic: bool) -> None:
    """SB3's rollouts call the policy without gradients (inference mode, action means from the numpy
    actor): the same values bit for bit, and the same actions and log-probabilities from the same
    random draws to float32 rounding, as with gradients; the deferred forward too."""
    th.manual_seed(0)
    policy = make_policy(gat_layers=2)
    obs = rows(LAYOUT, random_blocks(LAYOUT, 12, np.array([1, 2, 3, 4] * 3), np.random.default_rng(3)))
    th.manual_seed(1)
    with_grad = [t.detach() for t in policy(obs, deterministic=deterministic)]
    with th.no_grad():
        th.manual_seed(1)
        without = policy(obs, deterministic=deterministic)
        th.manual_seed(1)
        with policy.deferring_values():
            deferred = policy(obs, deterministic=deterministic)
    assert th.equal(without[1], with_grad[1])  # the critic is torch's either way
    for k in (0, 2):
        th.testing.assert_close(without[k], with_grad[k], rtol=1e-5, atol=1e-6)
        assert th.equal(deferred[k], without[k])
    assert th.isnan(deferred[1]).all()
    assert policy.evaluate_actions(obs, without[0])[1].requires_grad  # a training step after it still has its graph


def test_non_finite_action_means_are_an_error() -> None:
    policy = make_policy()
    obs = rows(LAYOUT, random_blocks(LAYOUT, 4, 3, np.random.default_rng(0)))
    with th.no_grad():
        policy.action_net.bias[0] = float("nan")
    with pytest.raises(ValueError, match="action means are not finite"):
        policy.predict(obs.numpy(), deterministic=True)


@pytest.mark.parametrize(
    "actor,critic,extra", [(a, c, {}) for a, c in VARIANTS] + [
        ("attention", "gat", dict(gat_layers=2, local_layers=2)), ("attention", "gat", dict(gat_version=2)),
        ("attention", "gat", dict(critic_graph="comm")), ("attention", "gat", dict(value_norm="popart"))]
)
def test_gradients_reach_every_parameter(actor: str, critic: str, extra: dict) -> None:
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    policy = make_policy(actor=actor, critic=critic, **extra)
    obs = rows(LAYOUT, random_blocks(LAYOUT, 64, rng.integers(2, LAYOUT.n_max + 1, 64), rng))
    actions = th.as_tensor(rng.uniform(-1, 1, (64, 2)), dtype=th.float32)
    values, log_prob, entropy = policy.evaluate_actions(obs, actions)
    (values.pow(2).mean() - log_prob.mean() - entropy.mean()).backward()
    for name, param in policy.named_parameters():
        assert param.grad is not None, name
        assert param.grad.abs().sum() > 0, name


# --- SB3 integration ----------------------------------------------------------------------------
def test_repr_shows_sizes() -> None:
    text = repr(make_policy())
    for part in ("actor='attention'", "critic='gat'", "n_max=5", "n_beams=8", "d_model=64", "heads=4", "d_k=16"):
        assert part in text


def test_ortho_init_follows_sb3() -> None:
    th.manual_seed(0)
    policy = make_policy()
    w = policy.pi_features_extractor.net.w_k.weight
    assert th.allclose(w @ w.T, 2.0 * th.eye(w.shape[0]), atol=1e-4)  # orthogonal, gain sqrt(2)
    assert policy.action_net.weight.abs().max() < 0.05  # gain 0.01
    assert policy.pi_features_extractor is not policy.vf_features_extractor


@pytest.mark.parametrize("actor,critic", [("attention", "gat"), ("mlp", "mlp")])
def test_ppo_save_load_round_trip(tmp_path, actor: str, critic: str) -> None:
    venv = DummyVecEnv([TrackEnv, TrackEnv])
    kwargs = dict(layout=LAYOUT, actor=actor, critic=critic, d_model=16, n_heads=2, gat_layers=1, net_arch=[32])
    model = PPO(GraphActorCriticPolicy, venv, n_steps=16, batch_size=16, n_epochs=1, policy_kwargs=kwargs, seed=0)
    model.learn(32)
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip")  # no custom_objects
    obs = rows(LAYOUT, random_blocks(LAYOUT, 8, [1, 2, 3, 4, 5, 5, 2, 1], np.random.default_rng(0))).numpy()
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    assert loaded.policy.layout == LAYOUT and loaded.policy.actor_kind == actor and loaded.policy.critic_kind == critic
    # the policy alone, through SB3's BasePolicy.save / load
    model.policy.save(tmp_path / "policy.pt")
    policy = GraphActorCriticPolicy.load(tmp_path / "policy.pt")
    np.testing.assert_array_equal(policy.predict(obs, deterministic=True)[0], a1)
    obs_t = th.as_tensor(obs)
    assert th.equal(policy.predict_values(obs_t), model.policy.predict_values(obs_t))


def test_bad_policy_kwargs_say_what_is_allowed() -> None:
    obs_space, act_space = spaces_for(LAYOUT)
    with pytest.raises(ValueError, match="did you mean 'attention'"):
        make_policy(actor="atention")
    with pytest.raises(ValueError, match=r"critic='gcn' is not one of \['gat', 'mlp'\]"):
        make_policy(critic="gcn")
    with pytest.raises(ValueError, match="share_features_extractor=False"):
        make_policy(share_features_extractor=True)
    with pytest.raises(TypeError, match="builds its own extractors"):
        make_policy(features_extractor_class=GraphActorExtractor)
    with pytest.raises(ValueError, match="n_heads must divide d_model"):
        make_policy(d_model=30, n_heads=4)
    with pytest.raises(ValueError, match="rows of size"):
        GraphActorCriticPolicy(obs_space, act_space, lambda _: 3e-4, layout=ObsLayout(6, 8))
    with pytest.raises(ValueError, match="contradicts"):
        GraphActorCriticPolicy(obs_space, act_space, lambda _: 3e-4, layout=LAYOUT, n_beams=36)
    with pytest.raises(ValueError, match="matches no ObsLayout"):
        GraphActorCriticPolicy(obs_space, act_space, lambda _: 3e-4, n_beams=36)
    with pytest.raises(TypeError, match="flat 1-D Box"):
        GraphActorExtractor(gym.spaces.Discrete(3))


def test_extractors_standalone_and_with_sac() -> None:
    obs_space, _ = spaces_for(LAYOUT)
    obs = rows(LAYOUT, random_blocks(LAYOUT, 4, 3, np.random.default_rng(0)))
    assert GraphActorExtractor(obs_space, n_beams=8)(obs).shape == (4, 128)
    assert GraphCriticExtractor(obs_space, n_beams=8, gat_layers=1)(obs).shape == (4, 64)
    kwargs = dict(features_extractor_class=GraphActorExtractor, features_extractor_kwargs=dict(n_beams=8, d_model=16))
    model = SAC("MlpPolicy", TrackEnv(), learning_starts=16, batch_size=16, policy_kwargs=kwargs)
    model.learn(48)
    assert isinstance(model.actor.features_extractor, GraphActorExtractor)


def test_ppo_learns_tracking_task() -> None:
    """A few thousand steps on the toy task: the deterministic action error drops clearly."""
    th.manual_seed(0)
    venv = DummyVecEnv([TrackEnv for _ in range(4)])
    for k, env in enumerate(venv.envs):
        env.unwrapped.rng = np.random.default_rng(k)
    model = PPO(
        GraphActorCriticPolicy,
        venv,
        n_steps=128,
        batch_size=128,
        n_epochs=5,
        learning_rate=1e-3,
        policy_kwargs=dict(layout=LAYOUT, d_model=32, net_arch=[64]),
        seed=0,
    )
    before = tracking_error(model, np.random.default_rng(123))
    model.learn(4096)
    after = tracking_error(model, np.random.default_rng(123))
    assert after < 0.6 * before, (before, after)


class RolloutRewards(BaseCallback):
    """Mean reward of every PPO rollout."""

    def __init__(self) -> None:
        super().__init__()
        self.means: list[float] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.means.append(float(self.model.rollout_buffer.rewards.mean()))


def test_ppo_learns_on_coop_nav() -> None:
    """PPO with the graph policy on the project env (SuperSuit, one row per robot): the mean
    step reward of the rollouts rises within ~12k agent-steps."""
    coop_nav = pytest.importorskip("envs.coop_nav_v0")
    vec_env = pytest.importorskip("gbsrl_sb3.vec_env")
    th.manual_seed(0)

    def make() -> Any:
        return coop_nav.parallel_env(scenario="random", n_agents=3)

    venv = vec_env.make_vec_env(make, n_worlds=2, seed=0)
    model = PPO(
        GraphActorCriticPolicy,
        venv,
        n_steps=256,
        batch_size=256,
        n_epochs=5,
        policy_kwargs=dict(layout=make().layout),
        seed=0,
    )
    callback = RolloutRewards()
    model.learn(12 * 1024, callback=callback)
    first, last = callback.means[0], np.mean(callback.means[-2:])
    assert last > first + 0.05, callback.means


def test_rollout_caches_of_folded_weights_follow_every_weight_change():
    """Without gradients the actor and the GAT layers keep their folded weight products between
    calls; after an optimiser step, a load_state_dict or a copy they answer what a fresh module
    with the same weights answers, and with gradients every parameter still gets its gradient."""
    import copy

    th.manual_seed(0)
    actor, layer = AttentionActor(12, d_model=8, n_heads=2), DenseGATLayer(12, 4, heads=2, edge_feature=True)
    nodes, poses = th.randn(6, 3, 12), th.randn(6, 3, 3)
    mask, adj = th.ones(6, 3), (th.rand(6, 3, 3) > 0.5).float()

    def outputs(a, g):
        return a(nodes, poses, mask, mask), g(nodes, None, mask, edge_attr=adj)

    def fresh(a, g):
        a2, g2 = AttentionActor(12, d_model=8, n_heads=2), DenseGATLayer(12, 4, heads=2, edge_feature=True)
        a2.load_state_dict(a.state_dict()), g2.load_state_dict(g.state_dict())
        return outputs(a2, g2)

    opt = th.optim.SGD([*actor.parameters(), *layer.parameters()], lr=0.1)
    with th.no_grad():
        before = outputs(actor, layer)  # fills the caches
    sum(y.sum() for y in outputs(actor, layer)).backward()  # with gradients: no cache in the way
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in (actor.w_k.weight, actor.w_q.weight, layer.att))
    opt.step()
    with th.no_grad():
        after = outputs(actor, layer)
        assert not th.equal(before[0], after[0]) and not th.equal(before[1], after[1])
        assert all(th.equal(x, y) for x, y in zip(after, fresh(actor, layer)))
        other = (AttentionActor(12, d_model=8, n_heads=2), DenseGATLayer(12, 4, heads=2, edge_feature=True))
        actor.load_state_dict(other[0].state_dict()), layer.load_state_dict(other[1].state_dict())
        assert all(th.equal(x, y) for x, y in zip(outputs(actor, layer), outputs(*other)))
        twin = copy.deepcopy(actor)
        twin.w_q.weight.mul_(2.0)  # the copy's weights change, not the original's
        assert th.equal(outputs(actor, layer)[0], outputs(*other)[0])
        assert not th.equal(twin(nodes, poses, mask, mask), outputs(actor, layer)[0])


def test_mappo_trains_on_nearest_rows_of_more_robots_than_slots():
    """max_neighbours: 12 robots in rows of 4 slots; with the env's layout (as ``gbsrl train`` passes
    it) MAPPO samples whole world-steps for the GAT, which reads each world once, bootstraps the
    truncated episodes (t_max 20) through values computed per world, and learns; a batch_size that
    splits worlds is an error."""
    from envs import coop_nav_v0
    from gbsrl_sb3.algos.ppo import MAPPO
    from gbsrl_sb3.vec_env import make_vec_env

    fn = lambda: coop_nav_v0.parallel_env(n_agents=12, n_max=4, max_neighbours=3, width=10.4, height=10.4, t_max=20)  # noqa: E731
    venv = make_vec_env(fn, 2, seed=0)
    assert venv.observation_space.shape == (ObsLayout(4, 36, nearest=True).size,)
    model = MAPPO(GraphActorCriticPolicy, venv, n_steps=8, batch_size=24, n_epochs=1, seed=0,
                  policy_kwargs={"d_model": 16, "gat_layers": 2, "layout": fn().layout})
    model.learn(3 * 24 * 8)  # 24 steps: every world truncated once
    assert model.rollout_buffer.world_size == 12 and model.policy.layout.nearest
    assert np.isfinite(model.rollout_buffer.values).all() and not model.policy._known_values
    bad = MAPPO(GraphActorCriticPolicy, venv, n_steps=8, batch_size=18, n_epochs=1, seed=0,
                policy_kwargs={"d_model": 16, "layout": fn().layout})
    with pytest.raises(ValueError, match=r"multiple of the robots per world \(12\)"):
        bad.learn(24 * 8)


def test_sb3s_adam_runs_on_all_parameters_at_once_unless_the_user_chose() -> None:
    """SB3's Adam with its eps=1e-5 when no optimizer_kwargs are given, with foreach=True; an
    explicit fused / foreach, another eps or another optimizer are the user's."""
    defaults = make_policy().optimizer.defaults
    assert defaults["foreach"] is True and not defaults["fused"] and defaults["eps"] == 1e-5
    mine = make_policy(optimizer_kwargs=dict(foreach=False, eps=1e-7)).optimizer.defaults
    assert not mine["fused"] and mine["foreach"] is False and mine["eps"] == 1e-7
    assert make_policy(optimizer_kwargs=dict(weight_decay=0.1)).optimizer.defaults["eps"] == 1e-8  # SB3: user kwargs win
    assert isinstance(make_policy(optimizer_class=th.optim.SGD).optimizer, th.optim.SGD)
    with pytest.raises(ValueError, match="fused=True is not supported"):  # it would leave the rollout's weights stale
        make_policy(optimizer_kwargs=dict(fused=True))
