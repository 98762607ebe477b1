"""The numpy actor of the rollouts (gbsrl_sb3.nn.numpy_actor) computes the torch actor's action means."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.numpy_actor import NumpyActor
from gbsrl_sb3.nn.policies import GraphActorCriticPolicy

th.set_num_threads(1)

LAYOUT = ObsLayout(n_max=5, n_beams=8)


def make_policy(layout: ObsLayout = LAYOUT, seed: int = 0, **kwargs) -> GraphActorCriticPolicy:
    th.manual_seed(seed)
    obs_space = gym.spaces.Box(-np.inf, np.inf, (layout.size,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    policy = GraphActorCriticPolicy(obs_space, act_space, lambda _: 3e-4, layout=layout, **kwargs)
    with th.no_grad():  # SB3's orthogonal init leaves small weights; spread them so the test can see a slip
        for p in policy.parameters():
            p.add_(th.randn_like(p) * 0.3)
    return policy


def random_rows(layout: ObsLayout, batch: int, rng: np.random.Generator, n: np.ndarray | None = None) -> np.ndarray:
    """Rows with ``n`` robots each (random when None) and random blocks, masks and poses."""
    n_max = layout.n_max
    n = rng.integers(1, n_max + 1, batch) if n is None else n
    present = (np.arange(n_max)[None] < n[:, None]).astype(np.float32)
    comm = (rng.uniform(size=(batch, n_max)) < 0.6) * present
    comm[:, 0] = 1.0
    nodes = rng.normal(size=(batch, n_max, layout.node_dim)) * present[..., None]
    poses = rng.normal(size=(batch, n_max, 3)) * present[..., None]
    poses[:, 0] = 0.0
    adjacency = (rng.uniform(size=(batch, n_max, n_max)) < 0.5) * present[:, :, None] * present[:, None, :]
    blocks = dict(nodes=nodes, poses=poses, comm=comm, present=present, adjacency=adjacency)
    if layout.nearest:
        blocks["robots"] = (np.arange(n_max)[None] + 1) * present
    return layout.build(**blocks)


def torch_means(policy: GraphActorCriticPolicy, obs: np.ndarray) -> np.ndarray:
    with th.enable_grad():  # the torch modules' own forward
        return policy.get_distribution(th.as_tensor(obs)).distribution.mean.detach().numpy()


CASES = [
    dict(),
    dict(local_layers=2),
    dict(local_layers=3, activation_fn=nn.ReLU),
    dict(actor="mlp"),
    dict(net_arch=dict(pi=[32], vf=[16])),
    dict(net_arch=dict(pi=[], vf=[64, 64])),
    dict(n_heads=2, d_model=8),
]


@pytest.mark.parametrize("kwargs", CASES, ids=[str(c) for c in CASES])
def test_the_means_are_the_torch_actors(kwargs: dict) -> None:
    policy = make_policy(**kwargs)
    obs = random_rows(LAYOUT, 64, np.random.default_rng(1))
    actor = NumpyActor.of(policy)
    assert actor is not None
    got = actor.mean(obs)
    assert got.dtype == np.float32 and got.shape == (64, 2)
    np.testing.assert_allclose(got, torch_means(policy, obs), rtol=1e-5, atol=1e-5)


def test_nearest_rows_and_rows_with_trailing_padding() -> None:
    """Nearest rows (a sixth block) and batches whose last slots are padding everywhere (trimmed)."""
    for layout, n in ((ObsLayout(n_max=4, n_beams=8, nearest=True), None), (LAYOUT, np.array([1, 2, 2, 3] * 4))):
        policy = make_policy(layout)
        obs = random_rows(layout, 16, np.random.default_rng(2), n)
        np.testing.assert_allclose(NumpyActor.of(policy).mean(obs), torch_means(policy, obs), rtol=1e-5, atol=1e-5)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), batch=st.integers(1, 40), actor=st.sampled_from(["attention", "mlp"]))
def test_the_means_agree_on_random_rows_and_weights(seed: int, batch: int, actor: str) -> None:
    policy = make_policy(seed=seed % 1000, actor=actor)
    obs = random_rows(LAYOUT, batch, np.random.default_rng(seed))
    np.testing.assert_allclose(NumpyActor.of(policy).mean(obs), torch_means(policy, obs), rtol=1e-5, atol=1e-5)


def test_slots_outside_the_communication_mask_have_no_influence() -> None:
    """Decentralised as the torch actor: changing a slot outside M_i (eq. 9) changes nothing."""
    policy = make_policy()
    obs = random_rows(LAYOUT, 8, np.random.default_rng(3), np.full(8, 5))
    parts = LAYOUT.split(obs)
    parts.comm[:, 3] = 0.0
    before = NumpyActor.of(policy).mean(obs)
    parts.nodes[:, 3] += 5.0
    parts.poses[:, 3] -= 2.0
    np.testing.assert_array_equal(NumpyActor.of(policy).mean(obs), before)


@pytest.mark.parametrize("actor", ["attention", "mlp"])
def test_the_ego_is_read_whatever_its_mask_says(actor: str) -> None:
    """As the torch actor: the ego's slot counts even in a row whose own comm entry is 0."""
    policy = make_policy(actor=actor)
    obs = random_rows(LAYOUT, 8, np.random.default_rng(7))
    LAYOUT.split(obs).comm[:, 0] = 0.0
    np.testing.assert_allclose(NumpyActor.of(policy).mean(obs), torch_means(policy, obs), rtol=1e-5, atol=1e-5)


def test_an_activation_it_does_not_compute_keeps_the_torch_forward() -> None:
    policy = make_policy(activation_fn=nn.ELU)
    assert NumpyActor.of(policy) is None
    obs = random_rows(LAYOUT, 6, np.random.default_rng(4))
    with th.no_grad():
        means = policy.get_distribution(th.as_tensor(obs)).distribution.mean
        actions = policy(th.as_tensor(obs), deterministic=True)[0]
    assert th.equal(actions, means)  # the torch path, bit for bit


def test_the_rollout_forward_follows_every_weight_update() -> None:
    """The policy's numpy copy is made again when a weight changes (an optimiser step, load_state_dict)."""
    policy = make_policy()
    obs = th.as_tensor(random_rows(LAYOUT, 10, np.random.default_rng(5)))
    with th.no_grad():
        first = policy(obs, deterministic=True)[0].clone()
    loss = policy.evaluate_actions(obs, th.zeros(10, 2))[1].sum()
    policy.optimizer.zero_grad()
    loss.backward()
    policy.optimizer.step()
    with th.no_grad():
        second = policy(obs, deterministic=True)[0].clone()
    assert not th.allclose(first, second)
    th.testing.assert_close(second, th.as_tensor(torch_means(policy, obs.numpy())), rtol=1e-5, atol=1e-5)
    state = {k: v + 0.1 for k, v in policy.state_dict().items()}
    policy.load_state_dict(state)
    with th.no_grad():
        third = policy(obs, deterministic=True)[0]
    th.testing.assert_close(third, th.as_tensor(torch_means(policy, obs.numpy())), rtol=1e-5, atol=1e-5)


def test_non_finite_means_are_an_error_on_the_numpy_path() -> None:
    policy = make_policy()
    with th.no_grad():
        policy.action_net.bias[1] = float("inf")
        with pytest.raises(ValueError, match="action means are not finite"):
            policy(th.as_tensor(random_rows(LAYOUT, 3, np.random.default_rng(6))))


def test_numpy_rollouts_off_gives_the_torch_numbers_bit_for_bit() -> None:
    policy = make_policy()
    obs = th.as_tensor(random_rows(LAYOUT, 12, np.random.default_rng(8)))
    th.manual_seed(3)
    with_grad = [t.detach() for t in policy(obs)]
    policy.numpy_rollouts = False
    th.manual_seed(3)
    with th.no_grad():
        without = policy(obs)
    for a, b in zip(with_grad, without):
        assert th.equal(a, b)


def test_the_gaussian_is_sb3s_around_the_same_means() -> None:
    """Draws (mean + noise * std) and log-probabilities with torch's formulas, from torch's draws."""
    policy = make_policy()
    with th.no_grad():
        policy.log_std.copy_(th.tensor([-0.3, 0.4]))
    actor = NumpyActor.of(policy)
    mean = np.random.default_rng(9).normal(size=(20, 2)).astype(np.float32)
    with th.no_grad():
        dist = policy._gaussian(th.as_tensor(mean))
        th.manual_seed(4)
        want = dist.get_actions()
    th.manual_seed(4)
    actions, log_prob = actor.gaussian(mean, th.randn(mean.shape).numpy())
    np.testing.assert_allclose(actions, want.numpy(), rtol=0, atol=1e-7)
    with th.no_grad():
        np.testing.assert_allclose(log_prob, dist.log_prob(want).numpy(), rtol=1e-6, atol=1e-6)
        mode, mode_log_prob = actor.gaussian(mean, None)
        assert np.array_equal(mode, mean)
        np.testing.assert_allclose(mode_log_prob, dist.log_prob(th.as_tensor(mean)).numpy(), rtol=1e-6, atol=1e-6)
