"""Centralised critics: the dense multi-head GAT critic (sec. IV-D, eq. 11) and its MLP ablation.

Both read the *global* part of one agent's row (the nodes ``h_j`` of all present slots and the
``R_c`` topology) and return features of the ego for the value head. The value is read at the ego
node (slot 0). Padded slots never influence anything: their features are zeroed before use,
they are masked out of every softmax and their outputs are zeroed.

Two graphs (``critic_graph``): ``"full"`` (the default) attends over *every* present robot of
the world, with the ``R_c`` adjacency kept as an edge feature (a learned per-head bias on the
score of ``R_c`` edges), so the value depends on the whole world at that timestep, as a
centralised critic of CTDE (MAPPO) must; ``"comm"`` attends over ``R_c`` neighbours only, as
eq. (11) is printed (with ``L`` layers the value sees ``L`` hops and nothing beyond). See
``docs/design.md``, "The critic".

Note on eq. (11): as printed, ``pi_ij = v_att^T LeakyReLU([W h_i || W h_j])`` splits into
``f(h_i) + g(h_j)``, and the ``f(h_i)`` term cancels in the softmax over ``j``: every node would
rank its neighbours identically. We use the original GAT score (Velickovic et al. 2018, PyG's
``GATConv``), ``LeakyReLU(a^T [W h_i || W h_j])``, which keeps the dependence on ``i``.
That score is still *static* (Brody et al. 2022, "How Attentive are Graph Attention Networks?"):
LeakyReLU is monotonic, so every node ranks its neighbours in the same order. ``gat_version=2``
uses GATv2's dynamic score ``a^T LeakyReLU(W_dst h_i + W_src h_j)``.
"""

from __future__ import annotations

from typing import NamedTuple

import torch as th
from torch import nn
from torch.nn import functional as F

from gbsrl_sb3.nn.actor import NEG
from gbsrl_sb3.nn.batch_last import aggregate, permute_contiguous
from gbsrl_sb3.nn.cache import DerivedWeights


def node_keep(present: th.Tensor) -> th.Tensor:
    """Float 0/1 node mask of the critic: the present slots, the ego (slot 0) always included.

    :param present: ``[B, N]`` 0/1 presence mask
    :return: ``[B, N]`` float
    """
    keep = present.clone()  # [B, N]
    keep[:, 0] = 1.0
    return keep


class BatchLastGraph(NamedTuple):
    """The masks and edge features of a batch of graphs, batch innermost, built once for all
    the layers of a critic (:meth:`DenseGATLayer.forward_batch_last`)."""

    keep: th.Tensor | None
    """``[N, B]`` float 0/1 node mask; None when no node is masked (the usual case)."""
    mask: th.Tensor | None
    """``[N, N, B]`` score mask of the edges ``j -> i`` (and self-loops): 0 on them, ``-NEG``
    elsewhere; None for the complete graph without masked nodes."""
    attr: th.Tensor | None
    """``[N, N, B]`` 0/1 edge feature, or None."""

    @classmethod
    def of(cls, node_mask: th.Tensor, adj: th.Tensor | None, edge_attr: th.Tensor | None,
           dtype: th.dtype) -> BatchLastGraph:
        """
        :param node_mask: ``[B, N]`` boolean or 0/1, True for real nodes
        :param adj: ``[B, N, N]`` adjacency (row ``i`` holds the edges ``j -> i``), 0/1 or
            boolean, self-loops optional; None = the complete graph over the real nodes
        :param edge_attr: ``[B, N, N]`` 0/1 edge feature, or None
        :param dtype: the features' dtype
        """
        keep = node_mask.to(dtype)  # [B, N]
        padded = not bool(keep.all())  # a batch without padding skips the masking
        mask = None
        if padded or adj is not None:
            edge = keep[:, :, None] * keep[:, None, :]  # [B, N, N]
            if adj is not None:
                edge = edge * adj.to(dtype)
            edge.diagonal(dim1=1, dim2=2).fill_(1.0)  # + self-loops (i, i)
            mask = ((edge - 1.0) * NEG).permute(1, 2, 0).contiguous()  # [N, N, B]
        attr = None if edge_attr is None else edge_attr.to(dtype).permute(1, 2, 0).contiguous()  # [N, N, B]
        return cls(keep.t().contiguous() if padded else None, mask, attr)


class DenseGATLayer(nn.Module):
    """Dense multi-head graph attention layer, eq. (11) (GAT, https://arxiv.org/abs/1710.10903).

    .. math::
        \\mathbf{x}^h_j &= \\mathbf{W}^h \\mathbf{h}_j \\\\
        \\pi^h_{ij} &= \\operatorname{LeakyReLU}\\big(
            \\mathbf{a}^{h\\top}_{dst} \\mathbf{x}^h_i + \\mathbf{a}^{h\\top}_{src} \\mathbf{x}^h_j\\big) \\\\
        \\omega^h_{ij} &= \\frac{\\exp(\\pi^h_{ij})}{\\sum_{k \\in \\mathcal{N}_i \\cup \\{i\\}} \\exp(\\pi^h_{ik})} \\\\
        \\mathbf{h}'_i &= \\sigma\\Big(\\big\\Vert_{h=1}^{H} \\sum_{j \\in \\mathcal{N}_i \\cup \\{i\\}}
            \\omega^h_{ij} \\mathbf{x}^h_j + \\mathbf{b}\\Big)

    (heads averaged instead of concatenated when ``concat=False``). Self-loops are added to the
    adjacency before the masked softmax, so every row has at least one finite logit; rows and
    columns of masked (padded) nodes are removed from the adjacency and their outputs are zero.
    The scores use ``a^T W h = (a^T W) h`` (one matmul with ``W``). Inside, the layer works
    batch-last (:meth:`forward_batch_last`, :mod:`gbsrl_sb3.nn.batch_last`): the softmax and the
    weighted sum over a few neighbours are slow on CPU with the batch outermost.

    Shapes:
        - **input:** node features ``[B, N, F]``, adjacency ``[B, N, N]`` (nonzero = edge ``j -> i``
          in row ``i``), node mask ``[B, N]``
        - **output:** ``[B, N_q, H * C]`` (``concat=True``) or ``[B, N_q, C]``, where ``N_q = N``
          or the first ``n_query`` nodes

    :param in_channels: input size F
    :param out_channels: size C of each head
    :param heads: number of heads H
    :param concat: concatenate the heads (True) or average them (False)
    :param negative_slope: LeakyReLU slope of the score
    :param activation_fn: the nonlinearity sigma of eq. (11), element-wise (it runs on ``[out_dim, N_q, B]``);
        None for identity
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        heads: int = 1,
        concat: bool = True,
        negative_slope: float = 0.2,
        activation_fn: type[nn.Module] | None = None,
        version: int = 1,
        edge_feature: bool = False,
    ) -> None:
        super().__init__()
        if version not in (1, 2):
            raise ValueError(f"DenseGATLayer: gat_version must be 1 or 2, got {version!r}")
        self.in_channels, self.out_channels, self.heads = in_channels, out_channels, heads
        self.concat, self.negative_slope, self.version = concat, negative_slope, version
        self.lin = nn.Linear(in_channels, heads * out_channels, bias=False)  # W (GATv2: W_src)
        if version == 1:
            self.att = nn.Parameter(th.empty(2, heads, out_channels))  # (a_src, a_dst) per head
        else:
            self.lin_dst = nn.Linear(in_channels, heads * out_channels, bias=False)  # W_dst
            self.att = nn.Parameter(th.empty(heads, out_channels))  # a per head
        # score bias of an edge whose edge feature is 1 (an R_c edge of the full graph), per head
        self.edge_weight = nn.Parameter(th.zeros(heads)) if edge_feature else None
        self.bias = nn.Parameter(th.zeros(heads * out_channels if concat else out_channels))
        self.act = activation_fn() if activation_fn is not None else nn.Identity()
        self._derived = DerivedWeights()
        self.reset_parameters()

    @property
    def out_dim(self) -> int:
        """Output size per node."""
        return self.heads * self.out_channels if self.concat else self.out_channels

    def reset_parameters(self) -> None:
        """Glorot init as in GAT / PyG."""
        nn.init.xavier_uniform_(self.lin.weight)
        if self.version == 1:
            for a in self.att.data:  # a_src, a_dst as in PyG: Glorot over [H, C]
                nn.init.xavier_uniform_(a)
        else:
            nn.init.xavier_uniform_(self.lin_dst.weight)
            nn.init.xavier_uniform_(self.att)
        nn.init.zeros_(self.bias)

    def forward(self, x: th.Tensor, adj: th.Tensor | None, node_mask: th.Tensor, n_query: int | None = None,
                edge_attr: th.Tensor | None = None) -> th.Tensor:
        """
        :param x: ``[B, N, F]`` node features (masked nodes are zeroed here)
        :param adj: ``[B, N, N]`` adjacency, 0/1 or boolean, self-loops optional; None = every
            pair of real nodes is an edge (the complete graph)
        :param node_mask: ``[B, N]`` boolean or 0/1, True for real nodes
        :param n_query: compute the outputs of the first ``n_query`` nodes only (e.g. 1 for the
            ego in the last layer); all nodes still act as neighbours
        :param edge_attr: ``[B, N, N]`` 0/1 edge feature (e.g. the R_c adjacency), added to the
            score of head h as ``edge_weight[h] * edge_attr[i, j]``; needs ``edge_feature=True``
        :return: ``[B, N_q, H * C]`` or ``[B, N_q, C]``
        """
        graph = BatchLastGraph.of(node_mask, adj, edge_attr, x.dtype)
        return permute_contiguous(self.forward_batch_last(x.permute(2, 1, 0), graph, n_query), 2, 1, 0)

    def forward_batch_last(self, x: th.Tensor, graph: BatchLastGraph, n_query: int | None = None) -> th.Tensor:
        """:meth:`forward` with the batch innermost, to chain layers without moving it.

        :param x: ``[F, N, B]`` node features (masked nodes are zeroed here)
        :param graph: the masks and edge features of the batch (:meth:`BatchLastGraph.of`)
        :param n_query: outputs of the first ``n_query`` nodes only, as in :meth:`forward`
        :return: ``[H * C, N_q, B]`` or ``[C, N_q, B]``
        """
        f, n, b = x.shape
        nq = n if n_query is None else n_query
        hd, c = self.heads, self.out_channels
        if (graph.attr is not None) != (self.edge_weight is not None):
            raise ValueError("DenseGATLayer: pass edge_attr exactly when the layer has edge_feature=True")
        if graph.keep is not None:
            x = x * graph.keep  # [F, N, B]   masked nodes are zero
        flat = x.reshape(f, n * b)  # [F, N B]
        if self.version == 1:
            y = (self._score_weights() @ flat).view(-1, n, b)  # [H C + 2 H, N, B]   W h_j, a_src^T W h_j, a_dst^T W h_j
            xw, a_src, a_dst = y.split([hd * c, hd, hd])  # [H C, N, B], [H, N, B], [H, N, B]
            pi = F.leaky_relu(a_dst[:, :nq, None] + a_src[:, None], self.negative_slope)  # [H, N_q, N, B]
        else:  # GATv2 (https://arxiv.org/abs/2105.14491): a^T LeakyReLU(W_dst h_i + W_src h_j), messages W_src h_j
            xw = (self.lin.weight @ flat).view(hd, c, 1, n, b)  # [H, C, 1, N, B]   W_src h_j
            xd = (self.lin_dst.weight @ flat.view(f, n, b)[:, :nq].reshape(f, nq * b)).view(hd, c, nq, 1, b)
            s = F.leaky_relu(xd + xw, self.negative_slope)  # [H, C, N_q, N, B]
            pi = th.einsum("hcqnb,hc->hqnb", s, self.att)  # [H, N_q, N, B]
        if graph.attr is not None:
            pi = pi + self.edge_weight.view(hd, 1, 1, 1) * graph.attr[:nq]  # [H, N_q, N, B]
        if graph.mask is not None:
            pi = pi + graph.mask[:nq]  # [H, N_q, N, B]   + 0 on edges, -inf (finite) elsewhere
        omega = th.softmax(pi, dim=2)  # [H, N_q, N, B]   self-loops: no empty row
        out = aggregate(omega, xw.reshape(hd, c, n, b))  # [H, C, N_q, B]   sum_j omega_ij W h_j
        out = out.reshape(hd * c, nq, b) if self.concat else out.mean(dim=0)  # [H C, N_q, B] or [C, N_q, B]
        out = self.act(out + self.bias[:, None, None])  # [out_dim, N_q, B]
        return out if graph.keep is None else out * graph.keep[:nq]  # padded nodes output 0

    def _score_weights(self) -> th.Tensor:
        """``W`` stacked over ``a^T W`` for (a_src ; a_dst), ``[H C + 2 H, F]`` (kept between
        weight updates during rollouts, :class:`~gbsrl_sb3.nn.cache.DerivedWeights`)."""
        hd, c, f = self.heads, self.out_channels, self.in_channels

        def compute() -> th.Tensor:
            w = self.lin.weight.view(hd, c, f)  # [H, C, F]
            w_att = th.bmm(self.att.transpose(0, 1), w).transpose(0, 1).reshape(2 * hd, f)  # [2 H, F]
            return th.cat([self.lin.weight, w_att])

        return self._derived.get((self.lin.weight, self.att), compute)

    def extra_repr(self) -> str:
        edge = ", edge_feature=True" if self.edge_weight is not None else ""
        return (f"{self.in_channels}, {self.out_channels}, heads={self.heads}, concat={self.concat}, "
                f"version={self.version}{edge}")


GRAPHS = ("full", "comm")
"""Values of ``critic_graph``: attention over every present robot (R_c as an edge feature), or over R_c only."""


class GATCritic(nn.Module):
    """Centralised GAT critic of sec. IV-D: a stack of :class:`DenseGATLayer` over the robots of
    the world, read at the ego node (slot 0).

    ``graph="full"``: every layer attends over all present robots and sees the ``R_c``
    topology as an edge feature (a learned score bias per head for ``R_c`` edges), so the ego's
    value depends on every robot of the world, however far. ``graph="comm"``: the edges are
    the ``R_c`` topology (eq. 11 as printed); ``L`` layers reach ``L`` hops.

    Every layer has ``n_heads`` heads of width ``d_model / n_heads``, concatenated, followed by
    the activation (sigma of eq. 11). Only the ego's output is computed in the last layer.
    Permutation invariant over the other robots; padding has no influence.

    Shapes:
        - **input:** nodes ``[B, N, F]``, present ``[B, N]``, adjacency ``[B, N, N]``
        - **output:** ``[B, d_model]``, the ego's ``h'_i``

    :param node_dim: size F of a node (44 for 36 beams)
    :param d_model: output size of every layer
    :param n_heads: heads per layer; must divide ``d_model``
    :param n_layers: number of GAT layers (with ``graph="comm"``: 1 = 1-hop, 2 = 2-hop neighbourhood of the ego)
    :param activation_fn: sigma of eq. (11)
    :param graph: ``"full"`` or ``"comm"`` (see above)
    :param version: 1 (GAT's static score) or 2 (GATv2's dynamic score)
    """

    def __init__(
        self,
        node_dim: int,
        d_model: int = 64,
        n_heads: int = 4,
        n_layers: int = 1,
        activation_fn: type[nn.Module] = nn.Tanh,
        graph: str = "full",
        version: int = 1,
    ) -> None:
        super().__init__()
        if d_model < 1 or n_heads < 1 or d_model % n_heads != 0:
            raise ValueError(f"GATCritic: n_heads must divide d_model, got d_model={d_model}, n_heads={n_heads}")
        if n_layers < 1:
            raise ValueError(f"GATCritic: gat_layers must be >= 1, got {n_layers}")
        if graph not in GRAPHS:
            raise ValueError(f"GATCritic: critic_graph must be one of {list(GRAPHS)}, got {graph!r}")
        self.d_model, self.graph = d_model, graph
        dims = [node_dim] + [d_model] * n_layers
        self.layers = nn.ModuleList(
            DenseGATLayer(dims[k], d_model // n_heads, heads=n_heads, concat=True, activation_fn=activation_fn,
                          version=version, edge_feature=graph == "full")
            for k in range(n_layers)
        )

    @property
    def features_dim(self) -> int:
        """Size of the ego's output."""
        return self.d_model

    def forward(self, nodes: th.Tensor, present: th.Tensor, adjacency: th.Tensor) -> th.Tensor:
        """
        :param nodes: ``[B, N, F]`` node features h_j
        :param present: ``[B, N]`` presence mask as 0/1
        :param adjacency: ``[B, N, N]`` R_c topology as 0/1
        :return: ``[B, d_model]`` the ego's features
        """
        return self._layers(nodes, present, adjacency, n_query=1)[:, 0]  # [B, D]

    def forward_nodes(self, nodes: th.Tensor, present: th.Tensor, adjacency: th.Tensor) -> th.Tensor:
        """Every node's features at once: row ``b``'s node ``j`` is what :meth:`forward` returns
        for the row whose ego is that robot (the layers are permutation equivariant and read no
        ego-relative input), up to float rounding. One call per world instead of one per robot.

        :param nodes: ``[B, N, F]`` node features h_j
        :param present: ``[B, N]`` presence mask as 0/1
        :param adjacency: ``[B, N, N]`` R_c topology as 0/1
        :return: ``[B, N, d_model]`` (zeros at padded nodes other than slot 0)
        """
        return self._layers(nodes, present, adjacency, n_query=None)  # [B, N, D]

    def _layers(self, nodes: th.Tensor, present: th.Tensor, adjacency: th.Tensor, n_query: int | None) -> th.Tensor:
        adj, attr = (None, adjacency) if self.graph == "full" else (adjacency, None)  # complete graph + R_c feature
        graph = BatchLastGraph.of(node_keep(present), adj, attr, nodes.dtype)
        x = nodes.permute(2, 1, 0)  # [F, N, B]   batch innermost through every layer
        for layer in self.layers[:-1]:
            x = layer.forward_batch_last(x, graph)  # [D, N, B]
        return permute_contiguous(self.layers[-1].forward_batch_last(x, graph, n_query), 2, 1, 0)  # [B, N_q, D]


class MlpCritic(nn.Module):
    """MLP ablation of the GAT critic ("without GAT critic"): a MAPPO-style centralised critic.

    One Linear + activation over the whole row's global part: the nodes of all present slots
    (zeros for padding) and the presence mask.

    .. math::
        \\text{out}_i = \\sigma\\big(W [\\,m_j \\mathbf{h}_j \\Vert m_j\\,]_{j=1}^{N} + b\\big), \\quad m_j = \\text{present}_j

    Shapes:
        - **input:** nodes ``[B, N, F]``, present ``[B, N]``, adjacency ``[B, N, N]`` (unused)
        - **output:** ``[B, d_model]``

    :param node_dim: size F of a node
    :param n_max: number of slots N
    :param d_model: output size
    :param activation_fn: activation class
    """

    def __init__(self, node_dim: int, n_max: int, d_model: int = 64, activation_fn: type[nn.Module] = nn.Tanh) -> None:
        super().__init__()
        self.node_dim, self.n_max, self.d_model = node_dim, n_max, d_model
        self.net = nn.Sequential(nn.Linear(n_max * (node_dim + 1), d_model), activation_fn())

    @property
    def features_dim(self) -> int:
        """Output size."""
        return self.d_model

    def forward(self, nodes: th.Tensor, present: th.Tensor, adjacency: th.Tensor) -> th.Tensor:
        """
        :param nodes: ``[B, N, F]``
        :param present: ``[B, N]``
        :param adjacency: ``[B, N, N]`` (unused: the MLP sees the positions in the nodes)
        :return: ``[B, d_model]``
        """
        keep = node_keep(present).unsqueeze(-1)  # [B, N, 1]
        x = th.cat([nodes * keep, keep], dim=-1)  # [B, N, F + 1]   padding is zero
        return self.net(x.flatten(1))  # [B, D]

    def extra_repr(self) -> str:
        return f"node_dim={self.node_dim}, n_max={self.n_max}, out={self.d_model}"
