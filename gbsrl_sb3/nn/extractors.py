"""SB3 features extractors that read :class:`~gbsrl_sb3.layout.ObsLayout` rows: the attention
actor (sec. IV-C), the GAT critic (sec. IV-D), and the MLP heads after them.

- :class:`GraphActorExtractor`: the decentralised actor, the ego and its neighbours inside ``R_c``;
- :class:`GraphCriticExtractor`: the centralised critic, every present robot of the world;
- :class:`GraphMlpExtractor`: SB3's ``MlpExtractor`` for actor and critic features of different sizes.

:class:`~gbsrl_sb3.nn.policies.GraphActorCriticPolicy` puts them together. :class:`GraphActorExtractor`
is a plain ``BaseFeaturesExtractor`` and works on its own with any SB3 algorithm, e.g.
``SAC("MlpPolicy", env, policy_kwargs=dict(features_extractor_class=GraphActorExtractor,
features_extractor_kwargs=dict(n_beams=36)))``. SAC / TD3 then give their critics an attention
extractor too: a decentralised critic that sees the comm-masked neighbourhood only (and the
row's own action), not the GAT critic.
"""

from __future__ import annotations

import difflib
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.utils import get_device
from torch import nn

from gbsrl_sb3.layout import ObsLayout, ObsParts
from gbsrl_sb3.nn.actor import AttentionActor, MlpActor
from gbsrl_sb3.nn.cache import capturing_graph
from gbsrl_sb3.nn.critic import GRAPHS, GATCritic, MlpCritic

ACTORS = ("attention", "mlp")
"""Values of ``actor``: the attention actor of sec. IV-C or its MLP ablation."""
CRITICS = ("gat", "mlp")
"""Values of ``critic``: the GAT critic of sec. IV-D or its MLP ablation."""


def check_choice(name: str, value: Any, allowed: tuple[Any, ...]) -> Any:
    """``value`` when it is one of ``allowed``; else a ``ValueError`` naming the closest choice.

    :param name: the ``policy_kwargs`` key, for the message
    :param value: its value
    :param allowed: the valid values
    :return: ``value``
    """
    if value not in allowed:
        close = difflib.get_close_matches(str(value), [a for a in allowed if isinstance(a, str)], n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"policy_kwargs: {name}={value!r} is not one of {list(allowed)}{hint}")
    return value


def resolve_layout(observation_space: spaces.Space, layout: ObsLayout | None, n_beams: int | None) -> ObsLayout:
    """The observation layout of a flat Box space, given or recovered from its size.

    :param observation_space: the (per-agent) observation space, a 1-D ``Box``
    :param layout: the layout, or None to recover it with :meth:`ObsLayout.from_size`
    :param n_beams: LiDAR beams per robot, used when ``layout`` is None (36 if None)
    :return: a layout whose ``size`` matches the space
    """
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise TypeError(f"graph policies need a flat 1-D Box observation space (ObsLayout rows), got {observation_space}")
    size = observation_space.shape[0]
    if layout is None:
        return ObsLayout.from_size(size, 36 if n_beams is None else n_beams)
    if not isinstance(layout, ObsLayout):
        raise TypeError(f"policy_kwargs: layout must be a gbsrl_sb3.layout.ObsLayout, got {type(layout).__name__}")
    if n_beams is not None and n_beams != layout.n_beams:
        raise ValueError(f"policy_kwargs: n_beams={n_beams} contradicts layout={layout}; pass only one of them")
    if layout.size != size:
        raise ValueError(
            f"policy_kwargs: {layout} has rows of size {layout.size} but the observation space has size {size}; "
            f"pass the env's layout, or only n_beams to recover it"
        )
    return layout


def trim_padding(parts: ObsParts) -> ObsParts:
    """The blocks without the trailing slots that are padding in every row of the batch.

    Padding has exactly zero influence on the attention actor and the GAT critic, so this
    changes no output beyond float rounding, and a batch of 4-robot worlds in an ``n_max = 8``
    layout costs half as much. Skipped while tracing or exporting (the slot count would be
    frozen into the graph).

    :param parts: the blocks of a batch of rows (:meth:`gbsrl_sb3.layout.ObsLayout.split`)
    :return: the same blocks over the first ``n`` slots, ``n`` = 1 + the last slot present in any row
    """
    if capturing_graph() or bool(parts.present[:, -1].any()):  # the last slot is used: nothing to trim
        return parts
    used = parts.present.detach().amax(dim=0).nonzero()  # [k, 1] slots present in some row
    n = max(int(used[-1, 0]) + 1 if len(used) else 1, 1)  # the ego slot always stays
    if n == parts.present.shape[-1]:
        return parts
    return ObsParts(parts.nodes[:, :n], parts.poses[:, :n], parts.comm[:, :n], parts.present[:, :n],
                    parts.adjacency[:, :n, :n], None if parts.robots is None else parts.robots[:, :n])


def rows_per_world(parts: ObsParts) -> int | None:
    """N when the batch is whole worlds of N robots, each world's rows consecutive in robot order
    (as a VecEnv of this package steps them, and as :class:`~gbsrl_sb3.algos.ppo.MAPPO` samples
    its minibatches); None otherwise.

    Checked on the data, exactly: the first row of every group of N must hold, in its slots
    ``0 .. N-1``, the very nodes that the group's N rows hold in their ego slot (ego-first slot
    order puts robot ``j`` in slot ``j`` of robot 0's row), and only N present slots. A batch of
    single rows, shuffled rows or rows of several worlds sizes fails the check and is read row by row.

    :param parts: the blocks of a batch of rows
    :return: N, or None
    """
    if capturing_graph():
        return None
    present = parts.present  # [B, S]
    b, s = present.shape
    n = int(present[0].sum())
    if n < 2 or n > s or b % n:
        return None
    heads = present[::n]  # [B / n, S]   the row of robot 0 of every world
    if not bool((heads[:, :n] == 1).all()) or (s > n and bool(heads[:, n:].any())):
        return None
    first = parts.nodes[::n, :n]  # [B / n, n, F]   every robot's node, from robot 0's row
    egos = parts.nodes[:, 0].reshape(b // n, n, -1)  # [B / n, n, F]   every row's own node
    return n if th.equal(first, egos) else None


def nearest_rows_per_world(parts: ObsParts, n: int | None = None) -> int | None:
    """N when a batch of nearest rows (:class:`~gbsrl_sb3.layout.ObsLayout` ``nearest``) is whole
    worlds of N robots, each world's rows consecutive in robot order (as a VecEnv of this package
    steps them and :class:`~gbsrl_sb3.algos.ppo.MAPPO` samples its minibatches); None otherwise.

    Checked on the data, exactly: the ego slots' ``robots`` read ``1 .. N`` in every group of N rows
    (0 for a robot absent from its episode, whose row is zeros), every slot's index lies in its
    group, a slot is present exactly where it names a robot, and the node it holds is the one that
    robot's own row holds in its ego slot. Without ``n``, N is read from where robot 0's rows
    recur, so the first rows of a world whose robots hold only each other also pass, as a smaller
    world: a trainer that knows N passes it (:class:`~gbsrl_sb3.algos.ppo.MAPPO` does).

    :param parts: the blocks of a batch of nearest rows
    :param n: the robots per world when known; None: read from the data
    :return: N, or None (also for full rows, which have no ``robots`` block)
    """
    if capturing_graph() or parts.robots is None:
        return None
    ids = parts.robots.long()  # [B, S]
    b = ids.shape[0]
    if n is None:
        starts = (ids[:, 0] == 1).nonzero()[:, 0]
        if not len(starts) or int(starts[0]) != 0:
            return None
        n = int(starts[1]) if len(starts) > 1 else b
    if not b or b % n or int(ids.min()) < 0 or int(ids.max()) > n:
        return None
    live = parts.present[:, 0] > 0
    if not th.equal(ids[:, 0], th.arange(1, n + 1, device=ids.device).repeat(b // n) * live):
        return None
    keep = ids > 0
    if not th.equal(keep, parts.present > 0):
        return None
    base = (th.arange(b, device=ids.device) // n * n)[:, None]  # [B, 1] the first row of each one's world
    return n if th.equal(parts.nodes[keep], parts.nodes[(base + ids - 1)[keep], 0]) else None


def world_graph(parts: ObsParts, n: int) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """A batch of whole worlds of nearest rows (:func:`nearest_rows_per_world`) put back together
    into one graph per world: every robot's node (its row's ego slot), its presence, and an edge
    between two robots where either holds the other in its row (so within R_c; every robot within
    R_c when K covers them, the topology full rows hold), self-loops included.

    :param parts: the blocks of ``[W N]`` nearest rows, world by world, robots in order
    :param n: N, robots per world
    :return: ``nodes [W, N, F]``, ``present [W, N]``, ``adjacency [W, N, N]`` (0/1, symmetric)
    """
    ids = parts.robots.long()
    b, s = ids.shape
    w = b // n
    keep = ids > 0
    row = th.arange(b, device=ids.device)[:, None].expand(b, s)[keep]  # [M] world * N + ego
    adjacency = parts.nodes.new_zeros(w, n, n)
    adjacency[row // n, row % n, (ids - 1)[keep]] = 1.0
    adjacency = th.maximum(adjacency, adjacency.transpose(1, 2))
    return parts.nodes[:, 0].reshape(w, n, -1), parts.present[:, 0].reshape(w, n), adjacency


class _GraphExtractor(BaseFeaturesExtractor):
    """An SB3 features extractor holding one graph network that reads ObsLayout rows.

    The actor and critic extractors differ only in the network they build (``make_net``) and
    in which blocks of the row it reads (:meth:`forward` of each subclass).

    :param observation_space: a flat Box of ObsLayout rows
    :param layout: the observation layout; None recovers it from the space's size and ``n_beams``
    :param n_beams: LiDAR beams per robot, when ``layout`` is None (default 36)
    :param role: ``"actor"`` or ``"critic"``, for messages and ``repr``
    :param kind: the network's name, one of ``choices``
    :param choices: the allowed names
    :param make_net: ``make_net(layout, kind) -> nn.Module`` with a ``features_dim``
    """

    def __init__(self, observation_space: spaces.Space, layout: ObsLayout | None, n_beams: int | None, role: str,
                 kind: str, choices: tuple[str, ...], make_net: Any) -> None:
        layout = resolve_layout(observation_space, layout, n_beams)
        check_choice(role, kind, choices)
        net = make_net(layout, kind)
        super().__init__(observation_space, net.features_dim)
        self.layout, self.role, self.kind, self.net = layout, role, kind, net

    @property
    def trims(self) -> bool:
        """Whether :meth:`forward_parts` takes the blocks without their padding (:func:`trim_padding`)."""
        raise NotImplementedError

    def forward_parts(self, parts: ObsParts) -> th.Tensor:
        """The features from the blocks of the rows (see :attr:`trims`)."""
        raise NotImplementedError

    def parts(self, observations: th.Tensor) -> ObsParts:
        """The blocks of ``[B, layout.size]`` rows as :meth:`forward_parts` takes them (without
        their padding when :attr:`trims`)."""
        parts = self.layout.split(observations)
        return trim_padding(parts) if self.trims else parts

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """
        :param observations: ``[B, layout.size]`` rows
        :return: ``[B, features_dim]``
        """
        return self.forward_parts(self.parts(observations))

    def extra_repr(self) -> str:
        lay = self.layout
        return f"{self.role}={self.kind!r}, n_max={lay.n_max}, n_beams={lay.n_beams}, features_dim={self.features_dim}"


class GraphActorExtractor(_GraphExtractor):
    """The decentralised actor of sec. IV-C as an SB3 features extractor.

    Outputs ``z_local,i || z_coord,i`` (``2 * d_model`` features) of the ego from the ego's node
    and the nodes / poses of the neighbours inside its communication mask (eq. 9, 10); every
    other slot has exactly zero influence. Works with any SB3 algorithm through
    ``policy_kwargs=dict(features_extractor_class=GraphActorExtractor, features_extractor_kwargs=...)``.

    :param observation_space: a flat Box of ObsLayout rows
    :param layout: the observation layout; None recovers it from the space's size and ``n_beams``
    :param n_beams: LiDAR beams per robot, when ``layout`` is None (default 36)
    :param actor: ``"attention"`` (:class:`~gbsrl_sb3.nn.actor.AttentionActor`) or ``"mlp"``
        (:class:`~gbsrl_sb3.nn.actor.MlpActor`, the ablation)
    :param d_model: width of ``z_local`` and ``z_coord``
    :param n_heads: attention heads (must divide ``d_model``)
    :param local_layers: Linear layers computing ``z_local``: 1 = the paper's ``Linear(zeta)``,
        k > 1 adds k - 1 hidden Linear + activation layers
    :param activation_fn: activation class (hidden local layers of the attention actor, the MLP actor)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        layout: ObsLayout | None = None,
        n_beams: int | None = None,
        actor: str = "attention",
        d_model: int = 64,
        n_heads: int = 4,
        local_layers: int = 1,
        activation_fn: type[nn.Module] = nn.Tanh,
    ) -> None:
        def make_net(lay: ObsLayout, kind: str) -> nn.Module:
            if kind == "attention":
                return AttentionActor(lay.node_dim, d_model, n_heads, local_layers, activation_fn)
            return MlpActor(lay.node_dim, lay.n_max, d_model, activation_fn)

        super().__init__(observation_space, layout, n_beams, "actor", actor, ACTORS, make_net)

    @property
    def trims(self) -> bool:
        """Whether :meth:`forward_parts` takes the blocks without their padding (the attention
        actor is permutation invariant: the padding slots can go)."""
        return self.kind == "attention"

    def forward_parts(self, parts: ObsParts) -> th.Tensor:
        """
        :param parts: the blocks of ``[B]`` rows, passed through :func:`trim_padding` when :attr:`trims`
        :return: ``[B, features_dim]``
        """
        return self.net(parts.nodes, parts.poses, parts.comm, parts.present)  # [B, 2 D]


class GraphCriticExtractor(_GraphExtractor):
    """The centralised critic of sec. IV-D as an SB3 features extractor: the ego's features
    from the nodes of all present agents of the world and the R_c topology (eq. 11). On nearest
    rows (:class:`~gbsrl_sb3.layout.ObsLayout` ``nearest``) a row holds the ego's neighbourhood
    only: the GAT then reads a batch of whole worlds (:func:`nearest_rows_per_world`), puts each
    world's rows back together into one graph (:func:`world_graph`) and runs once per world, O(N^2)
    per world and nothing copied into the rows; a batch that is not whole worlds is an error (its
    values would be those of another function). The MLP critic reads nearest rows row by row.

    :param observation_space: a flat Box of ObsLayout rows
    :param layout: the observation layout; None recovers it from the space's size and ``n_beams``
    :param n_beams: LiDAR beams per robot, when ``layout`` is None (default 36)
    :param critic: ``"gat"`` (:class:`~gbsrl_sb3.nn.critic.GATCritic`) or ``"mlp"``
        (:class:`~gbsrl_sb3.nn.critic.MlpCritic`, MAPPO-style ablation)
    :param d_model: output width
    :param n_heads: GAT heads (must divide ``d_model``)
    :param gat_layers: number of GAT layers
    :param activation_fn: activation class (sigma of eq. 11)
    :param critic_graph: ``"full"``: the GAT attends over every present robot, with the R_c
        adjacency as an edge feature (a centralised value); ``"comm"``: over R_c neighbours only
        (eq. 11 as printed: ``gat_layers`` hops); see :class:`~gbsrl_sb3.nn.critic.GATCritic`
    :param gat_version: 1 (GAT's static attention) or 2 (GATv2's dynamic attention)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        layout: ObsLayout | None = None,
        n_beams: int | None = None,
        critic: str = "gat",
        d_model: int = 64,
        n_heads: int = 4,
        gat_layers: int = 1,
        activation_fn: type[nn.Module] = nn.Tanh,
        critic_graph: str = "full",
        gat_version: int = 1,
    ) -> None:
        check_choice("critic_graph", critic_graph, GRAPHS)
        check_choice("gat_version", gat_version, (1, 2))

        def make_net(lay: ObsLayout, kind: str) -> nn.Module:
            if kind == "gat":
                return GATCritic(lay.node_dim, d_model, n_heads, gat_layers, activation_fn, critic_graph, gat_version)
            return MlpCritic(lay.node_dim, lay.n_max, d_model, activation_fn)

        super().__init__(observation_space, layout, n_beams, "critic", critic, CRITICS, make_net)

    @property
    def trims(self) -> bool:
        """Whether :meth:`forward_parts` takes the blocks without their padding (the GAT)."""
        return self.kind == "gat"

    def forward_parts(self, parts: ObsParts) -> th.Tensor:
        """
        :param parts: the blocks of ``[B]`` rows, passed through :func:`trim_padding` when :attr:`trims`
        :return: ``[B, features_dim]``
        """
        if self.kind == "gat" and self.layout.nearest:  # the world's graph from its rows, the GAT once per world
            n = nearest_rows_per_world(parts, self.world_size)
            if n is None:
                raise ValueError(
                    f"GraphCriticExtractor: the GAT critic on nearest rows (max_neighbours) reads whole worlds, each "
                    f"world's N rows consecutive in robot order (as the VecEnv steps them and MAPPO samples them), "
                    f"and these {len(parts.nodes)} rows are not; train with MAPPO (world minibatches, batch_size a "
                    "multiple of N) or use critic='mlp'")
            out = self.net.forward_nodes(*world_graph(parts, n))  # [W, N, D]
            return out.reshape(-1, out.shape[-1])  # [B, D]
        if self.kind == "gat":
            n = rows_per_world(parts)
            if n is not None:  # whole worlds: the GAT once per world, read at every robot's node
                nodes, present, adjacency = parts.nodes[::n, :n], parts.present[::n, :n], parts.adjacency[::n, :n, :n]
                out = self.net.forward_nodes(nodes, present, adjacency)  # [B / n, n, D]
                return out.reshape(-1, out.shape[-1])  # [B, D]
        return self.net(parts.nodes, parts.present, parts.adjacency)  # [B, D]

    def rows_per_world(self, observations: th.Tensor) -> int | None:
        """N when :meth:`forward` reads ``observations`` once per world (a GAT critic and whole
        worlds of N robots, see :func:`rows_per_world`); None when it reads them row by row.

        :param observations: ``[B, layout.size]`` rows
        :return: N, or None (on nearest rows: :func:`nearest_rows_per_world`)
        """
        if self.kind != "gat":
            return None
        parts = self.parts(observations)
        return nearest_rows_per_world(parts) if self.layout.nearest else rows_per_world(parts)

    world_size: int | None = None
    """Robots per world of the rows it is handed, when the trainer knows it (nearest rows: MAPPO sets
    it); None: read from the data (:func:`nearest_rows_per_world`)."""

    @property
    def needs_whole_worlds(self) -> bool:
        """Whether every batch must be whole worlds (the GAT on nearest rows, :meth:`forward_parts`)."""
        return self.kind == "gat" and self.layout.nearest


class GraphMlpExtractor(nn.Module):
    """SB3's :class:`~stable_baselines3.common.torch_layers.MlpExtractor` for actor and critic
    features of different sizes: the MLP heads after the two extractors.

    :param feature_dim_pi: size of the actor's features
    :param feature_dim_vf: size of the critic's features
    :param net_arch: ``dict(pi=[...], vf=[...])`` or one list for both, as in SB3
    :param activation_fn: activation class
    :param device: torch device
    """

    def __init__(
        self,
        feature_dim_pi: int,
        feature_dim_vf: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        device: th.device | str = "auto",
    ) -> None:
        super().__init__()
        arch = net_arch if isinstance(net_arch, dict) else dict(pi=net_arch, vf=net_arch)
        unknown = set(arch) - {"pi", "vf"}
        if unknown:
            raise ValueError(f"policy_kwargs: net_arch keys must be 'pi' and 'vf', got {sorted(unknown)}")

        def mlp(in_dim: int, sizes: list[int]) -> tuple[nn.Sequential, int]:
            layers: list[nn.Module] = []
            for size in sizes:
                layers += [nn.Linear(in_dim, size), activation_fn()]
                in_dim = size
            return nn.Sequential(*layers), in_dim

        self.policy_net, self.latent_dim_pi = mlp(feature_dim_pi, list(arch.get("pi", [])))
        self.value_net, self.latent_dim_vf = mlp(feature_dim_vf, list(arch.get("vf", [])))
        self.to(get_device(device))

    def forward(self, features: tuple[th.Tensor, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        """
        :param features: ``(actor features, critic features)``
        :return: ``(latent_pi, latent_vf)``
        """
        return self.forward_actor(features[0]), self.forward_critic(features[1])

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features)

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(features)


__all__ = ["ACTORS", "CRITICS", "GraphActorExtractor", "GraphCriticExtractor", "GraphMlpExtractor", "check_choice",
           "nearest_rows_per_world", "resolve_layout", "rows_per_world", "trim_padding", "world_graph"]
