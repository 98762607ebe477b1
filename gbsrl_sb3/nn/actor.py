"""Decentralised actors: the value-reconstructed attention actor (sec. IV-C) and its MLP ablation.

Both read one agent's observation blocks (:class:`gbsrl_sb3.layout.ObsParts`) and return a
feature vector for the Gaussian action head. Both are *decentralised*: they use the ego slot
and the slots inside its communication mask ``M_i`` (eq. 9) only. Every other slot (outside
``R_c`` or padding) has exactly zero influence on the output and on the gradients, whatever
finite values it holds: the MLP actor multiplies its nodes and poses by 0; the attention actor
multiplies the poses by 0 and *replaces* (``torch.where``, not an addition) the attention scores
of those slots by ``-inf``, so neither a node's value nor its gradient can leak (with hidden
local layers it zeroes the nodes too). (Non-finite values in masked slots are not supported,
``0 * inf`` is NaN; ObsLayout rows hold zeros there.)

CPU notes: every op costs a few microseconds and tensors of ``[B, N, d_model]`` cost memory
traffic, so the attention actor reassociates its products (only the ego's query is formed, no
per-slot keys or values, see :class:`AttentionActor`), uses float 0/1 masks and
``torch.where`` rather than boolean indexing, and runs the softmax and the pooling over the
slots with the batch innermost (:mod:`gbsrl_sb3.nn.batch_last`).

The paper's local input ``zeta_i`` (LiDAR + own state) omits the relative goal, which cannot
work for navigation: here ``zeta_j`` is the full node ``h_j`` of the layout (LiDAR, own state and
relative goal), see ``docs/deviations.md``.
"""

from __future__ import annotations

import math

import torch as th
from torch import nn
from torch.nn import functional as F

from gbsrl_sb3.nn.batch_last import aggregate, permute_contiguous
from gbsrl_sb3.nn.cache import DerivedWeights


def actor_keep(comm: th.Tensor, present: th.Tensor) -> th.Tensor:
    """The slots an actor may read, as a float 0/1 mask: inside the ego's communication range
    (eq. 9) and present. The ego (slot 0) is always kept, whatever the row says.

    :param comm: ``[B, N]`` 0/1 communication mask M_i of eq. (9) (a torch tensor or a numpy array)
    :param present: ``[B, N]`` 0/1 presence mask
    :return: ``[B, N]`` float, 1 = readable (a new array: the inputs are not changed)
    """
    keep = comm * present  # [B, N]
    keep[:, 0] = 1.0  # the ego is always connected, M_ii = 0
    return keep


NEG = 1e30
"""Size of the ``-inf`` of the masks M (eq. 9), kept finite: ``exp(-NEG)`` is exactly 0 in
float32 and float64, and a fully masked row cannot turn into NaN."""


class AttentionActor(nn.Module):
    """Value-reconstructed attention actor of sec. IV-C (eq. 9, 10).

    Every slot's node is embedded by the same local layer, queries and keys come from the
    embeddings, values from the relative poses ``E_ij`` (not from the embeddings: ``E_ii = 0``):

    .. math::
        z_{local,j} &= W^{loc} \\phi(\\zeta_j) + b^{loc} \\\\
        Q_i &= W^Q z_{local,i}, \\quad K_j = W^K z_{local,j}, \\quad V_{ij} = W^V E_{ij} \\\\
        z_{coord,i} &= \\big\\Vert_{h=1}^{H} \\operatorname{softmax}_j\\Big(
            \\frac{Q^h_i \\cdot K^h_j}{\\sqrt{d_k}} + M_{ij}\\Big) V^h_{ij} \\\\
        \\text{out}_i &= z_{local,i} \\,\\Vert\\, z_{coord,i}

    with ``M_ij = 0`` for ``j`` inside ``R_c`` (and ``j = i``), ``-inf`` otherwise (eq. 9), and
    ``phi`` the identity by default: ``z_local = Linear(zeta)`` exactly as in the paper (the MLP
    head after the actor supplies the nonlinearity); ``local_layers = k > 1`` puts ``k - 1``
    Linear + activation layers in ``phi``. ``W^V`` has no bias, so ``V_ii = 0`` as in the paper
    and an agent with no neighbour gets ``z_coord = 0``. ``H`` heads of width
    ``d_k = d_model / H`` are concatenated (no output projection): the output is ``2 * d_model``.

    Only the ego's query is needed, so the products are reassociated (same values, far fewer
    FLOPs and no per-slot ``[B, N, d_model]`` tensors):

    .. math::
        \\frac{Q^h_i \\cdot K^h_j}{\\sqrt{d_k}} = u^h_i \\cdot \\phi(\\zeta_j) + c^h_i, \\quad
        u^h_i = \\frac{W^{loc\\top} W^{K\\top}_h W^Q_h z_{local,i}}{\\sqrt{d_k}}, \\qquad
        \\sum_j a^h_{ij} W^V_h E_{ij} = W^V_h \\sum_j a^h_{ij} E_{ij}

    where ``c^h_i`` does not depend on ``j`` and cancels in the softmax.

    Shapes:
        - **input:** nodes ``[B, N, F]``, poses ``[B, N, 3]``, comm ``[B, N]``, present ``[B, N]``
        - **output:** ``[B, 2 * d_model]``

    :param node_dim: size F of a node ``zeta_j`` (44 for 36 beams)
    :param d_model: width of ``z_local`` and of ``z_coord``
    :param n_heads: attention heads H; must divide ``d_model``
    :param local_layers: Linear layers of the local embedding; 1 (default) = the paper's
        ``z_local = Linear(zeta)``, k > 1 = (Linear + activation) x (k - 1), then Linear
    :param activation_fn: activation class of the hidden local layers (``local_layers > 1``)
    """

    def __init__(
        self,
        node_dim: int,
        d_model: int = 64,
        n_heads: int = 4,
        local_layers: int = 1,
        activation_fn: type[nn.Module] = nn.Tanh,
    ) -> None:
        super().__init__()
        if d_model < 1 or n_heads < 1 or d_model % n_heads != 0:
            raise ValueError(f"AttentionActor: n_heads must divide d_model, got d_model={d_model}, n_heads={n_heads}")
        if local_layers < 1:
            raise ValueError(f"AttentionActor: local_layers must be >= 1, got {local_layers}")
        self.node_dim, self.d_model, self.n_heads, self.local_layers = node_dim, d_model, n_heads, local_layers
        self.d_k = d_model // n_heads
        hidden: list[nn.Module] = []
        for k in range(local_layers - 1):
            hidden += [nn.Linear(node_dim if k == 0 else d_model, d_model), activation_fn()]
        self.phi = nn.Sequential(*hidden)  # identity for local_layers = 1
        self.w_loc = nn.Linear(node_dim if local_layers == 1 else d_model, d_model)
        self.w_q = nn.Linear(d_model, d_model, bias=False)
        self.w_k = nn.Linear(d_model, d_model, bias=False)
        self.w_v = nn.Linear(3, d_model, bias=False)
        self._derived = DerivedWeights()

    @property
    def features_dim(self) -> int:
        """Size of ``z_local || z_coord``."""
        return 2 * self.d_model

    def local(self, zeta: th.Tensor) -> th.Tensor:
        """``z_local = W^loc phi(zeta) + b^loc``.

        :param zeta: ``[..., F]`` node features
        :return: ``[..., d_model]``
        """
        return self.w_loc(self.phi(zeta))

    def forward(self, nodes: th.Tensor, poses: th.Tensor, comm: th.Tensor, present: th.Tensor) -> th.Tensor:
        """
        :param nodes: ``[B, N, F]`` node features ``zeta_j``
        :param poses: ``[B, N, 3]`` relative poses ``E_ij`` in the ego frame
        :param comm: ``[B, N]`` communication mask M_i (eq. 9) as 0/1
        :param present: ``[B, N]`` presence mask as 0/1
        :return: ``[B, 2 * d_model]`` features ``z_local,i || z_coord,i`` of the ego
        """
        b = nodes.shape[0]
        h, d_k, d = self.n_heads, self.d_k, self.d_model
        keep = actor_keep(comm, present)  # [B, N]
        keep_t = keep.t().contiguous()  # [N, B]   batch innermost (gbsrl_sb3.nn.batch_last)
        e = (poses.permute(2, 1, 0) * keep_t).contiguous()  # [3, N, B]
        # the nodes outside M_i reach the scores only, which M replaces below; hidden local layers see them zeroed
        hid = self.phi(nodes * keep.unsqueeze(-1)) if self.local_layers > 1 else nodes  # [B, N, F']
        z_ego = self.w_loc(hid[:, 0])  # [B, D]   z_local,i
        u = F.linear(z_ego, self.query_weights()).view(b, h, -1)  # [B, H, F']
        scores = permute_contiguous(th.bmm(u, hid.transpose(1, 2)), 1, 2, 0)  # [H, N, B]   Q.K / sqrt(d_k) + const in j
        scores = th.where(keep_t > 0, scores, -NEG)  # [H, N, B]   + M_ij of eq. (9): -inf outside
        attn = th.softmax(scores, dim=1)  # [H, N, B]   the ego is always kept
        e_bar = aggregate(attn[:, None], e[None])[:, :, 0]  # [H, 3, B]   sum_j a_ij E_ij
        w_v = self.w_v.weight.view(h, d_k, 3).transpose(1, 2)  # [H, 3, d_k]   W^V_h^T
        z_coord = th.bmm(e_bar.transpose(1, 2), w_v).transpose(0, 1).reshape(b, d)  # [B, D]   W^V_h on pool h
        return th.cat([z_ego, z_coord], dim=-1)  # [B, 2 D]

    def query_weights(self) -> th.Tensor:
        """``[H F', D]``: u^h = W^loc^T W^K_h^T W^Q_h z_local,i / sqrt(d_k) is one matrix of the weights
        (kept between weight updates during rollouts, :class:`~gbsrl_sb3.nn.cache.DerivedWeights`)."""
        h, d_k, d = self.n_heads, self.d_k, self.d_model

        def compute() -> th.Tensor:
            w_kl = (self.w_k.weight @ self.w_loc.weight).view(h, d_k, -1)  # [H, d_k, F']   W^K_h W^loc
            w_u = th.bmm(w_kl.transpose(1, 2), self.w_q.weight.view(h, d_k, d))  # [H, F', D]
            return w_u.reshape(-1, d) / math.sqrt(d_k)

        return self._derived.get((self.w_k.weight, self.w_loc.weight, self.w_q.weight), compute)

    def extra_repr(self) -> str:
        return (
            f"node_dim={self.node_dim}, d_model={self.d_model}, n_heads={self.n_heads}, d_k={self.d_k}, "
            f"local_layers={self.local_layers}"
        )


class MlpActor(nn.Module):
    """MLP ablation of the attention actor ("without attention actor").

    One Linear + activation over the flattened, comm-masked slots: the nodes and poses of the
    ego and of the neighbours inside ``R_c`` (zeros elsewhere) and the mask itself, so the network
    can tell an absent neighbour from one at the origin. Decentralised like
    :class:`AttentionActor`, but not permutation invariant.

    .. math::
        \\text{out}_i = \\sigma\\big(W [\\,m_j \\zeta_j \\Vert m_j E_{ij} \\Vert m_j\\,]_{j=1}^{N} + b\\big),
        \\quad m_j = [\\,j = i \\text{ or } \\|p_i - p_j\\| \\le R_c\\,]

    Shapes:
        - **input:** nodes ``[B, N, F]``, poses ``[B, N, 3]``, comm ``[B, N]``, present ``[B, N]``
        - **output:** ``[B, 2 * d_model]`` (the size of the attention actor's output)

    :param node_dim: size F of a node
    :param n_max: number of slots N
    :param d_model: the output is ``2 * d_model`` wide, as for :class:`AttentionActor`
    :param activation_fn: activation class
    """

    def __init__(self, node_dim: int, n_max: int, d_model: int = 64, activation_fn: type[nn.Module] = nn.Tanh) -> None:
        super().__init__()
        self.node_dim, self.n_max, self.d_model = node_dim, n_max, d_model
        self.net = nn.Sequential(nn.Linear(n_max * (node_dim + 3 + 1), 2 * d_model), activation_fn())

    @property
    def features_dim(self) -> int:
        """Output size."""
        return 2 * self.d_model

    def forward(self, nodes: th.Tensor, poses: th.Tensor, comm: th.Tensor, present: th.Tensor) -> th.Tensor:
        """
        :param nodes: ``[B, N, F]``
        :param poses: ``[B, N, 3]``
        :param comm: ``[B, N]``
        :param present: ``[B, N]``
        :return: ``[B, 2 * d_model]``
        """
        keep = actor_keep(comm, present).unsqueeze(-1)  # [B, N, 1]
        x = th.cat([nodes * keep, poses * keep, keep], dim=-1)  # [B, N, F + 4]   zero outside M_i
        return self.net(x.flatten(1))  # [B, 2 D]

    def extra_repr(self) -> str:
        return f"node_dim={self.node_dim}, n_max={self.n_max}, out={2 * self.d_model}"
