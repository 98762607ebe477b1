"""MADDPG, MATD3 and MASAC (gbsrl_sb3.algos.offpolicy): the joint critic, the decentralised actor,
world-level replay, the targets, save / load, and a short learn that must improve the return."""

from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.noise import NormalActionNoise

from envs import coop_nav_v0
from gbsrl_sb3.algos.masac import MASAC, MASACPolicy
from gbsrl_sb3.algos.matd3 import MADDPG, MATD3, MATD3Policy
from gbsrl_sb3.algos.replay import WorldReplayBuffer, ego_slot_order
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.joint_critic import JointCritic, ego_joint_actions
from gbsrl_sb3.vec_env import make_vec_env

th.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ObsLayout(n_max=4, n_beams=4)
"""Small layout (node_dim 12) for the unit tests."""
ACT = spaces.Box(-1.0, 1.0, (2,), np.float32)
ALGOS = [(MADDPG, MATD3Policy), (MATD3, MATD3Policy), (MASAC, MASACPolicy)]


def obs_space(layout: ObsLayout) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, (layout.size,), np.float32)


def world_rows(layout: ObsLayout, own: np.ndarray, comm: np.ndarray | None = None,
               poses: np.ndarray | None = None) -> np.ndarray:
    """The ego-first rows of one world of N robots, from every robot's own node.

    :param layout: the layout
    :param own: ``[N, F]`` every robot's own node
    :param comm: ``[N, N]`` 0/1 in robot order (default: everyone within R_c)
    :param poses: ``[N, N, 3]`` E_ij in robot order (default: random)
    :return: ``[N, D]``
    """
    n, n_max = len(own), layout.n_max
    o = ego_slot_order(n)  # [N, N]
    comm = np.ones((n, n)) if comm is None else comm
    poses = np.random.default_rng(1).normal(size=(n, n, 3)) if poses is None else poses
    nodes = np.zeros((n, n_max, layout.node_dim))
    nodes[:, :n] = own[o]  # slot j of ego i: robot o[i, j]
    pose = np.zeros((n, n_max, 3))
    pose[:, :n] = poses[np.arange(n)[:, None], o]
    pose[:, 0] = 0.0  # E_ii = 0
    c = np.zeros((n, n_max))
    c[:, :n] = comm[np.arange(n)[:, None], o]
    c[:, 0] = 1.0
    present = np.zeros((n, n_max))
    present[:, :n] = 1.0
    adjacency = np.zeros((n, n_max, n_max))
    adjacency[:, :n, :n] = comm[o[:, :, None], o[:, None, :]]
    return layout.build(nodes, pose, c, present, adjacency)


# --- the joint critic ------------------------------------------------------------------------
def test_ego_joint_actions_follow_the_slot_order():
    order = th.as_tensor(ego_slot_order(3))
    actions = th.arange(2 * 3 * 2, dtype=th.float32).view(2, 3, 2)  # [B, N, A], all distinct
    joint = ego_joint_actions(actions, order, n_max=5)  # [B, N, 5, A]
    assert joint.shape == (2, 3, 5, 2)
    for i in range(3):
        assert th.equal(joint[:, i, 0], actions[:, i])  # slot 0 = the ego's own action
        others = [j for j in range(3) if j != i]
        for slot, robot in enumerate(others, start=1):
            assert th.equal(joint[:, i, slot], actions[:, robot])
    assert not joint[:, :, 3:].any()  # padding slots: zeros


def test_critic_reads_every_present_robot_and_the_joint_action_but_not_padding():
    th.manual_seed(0)
    critic = JointCritic(obs_space(LAYOUT), ACT, [32, 32], LAYOUT, n_critics=2)
    rng = np.random.default_rng(0)
    obs = th.as_tensor(world_rows(LAYOUT, rng.normal(size=(3, LAYOUT.node_dim)))[:1])  # ego 0 of 3 robots, 4 slots
    joint = th.as_tensor(rng.uniform(-1, 1, (1, LAYOUT.n_max, 2)), dtype=th.float32)  # slot 3 is padding

    def q(o: th.Tensor, a: th.Tensor) -> th.Tensor:
        return th.cat(critic(o, a), dim=1)  # [1, 2]

    q0 = q(obs, joint)
    for slot in range(3):  # the ego (slot 0) and the two other present robots
        action = joint.clone()
        action[:, slot] += 0.5  # that robot's action
        assert (q(obs, action) - q0).abs().min() > 1e-6, slot
        node = obs.clone()
        LAYOUT.split(node).nodes[:, slot] += 0.5  # that robot's node
        assert (q(node, joint) - q0).abs().min() > 1e-6, slot
    padded_obs, padded_joint = obs.clone(), joint.clone()
    parts = LAYOUT.split(padded_obs)
    parts.nodes[:, 3] = 7.0  # the padding slot's content
    parts.poses[:, 3] = 7.0
    padded_joint[:, 3] = 0.9
    assert th.equal(q(padded_obs, padded_joint), q0)
    assert th.equal(critic.q1_forward(obs, joint), q0[:, :1])


# --- the decentralised actor -------------------------------------------------------------------
@pytest.mark.parametrize("policy_class", [MATD3Policy, MASACPolicy])
@pytest.mark.parametrize("actor", ["mlp", "attention"])
def test_actor_ignores_robots_outside_comm_range(policy_class, actor):
    th.manual_seed(0)
    policy = policy_class(obs_space(LAYOUT), ACT, lambda _: 1e-3, layout=LAYOUT, actor=actor, d_model=8, n_heads=2)
    rng = np.random.default_rng(0)
    comm = np.ones((3, 3))
    comm[0, 2] = comm[2, 0] = 0  # robot 2 is outside robot 0's R_c, robot 1 inside
    obs = th.as_tensor(world_rows(LAYOUT, rng.normal(size=(3, LAYOUT.node_dim)), comm)[:1])

    def act(o: th.Tensor) -> th.Tensor:
        with th.no_grad():
            return policy._predict(o, deterministic=True)

    a0 = act(obs)
    far, near = obs.clone(), obs.clone()
    assert LAYOUT.split(far).comm[0, 2] == 0 and LAYOUT.split(far).present[0, 2] == 1
    LAYOUT.split(far).nodes[:, 2] += 3.0
    LAYOUT.split(far).poses[:, 2] += 3.0
    LAYOUT.split(near).nodes[:, 1] += 3.0
    assert th.equal(act(far), a0)
    assert (act(near) - a0).abs().max() > 1e-6


@pytest.mark.parametrize("policy_class", [MATD3Policy, MASACPolicy])
def test_joint_critic_policies_refuse_nearest_rows(policy_class):
    """The joint critic pairs every robot's row and action in robot order; nearest rows do not hold it."""
    near = ObsLayout(3, 36, nearest=True)
    with pytest.raises(ValueError, match="nearest rows"):
        policy_class(obs_space(near), ACT, lambda _: 1e-3, layout=near, d_model=8, n_heads=2)


# --- world-level replay ------------------------------------------------------------------------
def tagged_actions(n_rows: int, step: int) -> np.ndarray:
    """``[rows, 2]``: v = -1 (stand still), w = (row + 1) / 10 + (step % 6) / 1000 tags the row and the step."""
    return np.stack([np.full(n_rows, -1.0), (np.arange(n_rows) + 1) / 10 + (step % 6) / 1000], axis=1).astype(np.float32)


def test_replay_samples_world_transitions_in_slot_order_and_handles_timeouts():
    n, worlds, t_max = 3, 2, 6
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env("random", n_agents=n, t_max=t_max), worlds, seed=0)
    lay = venv.get_attr("layout")[0]
    buf = WorldReplayBuffer(1000 * n * worlds, venv.observation_space, venv.action_space, "cpu", n * worlds, layout=lay)
    obs = venv.reset()
    stored = {}
    for step in range(3 * t_max):
        actions = tagged_actions(n * worlds, step)
        new_obs, rewards, dones, infos = venv.step(actions)
        next_obs = new_obs.copy()
        for k, done in enumerate(dones):  # what SB3's _store_transition does
            if done:
                next_obs[k] = infos[k]["terminal_observation"]
        buf.add(obs, next_obs, actions, rewards, dones, infos)
        stored[step] = (obs, actions)
        obs = new_obs
    assert buf.n_agents == n and buf.n_worlds == worlds
    assert buf.dones.sum() == 3 * n * worlds and buf.timeouts.sum() == 3 * n * worlds  # every episode timed out
    np.random.seed(0)
    s = buf.sample(256)
    assert s.observations.shape == (256, n, lay.size) and s.actions.shape == (256, n, 2)
    assert s.rewards.shape == s.dones.shape == s.active.shape == (256, n)
    assert not s.dones.any()  # timeouts bootstrap
    for b in range(256):
        act = s.actions[b].numpy()  # [N, 2]
        rows = np.floor(act[:, 1] * 10 + 1e-4).astype(int) - 1  # the tag's row
        step_tag = np.rint((act[:, 1] - (rows + 1) / 10) * 1000).astype(int)  # the tag's step % 6
        assert rows[0] % n == 0 and np.array_equal(rows, rows[0] + np.arange(n))  # one world, robot order
        assert len(set(step_tag)) == 1  # the same step
        steps = [t for t in stored if t % 6 == step_tag[0]]
        assert any(np.array_equal(stored[t][0][rows], s.observations[b].numpy()) for t in steps)
    # each ego's joint action, slot by slot, is the action of the robot whose node is in that slot
    joint = ego_joint_actions(s.actions, buf.slot_order(), lay.n_max)  # [B, N, n_max, A]
    nodes = lay.split(s.observations).nodes  # [B, N, n_max, F]
    for b in range(0, 256, 17):
        for i in range(n):
            for j in range(n):
                robot = [m for m in range(n) if th.equal(nodes[b, m, 0], nodes[b, i, j])]
                assert robot and th.equal(joint[b, i, j], s.actions[b, robot[0]])
            assert not joint[b, i, n:].any()


def test_replay_terminations_and_arrivals():
    own = np.random.default_rng(0).normal(size=(2, LAYOUT.node_dim))
    rows = world_rows(LAYOUT, own)
    buf = WorldReplayBuffer(20, obs_space(LAYOUT), ACT, "cpu", n_envs=2, layout=LAYOUT)
    a = np.zeros((2, 2), np.float32)
    r = np.array([1.0, 2.0], np.float32)
    arrived = [{"arrived": False}, {"arrived": True}]
    buf.add(rows, rows, a, r, np.array([False, False]), arrived)  # robot 1 arrives at step 0
    buf.add(rows, rows, a, r, np.array([True, True]), arrived)  # collision of robot 0: terminated
    buf.add(rows, rows, a, r, np.array([False, False]), [{}, {}])  # a new episode
    np.testing.assert_array_equal(buf.active[:3], [[1, 1], [1, 0], [1, 1]])  # ignored: arrived before the step
    np.testing.assert_array_equal(buf.next_active[:3], [[1, 0], [1, 0], [1, 1]])
    np.random.seed(0)
    s = buf.sample(64)
    assert s.observations.shape == (64, 2, LAYOUT.size)
    terminated = s.active[:, 1] == 0  # only step 1 has robot 1 inactive at t
    assert terminated.any() and th.equal(s.dones[terminated], th.ones(int(terminated.sum()), 2))
    assert not s.dones[~terminated].any()
    np.testing.assert_array_equal(s.rewards.numpy(), np.tile(r, (64, 1)))


def test_replay_refuses_rows_out_of_slot_order():
    rows = world_rows(LAYOUT, np.random.default_rng(0).normal(size=(3, LAYOUT.node_dim)))
    swapped = rows.copy()
    parts = LAYOUT.split(swapped)
    parts.nodes[0, [1, 2]] = parts.nodes[0, [2, 1]]  # robot 0 lists robot 2 before robot 1
    buf = WorldReplayBuffer(30, obs_space(LAYOUT), ACT, "cpu", n_envs=3, layout=LAYOUT)
    with pytest.raises(ValueError, match="slot order"):
        buf.add(swapped, swapped, np.zeros((3, 2)), np.zeros(3), np.zeros(3), [{}] * 3)
    with pytest.raises(ValueError, match="do not split"):
        WorldReplayBuffer(30, obs_space(LAYOUT), ACT, "cpu", n_envs=4, layout=LAYOUT).add(
            rows, rows, np.zeros((3, 2)), np.zeros(3), np.zeros(3), [{}] * 3)


def test_sb3_stores_the_terminal_observation_as_next_obs():
    n, worlds = 2, 2
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env("random", n_agents=n, t_max=5), worlds, seed=0)
    model = MATD3("MlpPolicy", venv, learning_starts=10**6, buffer_size=10**4, seed=0)
    model.learn(12 * n * worlds)
    buf = model.replay_buffer
    assert isinstance(buf, WorldReplayBuffer) and buf.pos == 12
    obs, nxt, done = buf.observations[:12], buf.next_observations[:12], buf.dones[:12].astype(bool)  # [T, rows, ...]
    for t in range(11):
        for row in range(n * worlds):
            assert np.array_equal(nxt[t, row], obs[t + 1, row]) != done[t, row]  # done: terminal row, not the reset


# --- targets and losses --------------------------------------------------------------------------
def test_matd3_target_uses_every_robots_target_action_on_its_own_next_row():
    n, worlds = 3, 2
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env("random", n_agents=n, t_max=20), worlds, seed=0)
    model = MATD3("MlpPolicy", venv, learning_starts=10**6, buffer_size=10**4, seed=0, target_policy_noise=0.0)
    model.learn(8 * n * worlds)
    np.random.seed(0)
    batch = model._ego_batch(4)  # [4 N] ego rows
    with th.no_grad():
        got = model._target_q(batch, (4, n))  # [4 N, 1]
        nxt = batch.next_obs.view(4, n, -1)
        a_next = model.actor_target(batch.next_obs).view(4, n, 2) * batch.next_active.view(4, n, 1)
        want = th.zeros(4 * n, 1)
        for b in range(4):
            for i in range(n):
                joint = th.zeros(1, model.policy.layout.n_max, 2)
                for slot, robot in enumerate([i] + [j for j in range(n) if j != i]):
                    joint[0, slot] = a_next[b, robot]
                q = th.cat(model.critic_target(nxt[b, i:i + 1], joint), dim=1).min()
                k = b * n + i
                want[k] = batch.rewards[k] + (1 - batch.dones[k]) * model.gamma * q
    th.testing.assert_close(got, want)


def test_maddpg_is_matd3_with_one_critic_no_delay_no_target_noise():
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env("random", n_agents=2, t_max=20), 1, seed=0)
    maddpg, matd3 = MADDPG("MlpPolicy", venv, seed=0), MATD3("MlpPolicy", venv, seed=0)
    assert maddpg.critic.n_critics == 1 and matd3.critic.n_critics == 2
    assert maddpg.policy_delay == 1 and maddpg.target_policy_noise == 0.0 and matd3.policy_delay == 2
    params = inspect.signature(MADDPG.__init__).parameters
    assert "policy_delay" not in params and "target_policy_noise" not in params and "batch_size" in params


# --- save / load ---------------------------------------------------------------------------------
@pytest.mark.parametrize("algo, policy", ALGOS, ids=[a.__name__ for a, _ in ALGOS])
def test_save_load_round_trip(algo, policy, tmp_path):
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env("random", n_agents=2, t_max=20), 1, seed=0)
    model = algo(policy, venv, learning_starts=40, batch_size=8, buffer_size=2000, seed=0,
                 policy_kwargs=dict(layout=venv.get_attr("layout")[0], net_arch=[16]))
    model.learn(120)
    assert model._n_updates > 0
    model.save(tmp_path / "m.zip")
    loaded = algo.load(tmp_path / "m.zip")
    assert type(loaded) is algo and type(loaded.policy) is policy
    rows = venv.reset()
    np.testing.assert_array_equal(loaded.predict(rows, deterministic=True)[0], model.predict(rows, deterministic=True)[0])
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[key]), key
    assert isinstance(loaded.replay_buffer, WorldReplayBuffer)


# --- learning --------------------------------------------------------------------------------------
TOY = ObsLayout(n_max=3, n_beams=2)
"""Layout of the toy env (node_dim 10)."""


class OneStepTargets(ParallelEnv):
    """Two robots, one-step episodes: robot i sees its target g_i in its goal slice (and robot j's
    in its row); the team reward is ``-mean_i ||a_i - g_i||^2``. The optimal greedy action is g_i."""

    metadata = {"name": "one_step_targets", "is_parallelizable": True}

    def __init__(self) -> None:
        self.layout, self.render_mode = TOY, None
        self.possible_agents = ["robot_0", "robot_1"]
        self.agents: list[str] = []
        self.rng = np.random.default_rng()

    def observation_space(self, agent: str) -> spaces.Box:
        return obs_space(TOY)

    def action_space(self, agent: str) -> spaces.Box:
        return ACT

    def _rows(self) -> dict[str, np.ndarray]:
        own = np.zeros((2, TOY.node_dim))
        own[:, TOY.goal_slice.start:TOY.goal_slice.start + 2] = self.goals
        return dict(zip(self.possible_agents, world_rows(TOY, own)))

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self.goals = self.rng.uniform(-0.8, 0.8, (2, 2))
        return self._rows(), {agent: {} for agent in self.agents}

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        a = np.array([actions[agent] for agent in self.possible_agents])  # [2, 2]
        r = team_reward(a[None], self.goals[None])[0]
        obs = self._rows()
        self.agents = []
        ids = self.possible_agents
        return obs, dict.fromkeys(ids, r), dict.fromkeys(ids, True), dict.fromkeys(ids, False), {i: {} for i in ids}


def team_reward(actions: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """``[W]`` from ``[W, 2, 2]`` actions and targets."""
    return -np.mean(np.sum((np.clip(actions, -1, 1) - goals) ** 2, axis=-1), axis=-1)


def greedy_return(model: MATD3 | MASAC, n_worlds: int = 200) -> float:
    env = OneStepTargets()
    env.reset(seed=123)
    obs, goals = [], []
    for _ in range(n_worlds):
        obs.append(np.stack(list(env.reset()[0].values())))
        goals.append(env.goals)
    actions = model.predict(np.concatenate(obs), deterministic=True)[0].reshape(n_worlds, 2, 2)
    return float(team_reward(actions, np.array(goals)).mean())


@pytest.mark.parametrize("algo, policy", ALGOS, ids=[a.__name__ for a, _ in ALGOS])
def test_short_learn_reaches_the_targets(algo, policy):
    venv = make_vec_env(OneStepTargets, 8, seed=0)
    extra = {} if algo is MASAC else {"action_noise": NormalActionNoise(np.zeros(2), np.full(2, 0.3))}
    model = algo(policy, venv, learning_rate=3e-3, learning_starts=800, batch_size=32, buffer_size=20000,
                 train_freq=1, gradient_steps=1, seed=0, policy_kwargs=dict(layout=TOY, net_arch=[64, 64]), **extra)
    before = greedy_return(model)
    model.learn(9000)
    after = greedy_return(model)
    assert before < -0.2, before
    assert after > -0.05, (before, after)
