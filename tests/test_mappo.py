"""MAPPO's training details on SB3: active masks and value normalisation (gbsrl_sb3.algos.ppo, nn.value_norm)."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from envs import coop_nav_v0
from gbsrl_sb3.algos.ppo import MAPPO, masked_mean
from gbsrl_sb3.algos.rollout import ActiveRolloutBuffer
from gbsrl_sb3.nn.policies import GraphActorCriticPolicy
from gbsrl_sb3.nn.value_norm import NormalisedValueHead, ValueNorm
from gbsrl_sb3.safety.cblf import CBLFConfig
from gbsrl_sb3.safety.wrappers import CBLFVecEnvWrapper
from gbsrl_sb3.vec_env import make_vec_env

th.set_num_threads(1)


class ArriveEnv(gym.Env):
    """1-D toy: ``info["arrived"]`` becomes True after ``arrive_at`` steps, the episode ends after 6."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, arrive_at: int) -> None:
        self.arrive_at, self.t = arrive_at, 0

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        return np.array([self.t / 6, 1.0, -1.0], dtype=np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return self._obs(), -float(np.square(action).sum()), self.t >= 6, False, {"arrived": self.t >= self.arrive_at}


def toy_model(n_epochs: int = 1) -> MAPPO:
    venv = DummyVecEnv([lambda: ArriveEnv(2), lambda: ArriveEnv(99)])
    return MAPPO("MlpPolicy", venv, n_steps=8, batch_size=4, n_epochs=n_epochs, seed=0, device="cpu")


def test_active_mask_follows_the_arrivals_and_resets_with_the_episode():
    model = toy_model()
    model.learn(8)
    assert model.rollout_buffer.generator_ready  # trained: SB3 flattened the arrays env by env
    active = model.rollout_buffer.active.reshape(2, 8).T  # [n_steps, n_envs]
    # robot 0 arrives at its 2nd step: its 3rd..6th observations are inactive, the next episode acts again
    assert active[:, 0].tolist() == [1, 1, 0, 0, 0, 0, 1, 1]
    assert active[:, 1].tolist() == [1] * 8


def test_an_inactive_row_contributes_zero_gradient():
    """Whatever an inactive row holds (observation, action, advantage, return), the update is the same."""
    model = toy_model(n_epochs=2)
    model.learn(8)  # a filled buffer, with inactive rows
    buf = model.rollout_buffer
    assert isinstance(buf, ActiveRolloutBuffer) and 0 < buf.active.sum() < buf.active.size
    params = copy.deepcopy(model.policy.state_dict())
    opt = copy.deepcopy(model.policy.optimizer.state_dict())

    def update(scramble: bool) -> dict:
        model.policy.load_state_dict(params)
        model.policy.optimizer.load_state_dict(copy.deepcopy(opt))  # load_state_dict keeps the tensors it is given
        saved = {k: getattr(buf, k).copy() for k in ("observations", "actions", "advantages", "returns", "active")}
        if scramble:
            rng = np.random.default_rng(1)
            off = ~buf.active.astype(bool).ravel()  # [rows]
            for k, size in (("observations", 5), ("actions", 5), ("advantages", 100), ("returns", 100)):
                getattr(buf, k)[off] = rng.normal(size=getattr(buf, k)[off].shape) * size
        assert buf.generator_ready  # flat arrays, rows as sampled
        np.random.seed(0)  # the same minibatches
        model.train()
        for k, v in saved.items():
            setattr(buf, k, v)
        return copy.deepcopy(model.policy.state_dict())

    clean, scrambled = update(False), update(True)
    assert all(th.equal(clean[k], scrambled[k]) for k in clean)
    model.use_active_masks = False  # without the masks the same scramble changes the update
    clean, scrambled = update(False), update(True)
    assert not all(th.equal(clean[k], scrambled[k]) for k in clean)


def test_masked_mean_ignores_masked_entries_and_survives_an_empty_mask():
    x = th.tensor([1.0, 2.0, 100.0])
    assert masked_mean(x, th.tensor([1.0, 1.0, 0.0])).item() == 1.5
    assert masked_mean(x, th.zeros(3)).item() == 0.0


def test_mappo_trains_the_graph_policy_on_coop_nav_and_round_trips(tmp_path):
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=3, t_max=40), n_worlds=2, seed=0)
    model = MAPPO(GraphActorCriticPolicy, venv, n_steps=32, batch_size=96, n_epochs=1, seed=0, device="cpu",
                  policy_kwargs=dict(d_model=16, value_norm="popart"))
    model.learn(2 * 96)
    assert model.rollout_buffer.active.min() in (0.0, 1.0)
    assert model.logger.name_to_value["train/value_norm_sigma"] != 1.0
    model.save(tmp_path / "m.zip")
    loaded = MAPPO.load(tmp_path / "m.zip", device="cpu")
    obs = venv.reset()
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    with th.no_grad():
        t = th.as_tensor(obs)
        assert th.equal(model.policy.predict_values(t), loaded.policy.predict_values(t))  # the statistics were saved


def test_plain_sb3_ppo_still_runs_the_graph_policy():
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=2, t_max=20), n_worlds=1, seed=0)
    PPO(GraphActorCriticPolicy, venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu",
        policy_kwargs=dict(d_model=16)).learn(32)


# --- value normalisation ---------------------------------------------------------------------------
def test_value_norm_estimates_mean_and_std_without_bias():
    norm = ValueNorm(beta=0.9)
    assert norm.stats()[0].item() == 0.0 and norm.stats()[1].item() == 1.0  # identity before any data
    rng = np.random.default_rng(0)
    norm.update(th.as_tensor(rng.normal(5.0, 3.0, 100_000)))  # one update: debiased, not 10% of the mean
    mu, sigma = norm.stats()
    assert mu.item() == pytest.approx(5.0, abs=0.05) and sigma.item() == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize("preserve", [True, False])
def test_popart_preserves_the_outputs_and_running_does_not(preserve: bool):
    th.manual_seed(0)
    head = NormalisedValueHead(th.nn.Linear(4, 1), preserve_outputs=preserve)
    latent = th.randn(16, 4)
    head.update(th.randn(1000) * 2 + 1)
    before = head(latent).detach()
    head.update(th.randn(1000) * 50 - 30)  # the statistics move a lot
    after = head(latent).detach()
    assert th.allclose(before, after, atol=1e-4) == preserve


def test_value_loss_is_on_normalised_targets():
    """With value_norm, rewards scaled by 1000 give the same normalised value loss scale (no explosion)."""
    losses = {}
    for scale in (1.0, 1000.0):
        venv = DummyVecEnv([lambda s=scale: gym.wrappers.TransformReward(ArriveEnv(99), lambda r: r * s - s)])
        model = MAPPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.policy.value_net = NormalisedValueHead(model.policy.value_net)
        model.learn(64)
        losses[scale] = model.logger.name_to_value["train/value_loss"]
    assert losses[1000.0] < 100 * losses[1.0]


# --- minibatches of whole world-steps (the critic once per world) ----------------------------------


def world_model(n_agents: int = 3, batch_size: int = 48, **kwargs) -> MAPPO:
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=n_agents, t_max=40), n_worlds=2, seed=0)
    kwargs.setdefault("policy_kwargs", dict(d_model=16))
    return MAPPO(GraphActorCriticPolicy, venv, n_steps=16, batch_size=batch_size, n_epochs=1, seed=0, device="cpu",
                 **kwargs)


def test_world_minibatches_hold_whole_world_steps_and_every_row_once():
    model = world_model()
    model.learn(2 * 16 * 6)
    buf = model.rollout_buffer
    assert buf.world_size == 3
    order = buf.sample_order()
    assert sorted(order.tolist()) == list(range(buf.buffer_size * buf.n_envs))  # a permutation of the rows
    env, step = np.divmod(order.reshape(-1, 3), buf.buffer_size)  # [G, 3] each; flat index = env * n_steps + step
    assert (step == step[:, :1]).all()  # one step per group
    assert (env == env[:, :1] + np.arange(3)).all() and (env[:, 0] % 3 == 0).all()  # one world, robots in order
    obs = th.as_tensor(buf.observations[order[:48]])
    assert model.policy.rows_per_world(obs) == 3  # what the critic checks on every minibatch


def test_samples_are_sb3s_and_own_their_memory():
    """The minibatch tensors hold what SB3's buffer hands out for the same rows, and writing to the
    buffer afterwards (the next rollout) does not change them."""
    model = toy_model()
    model.learn(16)
    buf = model.rollout_buffer
    samples = list(buf.get(4))  # flattens the buffer, as in training
    inds = np.array([5, 0, 13, 7])
    ours = buf._get_samples(inds)
    sb3 = super(ActiveRolloutBuffer, buf)._get_samples(inds)
    for a, b in zip(ours, sb3):
        assert th.equal(a, b) and a.dtype == b.dtype
    assert th.equal(ours.active, th.as_tensor(buf.active[inds].flatten()))
    kept = [t.clone() for t in ours]
    for name in ("observations", "actions", "values", "log_probs", "advantages", "returns", "active"):
        getattr(buf, name)[...] = 7.0
    assert all(th.equal(t, k) for t, k in zip(ours, kept))
    assert len(samples) == 4


def test_world_minibatches_fall_back_to_sb3s_shuffle():
    assert world_model(batch_size=40).rollout_buffer.world_size is None  # 40 rows: not whole worlds of 3
    model = world_model(world_minibatches=False)
    model.learn(2 * 16 * 6)
    buf = model.rollout_buffer
    assert buf.world_size is None
    np.random.seed(3)
    order = buf.sample_order()
    np.random.seed(3)
    assert np.array_equal(order, np.random.permutation(buf.buffer_size * buf.n_envs))  # SB3's own order


def test_world_and_row_minibatches_give_the_same_losses():
    """The same rows, sampled as whole worlds or one by one: values, log-probs and the value loss agree."""
    model = world_model()
    model.learn(2 * 16 * 6)
    buf = model.rollout_buffer
    rows = buf.sample_order()[:48]
    shuffled = np.random.default_rng(0).permutation(rows)
    obs, act = th.as_tensor(buf.observations), th.as_tensor(buf.actions)
    with th.no_grad():
        v_world, lp_world, _ = model.policy.evaluate_actions(obs[rows], act[rows])
        v_rows, lp_rows, _ = model.policy.evaluate_actions(obs[shuffled], act[shuffled])
    inv = {int(r): i for i, r in enumerate(shuffled)}
    idx = th.as_tensor([inv[int(r)] for r in rows])
    assert th.allclose(v_world, v_rows[idx], atol=1e-5) and not th.equal(v_world, v_world.roll(1, 0))
    assert th.allclose(lp_world, lp_rows[idx], atol=1e-6)  # the actor reads every row on its own either way


# --- the rollout's values in one batched pass ------------------------------------------------------


class ValuesSeen(BaseCallback):
    """Whether the values SB3 got from the forward were NaN, at every rollout step (or stops at ``stop_at``)."""

    def __init__(self, stop_at: int | None = None) -> None:
        super().__init__()
        self.nan: list[bool] = []
        self.stop_at = stop_at

    def _on_step(self) -> bool:
        self.nan.append(bool(th.isnan(self.locals["values"]).all()))
        return len(self.nan) != self.stop_at


@pytest.mark.parametrize("value_norm", [None, "running"])
def test_batched_values_are_the_step_by_step_values(value_norm):
    """One rollout with the values computed in one pass before GAE and one with the critic at every
    step, from the same seed: the same actions, log-probs, rewards and episode starts bitwise, the
    values, returns and advantages to float rounding (timeouts bootstrapped on the way)."""
    buffers, seen = [], []
    for batched in (True, False):
        venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=3, t_max=6), n_worlds=2, seed=0)
        model = MAPPO(GraphActorCriticPolicy, venv, n_steps=16, batch_size=48, n_epochs=1, seed=0, device="cpu",
                      batched_values=batched, policy_kwargs=dict(d_model=16, value_norm=value_norm))
        values = ValuesSeen()
        model.learn(16 * 6, callback=values)  # one rollout, in which every world times out twice
        buffers.append(model.rollout_buffer)
        seen.append(values.nan)
    assert seen == [[True] * 16, [False] * 16]  # the forward left the values out in the batched rollout only
    got, want = buffers
    for name in ("observations", "actions", "log_probs", "rewards", "episode_starts", "active"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    assert got.episode_starts.sum() >= 2 * 6  # the timeouts were bootstrapped inside the rollout
    assert not np.isnan(got.values).any() and np.abs(got.values).max() > 0
    for name in ("values", "returns", "advantages"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-4, atol=1e-5, err_msg=name)
    assert buffers[0].value_fn is None  # only set during the rollout


def test_deferred_forward_samples_as_the_full_forward():
    """Inside deferring_values the forward draws the same actions and log-probs from the same
    random state, with NaN values; predict_values is untouched, and the flag is restored."""
    model = world_model()
    policy, obs = model.policy, th.as_tensor(model.env.reset())
    with th.no_grad():
        th.manual_seed(1)
        actions, values, log_prob = policy(obs)
        th.manual_seed(1)
        with policy.deferring_values():
            d_actions, d_values, d_log_prob = policy(obs)
            assert th.equal(policy.predict_values(obs), values)
    assert th.equal(actions, d_actions) and th.equal(log_prob, d_log_prob)
    assert d_values.shape == values.shape and th.isnan(d_values).all()
    with pytest.raises(RuntimeError), policy.deferring_values():
        raise RuntimeError
    assert not policy._values_deferred and not th.isnan(policy(obs)[1]).any()


def test_a_stopped_rollout_keeps_the_values_of_its_steps_and_chunks_hold_whole_steps():
    """A callback that stops a batched rollout after 5 steps leaves the values of those steps
    filled (as a step-by-step rollout would) and nothing deferred; the values computed in
    chunks of any size (whole vector steps each) are those of one call."""
    model = world_model()
    model.learn(16 * 6, callback=ValuesSeen(stop_at=5))
    buf = model.rollout_buffer
    assert buf.pos == 4 and not buf.full  # SB3 stores a step after its callback: 4 stored when the 5th stops
    assert not np.isnan(buf.values[:buf.pos]).any() and buf.value_fn is None and not model.policy._values_deferred
    obs = buf.observations[:buf.pos].reshape(-1, *buf.obs_shape)  # [4 * 6 rows]
    whole = model._values_of(obs)
    np.testing.assert_allclose(buf.values[:buf.pos].ravel(), whole, rtol=1e-5, atol=1e-6)
    for chunk in (1, 5, 6, 13):  # fewer rows than a vector step, and not a multiple of one
        np.testing.assert_allclose(model._values_of(obs, chunk=chunk), whole, rtol=1e-5, atol=1e-6)


# --- executed actions: the screen's action in the buffer, with its log-probability -----------------


def screened_model(**kwargs) -> MAPPO:
    fn = lambda: coop_nav_v0.parallel_env("dense", n_agents=3, t_max=40)  # noqa: E731
    venv = CBLFVecEnvWrapper(make_vec_env(fn, 2, seed=0), CBLFConfig.from_env(fn(), r_safe=0.6))  # wide: often screened
    return MAPPO(GraphActorCriticPolicy, venv, n_steps=32, batch_size=48, n_epochs=1, seed=0, device="cpu",
                 policy_kwargs=dict(d_model=16), **kwargs)


class ExecutedSeen(BaseCallback):
    """Records, step by step, the screen's executed actions and intervened rows (from the infos)."""

    def __init__(self) -> None:
        super().__init__()
        self.executed, self.intervened, self.sampled = [], [], []

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        self.executed.append(np.stack([info["cblf_action"] for info in infos]))
        self.intervened.append(np.array([info["cblf_intervened"] for info in infos]))
        self.sampled.append(self.locals["actions"].copy())
        return True


@pytest.mark.parametrize("executed", [True, False])
def test_executed_actions_store_the_screens_action_with_its_log_probability(executed: bool):
    """With executed_actions the rows the screen intervened in hold its executed action, every
    other row the policy's sample, and every stored log-probability is that of the stored action
    under the rollout's policy; without it the buffer holds the samples, as SB3's PPO."""
    model = screened_model(executed_actions=executed)
    seen = ExecutedSeen()
    model.learn(32 * 6, callback=seen)  # one rollout, then one update: the buffer is flattened env by env
    buf = model.rollout_buffer
    intervened = np.stack(seen.intervened)  # [n_steps, n_envs]
    assert 0 < intervened.mean() < 1, "the dense scenario should make the screen intervene in some rows"
    stored = buf.actions.reshape(6, 32, -1).transpose(1, 0, 2)  # back to [n_steps, n_envs, 2]
    expected = np.where(intervened[..., None] & executed, np.stack(seen.executed), np.stack(seen.sampled))
    np.testing.assert_array_equal(stored, expected.astype(np.float32))
    assert (buf.replaced == (intervened & executed)).all()
    assert buf.log_prob_fn is None and buf.value_fn is None  # nothing left set after the rollout


def test_executed_log_probabilities_are_those_of_the_rollouts_policy():
    """The log-probabilities of the replaced rows, computed once before GAE, equal the policy's
    log-probability of the executed action at that step (the policy does not change in a rollout)."""
    model = screened_model(executed_actions=True)
    logged = {}

    class BeforeUpdate(BaseCallback):
        def _on_rollout_end(self) -> None:
            b = self.model.rollout_buffer
            obs = th.as_tensor(b.observations.reshape(-1, *b.obs_shape))
            acts = th.as_tensor(b.actions.reshape(-1, b.action_dim))
            with th.no_grad():
                logged["expected"] = self.model.policy.get_distribution(obs).log_prob(acts).numpy()
            logged["stored"], logged["replaced"] = b.log_probs.reshape(-1).copy(), b.replaced.reshape(-1).copy()

        def _on_step(self) -> bool:
            return True

    model.learn(32 * 6, callback=BeforeUpdate())
    assert logged["replaced"].any()
    np.testing.assert_allclose(logged["stored"], logged["expected"], rtol=1e-5, atol=1e-5)  # every row


def test_executed_actions_without_a_screen_say_what_is_missing():
    model = world_model(executed_actions=True)
    with pytest.raises(ValueError, match=r"cblf_action.*CBLFVecEnvWrapper"):
        model.learn(16 * 6)
