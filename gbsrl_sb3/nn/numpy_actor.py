"""The actor's action means in numpy: the rollout's forward without torch's per-op cost.

SB3's on-policy rollout calls the policy once per vector step on a few dozen rows (32 for 8 worlds
of 4 robots), without gradients. On so few rows the torch actor costs its ops' dispatch, not its
arithmetic: about a hundred small ops, 1.2-1.5 ms a call on one core, against 0.3 ms for the same
function in numpy (``benchmarks/policy_cost.py``). :class:`NumpyActor` is that function, for the
policies of :mod:`gbsrl_sb3.nn.policies`: the attention actor (eq. 9, 10, any ``local_layers``) or
its MLP ablation, then the policy's MLP head and ``action_net``, all from a float32 copy of the
weights, and SB3's diagonal Gaussian around them (:meth:`NumpyActor.gaussian`, torch's formulas).
:meth:`~gbsrl_sb3.nn.policies.GraphActorCriticPolicy.forward` uses it when called without gradients
(the rollouts), with torch's standard normal draws (the same random numbers as torch's Normal); the
training loss, ``predict``, the critic and the export keep the torch modules.

The means agree with the torch actor's to float32 rounding (a few 1e-9 on the zoo's models), not
bit for bit: the two libraries sum the products of a matrix product in different orders.
``tests/test_numpy_actor.py`` checks the agreement on random rows and weights.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from torch import nn

from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.actor import NEG, actor_keep

ACTIVATIONS: dict[type[nn.Module], Callable[[np.ndarray], np.ndarray]] = {
    nn.Tanh: np.tanh,
    nn.ReLU: lambda x: np.maximum(x, np.float32(0.0)),
}
"""The activations of the heads and hidden local layers that :class:`NumpyActor` computes; a policy
with another one keeps the torch forward."""

LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
"""The constant of the Gaussian's log-density, as torch's ``Normal.log_prob`` writes it."""
_NEG = np.float32(NEG)  # the finite -inf of the masks M (eq. 9), as the torch actor's


def _dense(linear: nn.Linear) -> tuple[np.ndarray, np.ndarray | None]:
    """``(W^T, b)`` of a Linear as float32 arrays (``b`` None without a bias)."""
    weight = linear.weight.detach().cpu().numpy().T.copy()
    bias = None if linear.bias is None else linear.bias.detach().cpu().numpy().copy()
    return weight, bias


def _affine(x: np.ndarray, dense: tuple[np.ndarray, np.ndarray | None]) -> np.ndarray:
    weight, bias = dense
    return x @ weight if bias is None else x @ weight + bias


def _layers(seq: nn.Sequential) -> list[tuple[tuple[np.ndarray, np.ndarray | None], Callable]] | None:
    """An ``nn.Sequential`` of (Linear, activation) pairs as ``[(dense, activation)]``, or None
    when it holds anything else."""
    linears, activations = list(seq)[::2], list(seq)[1::2]
    if len(linears) != len(activations) or any(type(m) is not nn.Linear for m in linears) \
            or any(type(m) not in ACTIVATIONS for m in activations):
        return None
    return [(_dense(lin), ACTIVATIONS[type(act)]) for lin, act in zip(linears, activations)]


@dataclass(frozen=True)
class NumpyActor:
    """The Gaussian means of a :class:`~gbsrl_sb3.nn.policies.GraphActorCriticPolicy`, in numpy.

    Built by :meth:`of` from the policy's weights at that moment (a copy: rebuild it after a
    weight update); :meth:`mean` maps observation rows to the action means
    ``action_net(policy_net(actor(rows)))``.

    :param layout: the policy's observation layout
    :param kind: ``"attention"`` or ``"mlp"``
    :param actor: the actor's weights (see :meth:`of`)
    :param head: the MLP head's ``[(dense, activation)]``
    :param out: ``action_net`` as ``(W^T, b)``
    :param std: ``[action_dim]`` the Gaussian's standard deviations, ``exp(log_std)``
    :param log_scale: ``[action_dim]`` their logarithms, as torch's ``Normal.log_prob`` takes them
    """

    layout: ObsLayout
    kind: str
    actor: dict[str, Any]
    head: list
    out: tuple[np.ndarray, np.ndarray | None]
    std: np.ndarray
    log_scale: np.ndarray

    @classmethod
    def of(cls, policy: Any) -> NumpyActor | None:
        """The numpy actor of ``policy``, or None when it has a part this module does not compute
        (an activation outside :data:`ACTIVATIONS`, weights that are not float32 on the CPU).

        :param policy: a :class:`~gbsrl_sb3.nn.policies.GraphActorCriticPolicy`
        :return: a :class:`NumpyActor` or None
        """
        net = policy.pi_features_extractor.net
        if policy.device.type != "cpu" or policy.action_net.weight.dtype != th.float32:
            return None
        head = _layers(policy.mlp_extractor.policy_net)
        if head is None:
            return None
        with th.no_grad():
            if policy.actor_kind == "attention":
                phi = _layers(net.phi)
                if phi is None:
                    return None
                h, d_k = net.n_heads, net.d_k
                w_v = net.w_v.weight.detach().cpu().numpy().reshape(h, d_k, 3)  # W^V_h
                actor = dict(phi=phi, loc=_dense(net.w_loc), n_heads=h,
                             u=net.query_weights().detach().cpu().numpy().T.copy(),  # [D, H F']: u = z_local W_u^T
                             v=w_v.transpose(0, 2, 1).copy())  # [H, 3, d_k]
            else:
                layers = _layers(net.net)
                if layers is None:
                    return None
                actor = dict(layers=layers)
            std = policy.log_std.exp()  # torch's exp and log, so the numbers are those of its Normal
            log_scale = std.log()
        return cls(policy.layout, policy.actor_kind, actor, head, _dense(policy.action_net),
                   std.cpu().numpy().copy(), log_scale.cpu().numpy().copy())

    def mean(self, obs: np.ndarray) -> np.ndarray:
        """The action means of ``[B, layout.size]`` float32 rows.

        :param obs: observation rows
        :return: ``[B, action_dim]`` float32
        """
        parts = self.layout.split(obs)
        x = self._attention(parts) if self.kind == "attention" else self._mlp(parts)
        for dense, act in self.head:
            x = act(_affine(x, dense))
        return _affine(x, self.out)

    def gaussian(self, mean: np.ndarray, noise: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Actions and their log-probabilities under SB3's diagonal Gaussian, with torch's formulas
        (``Normal.rsample``: ``mean + noise * std``; ``Normal.log_prob`` summed over the action).

        :param mean: ``[B, action_dim]`` from :meth:`mean`
        :param noise: ``[B, action_dim]`` standard normal draws, or None for the mean (deterministic)
        :return: actions ``[B, action_dim]`` and log-probabilities ``[B]``, float32
        """
        actions = mean if noise is None else mean + noise * self.std
        log_prob = -((actions - mean) ** 2) / (2 * self.std ** 2) - self.log_scale - LOG_SQRT_2PI
        return actions, log_prob.sum(axis=1)

    def _attention(self, parts: Any) -> np.ndarray:
        """:class:`~gbsrl_sb3.nn.actor.AttentionActor`: ``z_local,i || z_coord,i``, ``[B, 2 D]``."""
        present = parts.present
        b, n = present.shape
        if not present[:, -1].any():  # trailing padding slots of every row have no influence: drop them
            used = np.flatnonzero(present.any(axis=0))
            n = int(used[-1]) + 1 if len(used) else 1
        nodes, poses = parts.nodes[:, :n], parts.poses[:, :n]  # [B, N, F], [B, N, 3]
        keep = actor_keep(parts.comm[:, :n], present[:, :n])  # [B, N]   eq. (9): inside R_c and present, the ego
        a = self.actor
        hid = nodes
        for dense, act in a["phi"]:  # hidden local layers (local_layers > 1) see the masked nodes zeroed
            hid = act(_affine(nodes * keep[..., None] if hid is nodes else hid, dense))
        z_ego = _affine(hid[:, 0], a["loc"])  # [B, D]   z_local,i
        u = (z_ego @ a["u"]).reshape(b, a["n_heads"], -1)  # [B, H, F']
        scores = u @ hid.transpose(0, 2, 1)  # [B, H, N]   Q.K / sqrt(d_k) + const in j
        scores = np.where(keep[:, None] > 0, scores, -_NEG)  # + M_ij: -inf outside
        scores = np.exp(scores - scores.max(axis=-1, keepdims=True))
        attn = scores / scores.sum(axis=-1, keepdims=True)  # [B, H, N]   softmax over the slots
        e_bar = attn @ (poses * keep[..., None])  # [B, H, 3]   sum_j a_ij E_ij
        z_coord = (e_bar.transpose(1, 0, 2) @ a["v"]).transpose(1, 0, 2).reshape(b, -1)  # [B, D]   W^V_h on pool h
        return np.concatenate([z_ego, z_coord], axis=1)

    def _mlp(self, parts: Any) -> np.ndarray:
        """:class:`~gbsrl_sb3.nn.actor.MlpActor`: one Linear + activation over the masked slots."""
        keep = actor_keep(parts.comm, parts.present)[..., None]  # [B, N, 1]
        x = np.concatenate([parts.nodes * keep, parts.poses * keep, keep], axis=-1).reshape(len(keep), -1)
        for dense, act in self.actor["layers"]:
            x = act(_affine(x, dense))
        return x


__all__ = ["ACTIVATIONS", "NumpyActor"]
