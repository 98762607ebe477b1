"""World-level replay for multi-robot off-policy learning (MADDPG, MATD3, MASAC).

SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` already stores every step of the
vector env as one slot ``[n_envs, ...]``; with the shared-parameter vector env (row ``k * N + i``
is robot i of world k, :func:`gbsrl_sb3.vec_env.make_vec_env`) that slot holds all robots of all
worlds at the same step. :class:`WorldReplayBuffer` keeps SB3's storage and samples a *world*
transition (a step index and a world index) instead of one row: the N robots' observations,
actions, rewards and next observations at the same step, which a joint-action critic
``Q_i(x, a_1 .. a_N)`` needs (MADDPG's replay buffer ``D`` of tuples ``(x, x', a_1 .. a_N,
r_1 .. r_N)``, Lowe et al. 2017, "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive
Environments", Algorithm 1).

Sizes:
    ``buffer_size`` counts agent-steps (rows), as in SB3: the buffer keeps the last
    ``buffer_size // n_envs`` vector steps, i.e. ``(buffer_size // n_envs) * n_worlds`` world
    transitions. ``sample(batch_size)`` returns ``batch_size`` *world* transitions, that is
    ``batch_size * N`` ego rows.

Episode ends:
    ``dones`` are SB3's: 1 at termination, 0 at a timeout when ``handle_timeout_termination``
    (``info["TimeLimit.truncated"]``); the next observation at an episode end is the terminal
    observation SB3 passes to :meth:`add`. All robots of a world end together.

Arrived robots:
    An env may report ``info["arrived"]`` per row (``envs.coop_nav``: the robot reached its
    goal and stands still, its actions ignored until the world's episode ends). The buffer keeps,
    per row, whether the action of the step was ignored (the robot had arrived *before* the
    step, from the previous step's info) and whether the action of the next step will be (the
    robot has arrived *after* the step). Rows without the key count as never arrived.

Slot order:
    The row of ego i lists the robots in the order ``o_i = [i] + [j for j in range(N) if j != i]``
    (``envs.coop_nav``, :func:`ego_slot_order`). The first :meth:`add` checks it on the data: the
    node in slot j of ego i's row is robot ``o_i(j)``'s own node (slot 0 of its row).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from gbsrl_sb3.algos.active import can_act_next
from gbsrl_sb3.infos import info_flags
from gbsrl_sb3.layout import ObsLayout


class WorldReplaySamples(NamedTuple):
    """A batch of B world transitions of N robots each (robot order, not slot order)."""

    observations: th.Tensor
    """``[B, N, D]`` the robots' rows at step t."""
    actions: th.Tensor
    """``[B, N, A]`` their (scaled) actions at step t."""
    next_observations: th.Tensor
    """``[B, N, D]`` their rows at step t + 1 (the terminal rows at an episode end)."""
    dones: th.Tensor
    """``[B, N]`` 1 where the episode terminated at t + 1 (0 at a timeout)."""
    rewards: th.Tensor
    """``[B, N]`` the robots' rewards."""
    active: th.Tensor
    """``[B, N]`` 1 where the robot's action at t acted (it had not arrived before step t)."""
    next_active: th.Tensor
    """``[B, N]`` 1 where the robot's action at t + 1 will act (it had not arrived by t + 1)."""


def ego_slot_order(n_agents: int) -> np.ndarray:
    """The slot order of every ego of an N-robot world: ``o[i] = [i] + [j != i]`` (``envs.coop_nav``).

    :param n_agents: robots per world N
    :return: ``[N, N]`` int64, ``o[i, j]`` = robot in slot j of ego i's row
    """
    return np.array([[i] + [j for j in range(n_agents) if j != i] for i in range(n_agents)], dtype=np.int64)


def check_slot_order(rows: np.ndarray, layout: ObsLayout, order: np.ndarray) -> None:
    """Check that the rows of one world follow ``order``: slot j of ego i holds robot ``order[i, j]``
    (its node equals that robot's own node) and exactly the N first slots are present.

    :param rows: ``[N, D]`` the rows of the N robots of one world, in robot order
    :param layout: the observation layout
    :param order: ``[N, N]`` the expected slot order
    :raise ValueError: when the rows do not follow it
    """
    n = len(order)
    parts = layout.split(rows)
    present = np.asarray(parts.present)  # [N, n_max]
    if not (np.all(present[:, :n] == 1) and np.all(present[:, n:] == 0)):
        raise ValueError(f"WorldReplayBuffer: the rows of a world of {n} robots must have exactly slots 0..{n - 1} "
                         f"present, got presence masks {present.tolist()}")
    nodes = np.asarray(parts.nodes)[:, :n]  # [N, N, F]
    own = nodes[:, 0]  # [N, F]   every robot's own node
    if not np.array_equal(nodes, own[order]):
        raise ValueError("WorldReplayBuffer: the rows do not follow the ego-first slot order "
                         "o[i] = [i] + [j for j in range(N) if j != i]: the node in slot j of robot i's row "
                         "must be robot o[i][j]'s own node")


class WorldReplayBuffer(ReplayBuffer):
    """SB3 replay buffer whose samples are world transitions (see the module docstring).

    :param buffer_size: capacity in agent-steps (rows), as SB3 counts it
    :param observation_space: one robot's observation space (flat ObsLayout rows)
    :param action_space: one robot's action space
    :param device: torch device of the samples
    :param n_envs: rows of the vector env, ``n_worlds * N``
    :param optimize_memory_usage: must be False
    :param handle_timeout_termination: bootstrap through timeouts (``info["TimeLimit.truncated"]``)
    :param layout: the observation layout; needed to find N and to check the slot order
    :param n_agents: robots per world N; None = the number of present slots of the first row added
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        layout: ObsLayout | None = None,
        n_agents: int | None = None,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("WorldReplayBuffer: optimize_memory_usage=True is not supported")
        if layout is None and n_agents is None:
            raise ValueError("WorldReplayBuffer: pass the observation layout (or n_agents)")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, False, handle_timeout_termination)
        self.layout = layout
        self.n_agents: int | None = None
        self.order: np.ndarray | None = None  # [N, N]
        if n_agents is not None:
            self._set_n_agents(int(n_agents))
        self.active = np.ones((self.buffer_size, self.n_envs), dtype=np.float32)
        self.next_active = np.ones((self.buffer_size, self.n_envs), dtype=np.float32)
        self._arrived = np.zeros(self.n_envs, dtype=bool)  # [rows] arrived before the coming step
        self._checked = False

    # --- sizes and order -------------------------------------------------------------
    @property
    def n_worlds(self) -> int:
        """Worlds of the vector env (0 until N is known)."""
        return self.n_envs // self.n_agents if self.n_agents else 0

    def _set_n_agents(self, n: int) -> None:
        if n < 1 or self.n_envs % n:
            raise ValueError(f"WorldReplayBuffer: {self.n_envs} rows do not split into worlds of {n} robots")
        if self.layout is not None and n > self.layout.n_max:
            raise ValueError(f"WorldReplayBuffer: {n} robots per world, but the layout has {self.layout.n_max} slots")
        self.n_agents, self.order = n, ego_slot_order(n)

    def slot_order(self, device: th.device | str | None = None) -> th.Tensor:
        """The slot order of the egos, for :func:`gbsrl_sb3.nn.joint_critic.ego_joint_actions`.

        :param device: torch device (default: the buffer's)
        :return: ``[N, N]`` long
        """
        if self.order is None:
            raise RuntimeError("WorldReplayBuffer: N is known only after the first add()")
        return th.as_tensor(self.order, device=self.device if device is None else device)

    def episode_start(self) -> None:
        """Forget the arrivals: every world starts a new episode (the env was reset)."""
        self._arrived[:] = False

    # --- storing -----------------------------------------------------------------------
    def _first_add(self, obs: np.ndarray) -> None:
        """Find N from the first row (unless given) and check the slot order on every world."""
        if self.n_agents is None:
            present = self.layout.split(np.asarray(obs[:1])).present  # [1, n_max]
            self._set_n_agents(round(float(present[0].sum())))
        if self.layout is not None:
            n = self.n_agents
            for k in range(self.n_worlds):
                check_slot_order(np.asarray(obs[k * n:(k + 1) * n]), self.layout, self.order)
        self._checked = True

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one step of every row (SB3's ``add``) and the rows' arrival flags.

        :param obs: ``[n_envs, D]`` rows at step t
        :param next_obs: ``[n_envs, D]`` rows at t + 1, the terminal rows where ``done``
        :param action: ``[n_envs, A]`` scaled actions
        :param reward: ``[n_envs]``
        :param done: ``[n_envs]`` episode ended (terminated or truncated)
        :param infos: per row, ``TimeLimit.truncated`` and ``arrived`` are read
        """
        if not self._checked:
            self._first_add(obs)
        pos = self.pos
        arrived = info_flags(infos, "arrived")  # [n_envs] after step t
        self.active[pos] = ~self._arrived  # the action of step t acted
        self.next_active[pos] = ~arrived  # the action of step t + 1 will act
        super().add(obs, next_obs, action, reward, done, infos)
        self._arrived = ~can_act_next(arrived, done, info_flags(infos, "absent"))  # a finished world starts afresh

    # --- sampling ----------------------------------------------------------------------
    def sample(self, batch_size: int, env: VecNormalize | None = None) -> WorldReplaySamples:
        """``batch_size`` world transitions, drawn uniformly over the stored steps and worlds.

        :param batch_size: number of world transitions (``batch_size * N`` ego rows)
        :param env: a VecNormalize to normalise observations and rewards with
        :return: the batch, shapes in :class:`WorldReplaySamples`
        """
        return super().sample(batch_size, env)  # draws the step indices, then _get_samples

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> WorldReplaySamples:
        if self.n_agents is None:
            raise RuntimeError("WorldReplayBuffer: sample() before any add()")
        n = self.n_agents
        worlds = np.random.randint(0, self.n_worlds, size=len(batch_inds))  # [B]
        t = batch_inds[:, None]  # [B, 1]
        rows = worlds[:, None] * n + np.arange(n)  # [B, N]   rows of the world, robot order
        b, d = len(batch_inds), self.obs_shape[0]

        def norm_obs(x: np.ndarray) -> np.ndarray:  # [B, N, D]
            return self._normalize_obs(x.reshape(b * n, d), env).reshape(b, n, d)

        dones = self.dones[t, rows] * (1 - self.timeouts[t, rows])  # [B, N]   timeouts bootstrap
        data = (
            norm_obs(self.observations[t, rows]),  # [B, N, D]
            self.actions[t, rows],  # [B, N, A]
            norm_obs(self.next_observations[t, rows]),  # [B, N, D]
            dones,
            self._normalize_reward(self.rewards[t, rows], env),  # [B, N]
            self.active[t, rows],  # [B, N]
            self.next_active[t, rows],  # [B, N]
        )
        return WorldReplaySamples(*map(self.to_torch, data))
