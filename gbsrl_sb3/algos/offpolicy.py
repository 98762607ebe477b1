"""What MADDPG, MATD3 and MASAC share on the shared-parameter vector env: world replay, the ego
batch, the centralised joint-action critic, arrived robots; and their losses in one notation.

The algorithms are :class:`~gbsrl_sb3.algos.matd3.MATD3`, :class:`~gbsrl_sb3.algos.matd3.MADDPG`
and :class:`~gbsrl_sb3.algos.masac.MASAC`; their policies :class:`~gbsrl_sb3.algos.matd3.MATD3Policy`
and :class:`~gbsrl_sb3.algos.masac.MASACPolicy`. This module holds their common parts:
:class:`WorldOffPolicy` (of the algorithms) and :class:`JointCriticPolicy` (of the policies).

Every robot is one SB3 row; one actor and one critic are shared by all robots (parameter
sharing), the row's slot 0 tells them whose turn it is. A gradient step draws ``batch_size``
world transitions from :class:`~gbsrl_sb3.algos.replay.WorldReplayBuffer` and evaluates every
robot of each as the ego: ``batch_size * N`` ego rows. With ``o_i`` robot i's row, ``x_i`` its
global part, ``a`` the buffer's joint action and ``a_{-i}`` the others' actions in ego i's slot
order (:func:`~gbsrl_sb3.nn.joint_critic.ego_joint_actions`):

.. math::
    y_i &= r_i + \\gamma (1 - d) \\min_k Q'_k(x'_i, a'_1 .. a'_N), \\qquad
        a'_j = \\operatorname{clip}(\\mu'(o'_j) + \\operatorname{clip}(\\epsilon, -c, c), -1, 1)
        && \\text{(1) MATD3 target}\\\\
    L_Q &= \\textstyle\\sum_k \\operatorname{mean}_i (Q_k(x_i, a) - y_i)^2
        && \\text{(2) critic loss}\\\\
    L_\\mu &= -\\operatorname{mean}_i Q_1(x_i, \\mu(o_i), a_{-i})
        && \\text{(3) actor loss, MADDPG eq. (6)}\\\\
    y_i &= r_i + \\gamma (1 - d) \\big(\\min_k Q'_k(x'_i, a'_1 .. a'_N) - \\alpha \\log \\pi(a'_i | o'_i)\\big),
        \\quad a'_j \\sim \\pi(\\cdot | o'_j)
        && \\text{(4) MASAC target}\\\\
    L_\\pi &= \\operatorname{mean}_i \\big(\\alpha \\log \\pi(\\tilde a_i | o_i) - \\min_k Q_k(x_i, \\tilde a_i, a_{-i})\\big),
        \\quad \\tilde a_i \\sim \\pi(\\cdot | o_i)
        && \\text{(5) MASAC actor loss}

MATD3 is (1)-(3); MADDPG is (1)-(3) with one critic, no target noise and an actor update every
step, as SB3's DDPG relates to TD3; MASAC is (2), (4) and (5).

Arrived robots (``info["arrived"]``, their actions are ignored by the env until the world's
episode ends): a robot stays in every critic input (its node, its rewards), but its action is
replaced by zeros wherever it was ignored (buffer actions at t, target actions at t + 1), and
it is left out of the means over egos of the actor and entropy losses (3), (5), whose gradients
would only fit an action without effect; in (4) its entropy bonus at t + 1 is zero. The critic
loss (2) keeps every robot. The flags come from the env's infos, stored by the buffer; an env
without ``arrived`` has every robot active.

Batch semantics: ``batch_size`` counts world transitions; ``buffer_size``, ``learning_starts``
and timesteps count agent-steps (rows) as everywhere in SB3; ``train_freq`` counts vector-env
steps (``n_worlds * N`` agent-steps each).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import MaybeCallback
from torch import nn

from gbsrl_sb3.algos.replay import WorldReplayBuffer, WorldReplaySamples
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.extractors import resolve_layout
from gbsrl_sb3.nn.joint_critic import JointCritic, ego_joint_actions

DEFAULT_NET_ARCH: dict[str, list[int]] = {"pi": [64], "qf": [64, 64]}
"""MADDPG's networks: two hidden ReLU layers of 64 for the actor (the MLP actor's own layer of
``2 * d_model = 64``, then ``pi``) and for the critic (``qf``)."""


# --- what the policies share ------------------------------------------------------------
def _actor_extractor_kwargs(layout: ObsLayout, actor: str, d_model: int, n_heads: int, local_layers: int,
                            activation_fn: type[nn.Module]) -> dict[str, Any]:
    """Keyword arguments of the decentralised actor's :class:`~gbsrl_sb3.nn.extractors.GraphActorExtractor`."""
    return dict(layout=layout, actor=actor, d_model=d_model, n_heads=n_heads,
                local_layers=local_layers, activation_fn=activation_fn)


class JointCriticPolicy:
    """What the MATD3 and MASAC policies share: the actor's extractor settings, the joint critic."""

    layout: ObsLayout
    observation_space: spaces.Space
    action_space: spaces.Box
    activation_fn: type[nn.Module]
    critic_kwargs: dict[str, Any]
    device: th.device

    def _graph_init(self, observation_space: spaces.Space, layout: ObsLayout | None, n_beams: int | None, actor: str,
                    d_model: int, n_heads: int, local_layers: int, activation_fn: type[nn.Module],
                    share_features_extractor: bool) -> dict[str, Any]:
        if share_features_extractor:
            raise ValueError(f"{type(self).__name__}: share_features_extractor must be False "
                             "(the critic reads the global part of the row, the actor the R_c neighbourhood)")
        self.layout = resolve_layout(observation_space, layout, n_beams)
        if self.layout.nearest:
            raise ValueError(f"{type(self).__name__}: the joint critic reads every robot of the world in robot order, "
                             "and nearest rows (max_neighbours) hold the K nearest; train it on full rows "
                             "(max_neighbours: null), or use MAPPO")
        self.actor_kind, self.d_model, self.n_heads, self.local_layers = actor, d_model, n_heads, local_layers
        return _actor_extractor_kwargs(self.layout, actor, d_model, n_heads, local_layers, activation_fn)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> JointCritic:
        """The centralised joint-action critic (it has no features extractor of its own).

        :param features_extractor: must be None
        :return: the critic
        """
        if features_extractor is not None:
            raise ValueError("the joint critic shares no features extractor")
        kw = self.critic_kwargs
        return JointCritic(self.observation_space, self.action_space, kw["net_arch"], self.layout, self.activation_fn,
                           kw["n_critics"]).to(self.device)

    def _graph_parameters(self, data: dict[str, Any]) -> dict[str, Any]:
        del data["features_extractor_class"], data["features_extractor_kwargs"]
        data.update(layout=self.layout, actor=self.actor_kind, d_model=self.d_model, n_heads=self.n_heads,
                    local_layers=self.local_layers)
        return data


# --- the ego batch ---------------------------------------------------------------------------
class EgoBatch(NamedTuple):
    """B world transitions flattened to ``B * N`` ego rows (row ``b * N + i`` = robot i of world b)."""

    obs: th.Tensor
    """``[B N, D]`` the egos' rows at t."""
    next_obs: th.Tensor
    """``[B N, D]`` their rows at t + 1."""
    joint: th.Tensor
    """``[B N, n_max, A]`` the buffer's joint action in each ego's slot order, ignored actions zeroed."""
    rewards: th.Tensor
    """``[B N, 1]``"""
    dones: th.Tensor
    """``[B N, 1]`` terminations (not timeouts)."""
    active: th.Tensor
    """``[B N, 1]`` the ego's action at t acted."""
    next_active: th.Tensor
    """``[B N, 1]`` the ego's action at t + 1 will act."""


def masked_mean(x: th.Tensor, weight: th.Tensor) -> th.Tensor:
    """Mean of ``x`` over the entries with weight 1 (0 when there is none).

    :param x: ``[M, 1]``
    :param weight: ``[M, 1]`` 0/1
    :return: scalar
    """
    return (x * weight).sum() / weight.sum().clamp(min=1.0)


class WorldOffPolicy:
    """What the three algorithms share: world replay, the ego batch, the joint action, arrivals."""

    replay_buffer: WorldReplayBuffer | None
    replay_buffer_class: type[ReplayBuffer] | None
    replay_buffer_kwargs: dict[str, Any]
    policy_kwargs: dict[str, Any]
    observation_space: spaces.Space
    policy: BasePolicy
    device: th.device
    _last_obs: Any
    _vec_normalize_env: Any

    def _setup_world_replay(self) -> None:
        """Make the replay buffer a :class:`WorldReplayBuffer` that knows the observation layout."""
        if self.replay_buffer_class is None:
            self.replay_buffer_class = WorldReplayBuffer
        if not issubclass(self.replay_buffer_class, WorldReplayBuffer):
            raise TypeError(f"{type(self).__name__} needs a WorldReplayBuffer (world transitions for the joint critic), "
                            f"got replay_buffer_class={self.replay_buffer_class.__name__}")
        if "layout" not in self.replay_buffer_kwargs:
            kw = self.policy_kwargs
            layout = resolve_layout(self.observation_space, kw.get("layout"), kw.get("n_beams"))
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "layout": layout}

    def _setup_learn(self, total_timesteps: int, callback: MaybeCallback = None, reset_num_timesteps: bool = True,
                     tb_log_name: str = "run", progress_bar: bool = False) -> Any:
        fresh = reset_num_timesteps or self._last_obs is None  # SB3 resets the env then
        out = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)  # type: ignore[misc]
        if fresh and self.replay_buffer is not None:
            self.replay_buffer.episode_start()
        return out

    def _joint(self, actions: th.Tensor, active: th.Tensor, shape: tuple[int, int]) -> th.Tensor:
        """The joint action of each ego's world in its slot order, ignored actions zeroed.

        :param actions: ``[B N, A]`` or ``[B, N, A]`` every robot's action
        :param active: ``[B N, 1]`` or ``[B, N]`` 1 where the action acts
        :param shape: ``(B, N)``
        :return: ``[B N, n_max, A]``
        """
        b, n = shape
        acts = actions.reshape(b, n, -1) * active.reshape(b, n, 1)  # [B, N, A]
        order = self.replay_buffer.slot_order(acts.device)  # [N, N]
        return ego_joint_actions(acts, order, self.policy.layout.n_max).flatten(0, 1)  # [B N, n_max, A]

    def _ego_batch(self, batch_size: int) -> EgoBatch:
        """Sample ``batch_size`` world transitions and flatten them to ego rows.

        :param batch_size: world transitions
        :return: ``batch_size * N`` ego rows
        """
        data: WorldReplaySamples = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
        b, n, d = data.observations.shape

        def col(x: th.Tensor) -> th.Tensor:  # [B, N] -> [B N, 1]
            return x.reshape(b * n, 1)

        return EgoBatch(
            obs=data.observations.reshape(b * n, d),
            next_obs=data.next_observations.reshape(b * n, d),
            joint=self._joint(data.actions, data.active, (b, n)),
            rewards=col(data.rewards), dones=col(data.dones), active=col(data.active), next_active=col(data.next_active),
        )

    @staticmethod
    def _with_own_action(joint: th.Tensor, own: th.Tensor) -> th.Tensor:
        """The joint action with slot 0 (the ego's) replaced: ``(own_i, a_{-i})``.

        :param joint: ``[M, n_max, A]``
        :param own: ``[M, A]``
        :return: ``[M, n_max, A]``
        """
        return th.cat([own.unsqueeze(1), joint[:, 1:]], dim=1)


def min_q(qs: tuple[th.Tensor, ...]) -> th.Tensor:
    """``min_k Q_k``: ``[M, 1]`` from ``n_critics`` tensors ``[M, 1]``."""
    return th.cat(qs, dim=1).min(dim=1, keepdim=True).values


__all__ = ["DEFAULT_NET_ARCH", "EgoBatch", "JointCriticPolicy", "WorldOffPolicy", "masked_mean", "min_q"]
