"""SB3 policy with the attention actor (sec. IV-C) and the GAT critic (sec. IV-D).

How it plugs into SB3's :class:`~stable_baselines3.common.policies.ActorCriticPolicy`
(``share_features_extractor=False``: two extractors; ``extract_features`` splits the row once
for both)::

    obs row ─▶ pi_features_extractor = GraphActorExtractor     (attention / MLP actor, decentralised)
            │      └▶ mlp_extractor.policy_net (net_arch["pi"]) ─▶ action_net ─▶ Gaussian u_t
            └▶ vf_features_extractor = GraphCriticExtractor    (GAT / MLP critic, centralised)
                   └▶ mlp_extractor.value_net  (net_arch["vf"]) ─▶ value_net  ─▶ V(s) at the ego

Both extractors (:mod:`gbsrl_sb3.nn.extractors`) read the raw row through
:class:`~gbsrl_sb3.layout.ObsLayout`. Usage::

    from stable_baselines3 import PPO
    from gbsrl_sb3.nn.policies import GraphActorCriticPolicy

    model = PPO(GraphActorCriticPolicy, venv, policy_kwargs=dict(n_beams=36, actor="attention", critic="gat"))
"""

from __future__ import annotations

import contextlib
from collections.abc import Generator
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn
from torch.distributions import Normal

from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.cache import DerivedWeights, capturing_graph
from gbsrl_sb3.nn.critic import GRAPHS
from gbsrl_sb3.nn.extractors import (
    ACTORS,
    CRITICS,
    GraphActorExtractor,
    GraphCriticExtractor,
    GraphMlpExtractor,
    check_choice,
    resolve_layout,
    trim_padding,
)
from gbsrl_sb3.nn.numpy_actor import NumpyActor
from gbsrl_sb3.nn.value_norm import VALUE_NORMS, NormalisedValueHead

NON_FINITE = ("GraphActorCriticPolicy: the action means are not finite (NaN or inf): the weights or the observations "
              "hold non-finite values")


class GraphActorCriticPolicy(ActorCriticPolicy):
    """Actor-critic policy of the paper: attention actor (sec. IV-C), GAT critic (sec. IV-D).

    The actor (:class:`GraphActorExtractor`, then ``net_arch["pi"]`` and the Gaussian head)
    is decentralised: it reads the ego and its neighbours inside ``R_c``. The critic
    (:class:`GraphCriticExtractor`, then ``net_arch["vf"]`` and a linear value) is centralised:
    it reads all present agents of the row (with ``critic_graph="full"``; ``"comm"`` restricts
    the GAT to R_c edges, as eq. 11 is printed). Weights are shared by all agents (one row per
    agent). Everything else (``log_std_init``, ``ortho_init``, ``use_sde``, optimizer ...) is
    SB3's; orthogonal init covers both extractors (gain sqrt 2), the GAT attention vectors keep
    their Glorot init. SB3's Adam (``eps=1e-5`` when no ``optimizer_kwargs`` are given) runs with
    ``foreach=True`` unless ``optimizer_kwargs`` choose ``foreach`` or ``fused``: the same update on
    all parameters at once instead of a dozen small ops per parameter (2.9 ms -> 1.5 ms a step on one
    core). Not ``fused``: torch's fused Adam does not advance the weights' version counters, by which
    the weights derived for rollouts (:mod:`gbsrl_sb3.nn.cache`) know they changed.

    Default sizes (36 beams, F = 44, ``d_model=64``, ``n_heads=4``)::

        actor   z_local = Linear(44 -> 64) of every slot; Q = W^Q z_ego, K = W^K z_local (64 -> 4 x 16);
                V = W^V E (3 -> 4 x 16, no bias); 4-head masked attention (eq. 10) -> z_coord (64)
                [z_local,ego || z_coord] (128) -> Linear 64, tanh -> Linear 64, tanh -> Linear 2 (mean), log_std
        critic  1 GAT layer (eq. 11) over all present robots: W (44 -> 4 x 16), a_src, a_dst,
                a bias per head on R_c edges, self-loops, tanh -> ego (64)
                -> Linear 64, tanh -> Linear 64, tanh -> Linear 1

    :param observation_space: a flat Box of :class:`~gbsrl_sb3.layout.ObsLayout` rows
    :param action_space: the action space
    :param lr_schedule: learning rate schedule
    :param net_arch: MLP heads after the extractors, SB3 format (default ``dict(pi=[64, 64], vf=[64, 64])``)
    :param activation_fn: activation of the extractors and heads
    :param layout: the observation layout; None recovers it from the space's size and ``n_beams``
    :param n_beams: LiDAR beams per robot, when ``layout`` is None (default 36)
    :param actor: ``"attention"`` or ``"mlp"`` (ablation "without attention actor")
    :param critic: ``"gat"`` or ``"mlp"`` (ablation "without GAT critic", MAPPO-style)
    :param d_model: width of ``z_local``, ``z_coord`` and of the GAT layers
    :param n_heads: heads of the actor's attention and of each GAT layer (must divide ``d_model``)
    :param gat_layers: number of GAT layers of the critic (1 = the paper's single layer)
    :param local_layers: Linear layers computing ``z_local`` (1 = the paper's ``Linear(zeta)``)
    :param critic_graph: ``"full"`` (value over every present robot) or ``"comm"`` (R_c edges only)
    :param gat_version: 1 (GAT) or 2 (GATv2) scoring in the critic
    :param value_norm: None, ``"running"`` (MAPPO's value normalisation: the value head predicts
        normalised values, see :mod:`gbsrl_sb3.nn.value_norm`) or ``"popart"`` (the same, with
        PopArt's output-preserving update); the statistics are updated by
        :class:`gbsrl_sb3.algos.ppo.MAPPO` (with another algorithm they stay the identity)
    :param share_features_extractor: must stay False (the actor and the critic read the row
        through different extractors)
    :param kwargs: the other arguments of :class:`~stable_baselines3.common.policies.ActorCriticPolicy`
    """

    numpy_rollouts: bool = True
    """Whether the forward without gradients takes its action means from the numpy actor
    (:mod:`gbsrl_sb3.nn.numpy_actor`); False: from the torch modules, bit for bit the numbers of the
    forward with gradients (an attribute, not saved with the model)."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.Tanh,
        *,
        layout: ObsLayout | None = None,
        n_beams: int | None = None,
        actor: str = "attention",
        critic: str = "gat",
        d_model: int = 64,
        n_heads: int = 4,
        gat_layers: int = 1,
        local_layers: int = 1,
        critic_graph: str = "full",
        gat_version: int = 1,
        value_norm: str | None = None,
        share_features_extractor: bool = False,
        **kwargs: Any,
    ) -> None:
        for key in ("features_extractor_class", "features_extractor_kwargs"):
            if key in kwargs:
                raise TypeError(
                    f"GraphActorCriticPolicy builds its own extractors, do not pass {key}; "
                    "use actor=, critic=, d_model=, n_heads=, gat_layers= in policy_kwargs"
                )
        if share_features_extractor:
            raise ValueError(
                "GraphActorCriticPolicy needs share_features_extractor=False: "
                "the actor and the critic read the row through different extractors"
            )
        if kwargs.get("optimizer_class", th.optim.Adam) is th.optim.Adam:
            given = kwargs.get("optimizer_kwargs")
            optimizer = {"eps": 1e-5} if given is None else dict(given)  # SB3's eps when none are given
            if optimizer.get("fused"):
                raise ValueError("policy_kwargs: optimizer_kwargs fused=True is not supported: torch's fused Adam does not "
                                 "advance the weights' version counters, so the weights derived for rollouts would go "
                                 "stale; leave it out (the default runs Adam with foreach=True) or pass foreach")
            if "fused" not in optimizer and "foreach" not in optimizer:
                optimizer["foreach"] = True
            kwargs["optimizer_kwargs"] = optimizer
        self.layout = resolve_layout(observation_space, layout, n_beams)
        self._values_deferred = False
        self._numpy_actor = DerivedWeights()  # the rollout's NumpyActor, made again after a weight update
        self._actor_params: list[th.Tensor] | None = None  # the weights it is made from
        self._known_values: dict[bytes, float] = {}
        self.actor_kind = check_choice("actor", actor, ACTORS)
        self.critic_kind = check_choice("critic", critic, CRITICS)
        self.d_model, self.n_heads, self.gat_layers, self.local_layers = d_model, n_heads, gat_layers, local_layers
        self.critic_graph = check_choice("critic_graph", critic_graph, GRAPHS)
        self.gat_version = check_choice("gat_version", gat_version, (1, 2))
        self.value_norm = check_choice("value_norm", value_norm, VALUE_NORMS)
        common = dict(layout=self.layout, d_model=d_model, n_heads=n_heads, activation_fn=activation_fn)
        # read by _build, which ActorCriticPolicy.__init__ calls
        self._critic_kwargs = dict(critic=critic, gat_layers=gat_layers, critic_graph=critic_graph,
                                   gat_version=gat_version, **common)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            features_extractor_class=GraphActorExtractor,
            features_extractor_kwargs=dict(actor=actor, local_layers=local_layers, **common),
            share_features_extractor=False,
            **kwargs,
        )

    def _build(self, lr_schedule: Schedule) -> None:
        # ActorCriticPolicy made vf_features_extractor with features_extractor_class (the actor):
        # the critic reads the row through its own extractor. Replaced before SB3 builds the
        # heads, applies the orthogonal init and makes the optimizer.
        self.vf_features_extractor = GraphCriticExtractor(self.observation_space, **self._critic_kwargs)
        super()._build(lr_schedule)
        if self.value_norm is not None:  # same parameters (the optimizer holds them), de-normalised outputs
            self.value_net = NormalisedValueHead(self.value_net, preserve_outputs=self.value_norm == "popart")

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = GraphMlpExtractor(
            self.pi_features_extractor.features_dim,
            self.vf_features_extractor.features_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            device=self.device,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        del data["features_extractor_class"], data["features_extractor_kwargs"]
        data.update(
            layout=self.layout,
            actor=self.actor_kind,
            critic=self.critic_kind,
            d_model=self.d_model,
            n_heads=self.n_heads,
            gat_layers=self.gat_layers,
            local_layers=self.local_layers,
            critic_graph=self.critic_graph,
            gat_version=self.gat_version,
            value_norm=self.value_norm,
        )
        return data

    def extract_features(self, obs: th.Tensor, features_extractor: BaseFeaturesExtractor | None = None) -> Any:
        """The actor's and the critic's features, from one split of the rows (and one
        :func:`~gbsrl_sb3.nn.extractors.trim_padding` where both trim): what SB3's two extractor
        calls give, with half the slicing (``forward`` and ``evaluate_actions`` call it;
        ``get_distribution`` and ``predict_values`` call one extractor, as in SB3).

        :param obs: ``[B, layout.size]`` rows
        :param features_extractor: ignored with SB3's warning (the extractors are not shared)
        :return: ``(actor features, critic features)``
        """
        if features_extractor is not None:
            return super().extract_features(obs, features_extractor)
        pi, vf = self.pi_features_extractor, self.vf_features_extractor
        parts = self.layout.split(preprocess_obs(obs, self.observation_space, normalize_images=self.normalize_images))
        trimmed = trim_padding(parts) if pi.trims or vf.trims else parts
        return pi.forward_parts(trimmed if pi.trims else parts), vf.forward_parts(trimmed if vf.trims else parts)

    @contextlib.contextmanager
    def deferring_values(self) -> Generator[None, None, None]:
        """Within this context :meth:`forward` runs the actor only and returns NaN values: for
        an algorithm that computes the values of a whole rollout in one batched call afterwards
        (:class:`~gbsrl_sb3.algos.ppo.MAPPO`). Actions, log-probabilities and random draws are
        those of the full forward; ``predict_values`` and ``evaluate_actions`` are unchanged."""
        before, self._values_deferred = self._values_deferred, True
        try:
            yield
        finally:
            self._values_deferred = before

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """SB3's forward (actions, values, log-probabilities); the actor alone, with NaN values,
        inside :meth:`deferring_values`. Called without gradients (SB3's rollouts), it runs in
        ``torch.inference_mode`` and the actions and log-probabilities come from the numpy actor
        (:mod:`gbsrl_sb3.nn.numpy_actor`: the same function without torch's per-op cost, equal to
        float32 rounding), with torch's standard normal draws and torch's Gaussian formulas."""
        if th.is_grad_enabled():
            return self._forward(obs, deterministic)
        with th.inference_mode():
            return self._forward(obs, deterministic)

    def _forward(self, obs: th.Tensor, deterministic: bool) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        fast = None if th.is_grad_enabled() else self._numpy_forward(obs, deterministic)
        if fast is not None:
            actions, log_prob = fast
        elif not self._values_deferred:
            return super().forward(obs, deterministic)
        else:
            distribution = self.get_distribution(obs)
            actions = distribution.get_actions(deterministic=deterministic)
            log_prob = distribution.log_prob(actions)
        if self._values_deferred:
            values = th.full((len(actions), 1), float("nan"), device=actions.device)
        else:
            values = ActorCriticPolicy.predict_values(self, obs)  # SB3's values (not the known ones of single rows)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob

    def _numpy_forward(self, obs: th.Tensor, deterministic: bool) -> tuple[th.Tensor, th.Tensor] | None:
        """Actions and log-probabilities from :class:`~gbsrl_sb3.nn.numpy_actor.NumpyActor` (a copy
        of the weights, made again after every weight update) and torch's standard normal draws, or
        None where it does not apply (another distribution, a part it does not compute, a graph
        being captured, ``numpy_rollouts`` off)."""
        if not self.numpy_rollouts or type(self.action_dist) is not DiagGaussianDistribution or capturing_graph():
            return None
        if self._actor_params is None:  # listed once: walking the modules costs as much as the actor's numpy
            self._actor_params = [*self.pi_features_extractor.parameters(), *self.mlp_extractor.policy_net.parameters(),
                                  *self.action_net.parameters(), self.log_std]
        actor = self._numpy_actor.get(self._actor_params, lambda: NumpyActor.of(self))
        if actor is None:
            return None
        mean = actor.mean(np.asarray(obs.detach().cpu().numpy(), dtype=np.float32))
        if not np.isfinite(mean).all():
            raise ValueError(NON_FINITE)
        noise = None if deterministic else th.randn(mean.shape).numpy()  # the draws of torch's Normal.rsample
        actions, log_prob = actor.gaussian(mean, noise)
        return th.from_numpy(actions).to(obs.device), th.from_numpy(log_prob).to(obs.device)

    def _apply(self, *args: Any, **kwargs: Any) -> GraphActorCriticPolicy:
        """``nn.Module._apply`` (``to``, ``float``, ...), which may replace the parameters: list them again."""
        self._actor_params = None
        return super()._apply(*args, **kwargs)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Distribution:
        """SB3's Gaussian of the actions, its parameters checked once: torch's argument validation
        (three checks per call, each a host sync) is replaced by one test that the means are finite."""
        if type(self.action_dist) is not DiagGaussianDistribution:
            return super()._get_action_dist_from_latent(latent_pi)
        return self._gaussian(self.action_net(latent_pi))

    def _gaussian(self, mean: th.Tensor) -> Distribution:
        """SB3's diagonal Gaussian around ``mean`` (``[B, action_dim]``), whose entries must be finite."""
        if not bool(th.isfinite(mean).all()):
            raise ValueError(NON_FINITE)
        self.action_dist.distribution = Normal(mean, th.ones_like(mean) * self.log_std.exp(), validate_args=False)
        return self.action_dist

    @property
    def needs_whole_worlds(self) -> bool:
        """Whether the critic reads every batch as whole worlds (the GAT on nearest rows: a single
        row has no value of its own, see :class:`~gbsrl_sb3.nn.extractors.GraphCriticExtractor`)."""
        return self.vf_features_extractor.needs_whole_worlds

    def know_values(self, observations: np.ndarray, values: np.ndarray) -> None:
        """Remember the values of these rows, computed over their whole worlds, for single-row
        :meth:`predict_values` calls until the next call or :meth:`forget_values`. SB3's
        on-policy rollout bootstraps a truncated episode one row at a time; with
        :attr:`needs_whole_worlds` :class:`~gbsrl_sb3.algos.ppo.MAPPO` computes that world's values
        first, in one call, and hands them over here.

        :param observations: ``[B, layout.size]`` rows
        :param values: ``[B]`` their values
        """
        rows = np.asarray(observations, dtype=np.float32)
        self._known_values = {row.tobytes(): float(v) for row, v in zip(rows, np.asarray(values).ravel())}

    def forget_values(self) -> None:
        """Forget what :meth:`know_values` was given."""
        self._known_values = {}

    def predict_values(self, obs: th.Tensor) -> th.Tensor:
        """SB3's values; a single row that :meth:`know_values` was given reads its world's value."""
        if self._known_values and len(obs) == 1:
            value = self._known_values.get(obs.detach().cpu().numpy().astype(np.float32).tobytes())
            if value is not None:
                return th.full((1, 1), value, dtype=th.float32, device=obs.device)
        return super().predict_values(obs)

    def rows_per_world(self, observations: th.Tensor) -> int | None:
        """N when ``observations`` are whole worlds of N robots in robot order and the critic
        reads a world at once (the GAT: once per world, not once per robot); None otherwise.
        :class:`~gbsrl_sb3.algos.ppo.MAPPO` then samples minibatches of whole world-steps.

        :param observations: ``[B, layout.size]`` rows, e.g. the env's last observation
        :return: N or None (see :func:`~gbsrl_sb3.nn.extractors.rows_per_world`)
        """
        return self.vf_features_extractor.rows_per_world(observations)

    def extra_repr(self) -> str:
        return (
            f"actor={self.actor_kind!r}, critic={self.critic_kind!r}, n_max={self.layout.n_max}, "
            f"n_beams={self.layout.n_beams}, d_model={self.d_model}, n_heads={self.n_heads}, gat_layers={self.gat_layers}, "
            f"critic_graph={self.critic_graph!r}, gat_version={self.gat_version}, value_norm={self.value_norm!r}"
        )
