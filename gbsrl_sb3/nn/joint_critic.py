"""Centralised joint-action critics ``Q_i(x, a_1 .. a_N)`` of MADDPG, MATD3 and MASAC.

In MADDPG (Lowe et al. 2017, "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive
Environments", eq. 5-6) the critic of agent i reads the global state ``x`` and the actions of
*all* agents. Here one critic is shared by all robots (parameter sharing) and reads one robot's
row ego-first, so slot 0 tells it whose value it is:

- ``x``: the global part of the ego's row, the nodes ``h_j`` (LiDAR, own state, relative goal)
  of every present slot and the presence mask; padding slots are zeroed, exactly as in
  :class:`gbsrl_sb3.nn.critic.MlpCritic`;
- the joint action in the ego's slot order: slot 0 is the ego's own action, slot j the action
  of the robot in slot j of the ego's row (:func:`ego_joint_actions`), zeros for padding.

.. math::
    Q_{k}(x_i, \\mathbf{a}_i) = \\mathrm{MLP}_k\\big(
        [\\,m_j \\mathbf{h}_j \\Vert m_j \\Vert m_j \\mathbf{a}_{o_i(j)}\\,]_{j=1}^{N_{max}}\\big),
    \\quad m_j = \\text{present}_j, \\quad k = 1 .. n_{critics}

with ``o_i(j)`` the robot in slot j of ego i. ``n_critics = 2`` gives the twin critics of MATD3
(Ackermann et al. 2019, "Reducing Overestimation Bias in Multi-Agent Domains Using Double
Centralized Critics") and MASAC.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.critic import node_keep


def ego_joint_actions(actions: th.Tensor, order: th.Tensor, n_max: int) -> th.Tensor:
    """The joint action of every robot of a world, seen from each ego in its slot order.

    ``out[b, i, j] = actions[b, order[i, j]]`` for the ``N`` present slots, zeros for the padding
    slots ``N .. n_max - 1``.

    :param actions: ``[B, N, A]`` the actions of the N robots of B worlds, in robot order
    :param order: ``[N, N]`` long, ``order[i, j]`` = robot in slot j of ego i's row
    :param n_max: number of slots of a row
    :return: ``[B, N, n_max, A]``
    """
    b, n, a = actions.shape
    joint = actions[:, order]  # [B, N, N, A]   slot j of ego i = robot order[i, j]
    if n == n_max:
        return joint
    pad = joint.new_zeros(b, n, n_max - n, a)  # [B, N, n_max - N, A]
    return th.cat([joint, pad], dim=2)  # [B, N, n_max, A]


class JointCritic(BaseModel):
    """Twin (or single) centralised critics over the global part of a row and the joint action.

    Shapes:
        - **input:** rows ``[B, layout.size]``, joint actions ``[B, n_max, A]`` in the row's slot order
        - **output:** a tuple of ``n_critics`` tensors ``[B, 1]``

    :param observation_space: a flat Box of ObsLayout rows
    :param action_space: one robot's action space (a Box)
    :param net_arch: hidden layer sizes of each Q network
    :param layout: the observation layout
    :param activation_fn: activation class of the hidden layers
    :param n_critics: number of Q networks (1 for MADDPG, 2 for MATD3 / MASAC)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        layout: ObsLayout,
        activation_fn: type[nn.Module] = nn.ReLU,
        n_critics: int = 2,
    ) -> None:
        super().__init__(observation_space, action_space, features_extractor=None)
        if n_critics < 1:
            raise ValueError(f"JointCritic: n_critics must be >= 1, got {n_critics}")
        self.layout, self.net_arch, self.activation_fn, self.n_critics = layout, list(net_arch), activation_fn, n_critics
        self.action_dim = get_action_dim(action_space)
        self.in_dim = layout.n_max * (layout.node_dim + 1 + self.action_dim)
        self.q_networks = nn.ModuleList(
            nn.Sequential(*create_mlp(self.in_dim, 1, self.net_arch, activation_fn)) for _ in range(n_critics)
        )

    def critic_input(self, obs: th.Tensor, joint_actions: th.Tensor) -> th.Tensor:
        """The input vector of every Q network: present nodes, presence mask, joint action.

        :param obs: ``[B, layout.size]`` rows
        :param joint_actions: ``[B, n_max, A]`` in the row's slot order
        :return: ``[B, n_max * (node_dim + 1 + A)]``
        """
        parts = self.layout.split(obs)
        keep = node_keep(parts.present).unsqueeze(-1)  # [B, n_max, 1]   padding 0, the ego always 1
        x = th.cat([parts.nodes * keep, keep, joint_actions * keep], dim=-1)  # [B, n_max, F + 1 + A]
        return x.flatten(1)  # [B, n_max (F + 1 + A)]

    def forward(self, obs: th.Tensor, joint_actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """
        :param obs: ``[B, layout.size]`` rows
        :param joint_actions: ``[B, n_max, A]`` in the row's slot order (slot 0 = the ego's action)
        :return: ``n_critics`` tensors ``[B, 1]``
        """
        x = self.critic_input(obs, joint_actions)
        return tuple(q(x) for q in self.q_networks)

    def q1_forward(self, obs: th.Tensor, joint_actions: th.Tensor) -> th.Tensor:
        """The first Q network only (the actor loss of MADDPG / MATD3).

        :param obs: ``[B, layout.size]``
        :param joint_actions: ``[B, n_max, A]``
        :return: ``[B, 1]``
        """
        return self.q_networks[0](self.critic_input(obs, joint_actions))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        del data["normalize_images"]  # rows, not images
        data.update(net_arch=self.net_arch, layout=self.layout, activation_fn=self.activation_fn, n_critics=self.n_critics)
        return data

    def extra_repr(self) -> str:
        return f"n_max={self.layout.n_max}, in_dim={self.in_dim}, net_arch={self.net_arch}, n_critics={self.n_critics}"
