"""MADDPG, MATD3 and MASAC on the shared-parameter vector env, as SB3 off-policy algorithms.

Papers:
    - MADDPG: Lowe et al. 2017, "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive
      Environments" (centralised critic ``Q_i(x, a_1 .. a_N)``, decentralised actors ``mu_i(o_i)``).
    - MATD3: Ackermann et al. 2019, "Reducing Overestimation Bias in Multi-Agent Domains Using
      Double Centralized Critics" (MADDPG with TD3's twin critics, delayed actor updates and
      target policy smoothing, Fujimoto et al. 2018, "Addressing Function Approximation Error in
      Actor-Critic Methods").
    - MASAC: SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications", with
      automatic entropy tuning) with the same centralised joint-action critics, as MASAC is used
      in MARL benchmarks.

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

MADDPG is (1)-(3) with one critic, no target noise and an actor update every step, as SB3's
DDPG relates to TD3.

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

from typing import Any, ClassVar, NamedTuple, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import TD3Policy
from torch import nn
from torch.nn import functional as F

from gbsrl_sb3.algos.replay import WorldReplayBuffer, WorldReplaySamples
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.joint_critic import JointCritic, ego_joint_actions
from gbsrl_sb3.nn.policies import GraphActorExtractor, resolve_layout

DEFAULT_NET_ARCH: dict[str, list[int]] = {"pi": [64], "qf": [64, 64]}
"""MADDPG's networks: two hidden ReLU layers of 64 for the actor (the MLP actor's own layer of
``2 * d_model = 64``, then ``pi``) and for the critic (``qf``)."""


# --- policies ------------------------------------------------------------------------------
def _actor_extractor_kwargs(layout: ObsLayout, actor: str, d_model: int, n_heads: int, local_layers: int,
                            activation_fn: type[nn.Module]) -> dict[str, Any]:
    """Keyword arguments of the decentralised actor's :class:`~gbsrl_sb3.nn.policies.GraphActorExtractor`."""
    return dict(layout=layout, actor=actor, d_model=d_model, n_heads=n_heads,
                local_layers=local_layers, activation_fn=activation_fn)


class _JointCriticPolicy:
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


class MATD3Policy(_JointCriticPolicy, TD3Policy):
    """Deterministic decentralised actor and centralised joint-action critic(s) of MADDPG / MATD3.

    Actor: :class:`~gbsrl_sb3.nn.policies.GraphActorExtractor` (the ego and the slots within
    ``R_c`` only; ``actor="mlp"`` as in the papers, ``"attention"`` possible), then
    ``net_arch["pi"]`` and a tanh output. Critic: :class:`~gbsrl_sb3.nn.joint_critic.JointCritic`
    with ``net_arch["qf"]``. Activation ``activation_fn`` everywhere.

    :param observation_space: a flat Box of ObsLayout rows
    :param action_space: one robot's action space
    :param lr_schedule: learning rate schedule
    :param net_arch: SB3 format, a list for both or ``dict(pi=[...], qf=[...])`` (default :data:`DEFAULT_NET_ARCH`)
    :param activation_fn: activation class
    :param layout: the observation layout; None recovers it from the space's size and ``n_beams``
    :param n_beams: LiDAR beams per robot, when ``layout`` is None (default 36)
    :param actor: ``"mlp"`` or ``"attention"``
    :param d_model: the actor extractor's output is ``2 * d_model`` wide
    :param n_heads: attention heads (``actor="attention"``)
    :param local_layers: Linear layers of ``z_local`` (``actor="attention"``)
    :param normalize_images: unused (rows, not images), SB3's argument
    :param optimizer_class: optimizer class
    :param optimizer_kwargs: optimizer keyword arguments, without the learning rate
    :param n_critics: 2 (MATD3) or 1 (MADDPG)
    :param share_features_extractor: must be False
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        *,
        layout: ObsLayout | None = None,
        n_beams: int | None = None,
        actor: str = "mlp",
        d_model: int = 32,
        n_heads: int = 4,
        local_layers: int = 1,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
    ) -> None:
        extractor = self._graph_init(observation_space, layout, n_beams, actor, d_model, n_heads, local_layers,
                                     activation_fn, share_features_extractor)
        super().__init__(observation_space, action_space, lr_schedule, DEFAULT_NET_ARCH if net_arch is None else net_arch,
                         activation_fn, GraphActorExtractor, extractor, normalize_images, optimizer_class,
                         optimizer_kwargs, n_critics, False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return self._graph_parameters(super()._get_constructor_parameters())


class MASACPolicy(_JointCriticPolicy, SACPolicy):
    """Squashed-Gaussian decentralised actor and twin centralised joint-action critics of MASAC.

    The actor and critic are as in :class:`MATD3Policy`; the actor's head is SB3's SAC head
    (mean and log-std, tanh squashing).

    :param observation_space: a flat Box of ObsLayout rows
    :param action_space: one robot's action space
    :param lr_schedule: learning rate schedule
    :param net_arch: SB3 format, a list for both or ``dict(pi=[...], qf=[...])`` (default :data:`DEFAULT_NET_ARCH`)
    :param activation_fn: activation class
    :param use_sde: must be False (SB3 passes it)
    :param log_std_init: initial log-std (SB3's, used with gSDE only)
    :param layout: the observation layout; None recovers it from the space's size and ``n_beams``
    :param n_beams: LiDAR beams per robot, when ``layout`` is None (default 36)
    :param actor: ``"mlp"`` or ``"attention"``
    :param d_model: the actor extractor's output is ``2 * d_model`` wide
    :param n_heads: attention heads (``actor="attention"``)
    :param local_layers: Linear layers of ``z_local`` (``actor="attention"``)
    :param normalize_images: unused (rows, not images), SB3's argument
    :param optimizer_class: optimizer class
    :param optimizer_kwargs: optimizer keyword arguments, without the learning rate
    :param n_critics: number of critics (2)
    :param share_features_extractor: must be False
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        use_sde: bool = False,
        log_std_init: float = -3,
        *,
        layout: ObsLayout | None = None,
        n_beams: int | None = None,
        actor: str = "mlp",
        d_model: int = 32,
        n_heads: int = 4,
        local_layers: int = 1,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
    ) -> None:
        if use_sde:
            raise ValueError("MASACPolicy: gSDE (use_sde=True) is not supported")
        extractor = self._graph_init(observation_space, layout, n_beams, actor, d_model, n_heads, local_layers,
                                     activation_fn, share_features_extractor)
        super().__init__(observation_space, action_space, lr_schedule, DEFAULT_NET_ARCH if net_arch is None else net_arch,
                         activation_fn, False, log_std_init, False, 2.0, GraphActorExtractor, extractor,
                         normalize_images, optimizer_class, optimizer_kwargs, n_critics, False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return self._graph_parameters(super()._get_constructor_parameters())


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


class _WorldOffPolicy:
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


def _min_q(qs: tuple[th.Tensor, ...]) -> th.Tensor:
    """``min_k Q_k``: ``[M, 1]`` from ``n_critics`` tensors ``[M, 1]``."""
    return th.cat(qs, dim=1).min(dim=1, keepdim=True).values


# --- MATD3 / MADDPG --------------------------------------------------------------------------
SelfMATD3 = TypeVar("SelfMATD3", bound="MATD3")


class MATD3(_WorldOffPolicy, TD3):
    """MATD3 (Ackermann et al. 2019): MADDPG with twin centralised critics, delayed actor updates
    and target policy smoothing, eq. (1)-(3) of :mod:`gbsrl_sb3.algos.offpolicy`.

    Hyperparameters are SB3's TD3's; ``batch_size`` counts world transitions (``batch_size * N``
    ego rows per gradient step), ``buffer_size`` agent-steps.

    :param policy: :class:`MATD3Policy` (or ``"MlpPolicy"``, the same)
    :param env: the shared-parameter vector env (rows world by world)
    :param learning_rate: learning rate of actor and critics (or a schedule)
    :param buffer_size: replay capacity in agent-steps (rows)
    :param learning_starts: agent-steps of uniform random actions before learning
    :param batch_size: world transitions per gradient step
    :param tau: Polyak coefficient of the target networks
    :param gamma: discount factor
    :param train_freq: update every ``train_freq`` vector-env steps (or ``(n, "step")``)
    :param gradient_steps: gradient steps per update (-1: as many as vector-env steps collected)
    :param action_noise: exploration noise added to the actor's actions
    :param replay_buffer_class: a :class:`WorldReplayBuffer` subclass (default :class:`WorldReplayBuffer`)
    :param replay_buffer_kwargs: its keyword arguments (``layout`` is filled in; ``n_agents`` optional)
    :param policy_delay: critic updates per actor and target update
    :param target_policy_noise: std of the target policy smoothing noise
    :param target_noise_clip: clip of that noise
    :param stats_window_size: episodes of the rollout statistics
    :param tensorboard_log: tensorboard log dir
    :param policy_kwargs: keyword arguments of the policy
    :param verbose: verbosity level
    :param seed: random seed
    :param device: torch device
    :param _init_setup_model: build the networks now
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MATD3Policy}
    policy: MATD3Policy

    def __init__(
        self,
        policy: str | type[MATD3Policy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[WorldReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(policy, env, learning_rate, buffer_size, learning_starts, batch_size, tau, gamma, train_freq,
                         gradient_steps, action_noise, replay_buffer_class, replay_buffer_kwargs,
                         optimize_memory_usage=False, n_steps=1, policy_delay=policy_delay,
                         target_policy_noise=target_policy_noise, target_noise_clip=target_noise_clip,
                         stats_window_size=stats_window_size, tensorboard_log=tensorboard_log,
                         policy_kwargs=policy_kwargs, verbose=verbose, seed=seed, device=device,
                         _init_setup_model=_init_setup_model)

    def _setup_model(self) -> None:
        self._setup_world_replay()
        super()._setup_model()

    def _target_q(self, batch: EgoBatch, shape: tuple[int, int]) -> th.Tensor:
        """Eq. (1): ``r_i + gamma (1 - d) min_k Q'_k(x'_i, a'_1 .. a'_N)``, every robot's target
        action from the target actor on its own next row, plus clipped noise.

        :param batch: the ego rows
        :param shape: ``(B, N)``
        :return: ``[B N, 1]``
        """
        next_a = self.actor_target(batch.next_obs)  # [B N, A]
        if self.target_policy_noise > 0:
            noise = th.randn_like(next_a).mul_(self.target_policy_noise)
            next_a = (next_a + noise.clamp(-self.target_noise_clip, self.target_noise_clip)).clamp(-1, 1)
        next_joint = self._joint(next_a, batch.next_active, shape)  # [B N, n_max, A]
        next_q = _min_q(self.critic_target(batch.next_obs, next_joint))  # [B N, 1]
        return batch.rewards + (1 - batch.dones) * self.gamma * next_q

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """``gradient_steps`` critic updates of eq. (2), an actor update of eq. (3) and Polyak
        target updates every ``policy_delay`` of them.

        :param gradient_steps: number of critic updates
        :param batch_size: world transitions per update
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = self._ego_batch(batch_size)
            shape = (batch_size, batch.obs.shape[0] // batch_size)
            with th.no_grad():
                target_q = self._target_q(batch, shape)  # [B N, 1]
            current_q = self.critic(batch.obs, batch.joint)
            critic_loss = sum(F.mse_loss(q, target_q) for q in current_q)  # eq. (2)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if self._n_updates % self.policy_delay == 0:
                joint_pi = self._with_own_action(batch.joint, self.actor(batch.obs))  # (mu(o_i), a_-i)
                actor_loss = -masked_mean(self.critic.q1_forward(batch.obs, joint_pi), batch.active)  # eq. (3)
                actor_losses.append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
                polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
                polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))

    def learn(self: SelfMATD3, total_timesteps: int, callback: MaybeCallback = None, log_interval: int = 4,
              tb_log_name: str | None = None, reset_num_timesteps: bool = True, progress_bar: bool = False) -> SelfMATD3:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name or type(self).__name__,
                             reset_num_timesteps, progress_bar)


class MADDPG(MATD3):
    """MADDPG (Lowe et al. 2017): one centralised critic ``Q(x_i, a_1 .. a_N)``, an actor update
    every critic update, no target policy smoothing (MATD3 with ``n_critics=1``,
    ``policy_delay=1``, no target noise, as SB3's DDPG relates to TD3).

    :param policy: :class:`MATD3Policy` (or ``"MlpPolicy"``); ``n_critics`` defaults to 1
    :param env: the shared-parameter vector env (rows world by world)
    :param learning_rate: learning rate of actor and critic (or a schedule)
    :param buffer_size: replay capacity in agent-steps (rows)
    :param learning_starts: agent-steps of uniform random actions before learning
    :param batch_size: world transitions per gradient step
    :param tau: Polyak coefficient of the target networks
    :param gamma: discount factor
    :param train_freq: update every ``train_freq`` vector-env steps (or ``(n, "step")``)
    :param gradient_steps: gradient steps per update (-1: as many as vector-env steps collected)
    :param action_noise: exploration noise added to the actor's actions
    :param replay_buffer_class: a :class:`WorldReplayBuffer` subclass (default :class:`WorldReplayBuffer`)
    :param replay_buffer_kwargs: its keyword arguments
    :param stats_window_size: episodes of the rollout statistics
    :param tensorboard_log: tensorboard log dir
    :param policy_kwargs: keyword arguments of the policy
    :param verbose: verbosity level
    :param seed: random seed
    :param device: torch device
    :param _init_setup_model: build the networks now
    """

    def __init__(
        self,
        policy: str | type[MATD3Policy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[WorldReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(policy, env, learning_rate, buffer_size, learning_starts, batch_size, tau, gamma, train_freq,
                         gradient_steps, action_noise, replay_buffer_class, replay_buffer_kwargs, policy_delay=1,
                         target_policy_noise=0.0, target_noise_clip=0.0, stats_window_size=stats_window_size,
                         tensorboard_log=tensorboard_log, policy_kwargs=policy_kwargs, verbose=verbose, seed=seed,
                         device=device, _init_setup_model=False)
        self.policy_kwargs.setdefault("n_critics", 1)
        if _init_setup_model:
            self._setup_model()


# --- MASAC -----------------------------------------------------------------------------------
SelfMASAC = TypeVar("SelfMASAC", bound="MASAC")


class MASAC(_WorldOffPolicy, SAC):
    """MASAC: SAC with twin centralised joint-action critics and decentralised squashed-Gaussian
    actors, eq. (4)-(5) of :mod:`gbsrl_sb3.algos.offpolicy`, SB3's automatic entropy tuning
    (``ent_coef="auto"``, target entropy ``-dim(A)`` per robot).

    :param policy: :class:`MASACPolicy` (or ``"MlpPolicy"``, the same)
    :param env: the shared-parameter vector env (rows world by world)
    :param learning_rate: learning rate of actor, critics and entropy coefficient (or a schedule)
    :param buffer_size: replay capacity in agent-steps (rows)
    :param learning_starts: agent-steps of uniform random actions before learning
    :param batch_size: world transitions per gradient step
    :param tau: Polyak coefficient of the target critics
    :param gamma: discount factor
    :param train_freq: update every ``train_freq`` vector-env steps (or ``(n, "step")``)
    :param gradient_steps: gradient steps per update (-1: as many as vector-env steps collected)
    :param action_noise: extra exploration noise (usually None)
    :param replay_buffer_class: a :class:`WorldReplayBuffer` subclass (default :class:`WorldReplayBuffer`)
    :param replay_buffer_kwargs: its keyword arguments
    :param ent_coef: entropy coefficient alpha, or ``"auto"`` / ``"auto_<init>"`` to learn it
    :param target_update_interval: gradient steps between target updates
    :param target_entropy: target entropy of the automatic tuning (``"auto"``: ``-dim(A)``)
    :param stats_window_size: episodes of the rollout statistics
    :param tensorboard_log: tensorboard log dir
    :param policy_kwargs: keyword arguments of the policy
    :param verbose: verbosity level
    :param seed: random seed
    :param device: torch device
    :param _init_setup_model: build the networks now
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MASACPolicy}
    policy: MASACPolicy

    def __init__(
        self,
        policy: str | type[MASACPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[WorldReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        ent_coef: str | float = "auto",
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(policy, env, learning_rate, buffer_size, learning_starts, batch_size, tau, gamma, train_freq,
                         gradient_steps, action_noise, replay_buffer_class, replay_buffer_kwargs,
                         optimize_memory_usage=False, n_steps=1, ent_coef=ent_coef,
                         target_update_interval=target_update_interval, target_entropy=target_entropy,
                         use_sde=False, stats_window_size=stats_window_size, tensorboard_log=tensorboard_log,
                         policy_kwargs=policy_kwargs, verbose=verbose, seed=seed, device=device,
                         _init_setup_model=_init_setup_model)

    def _setup_model(self) -> None:
        self._setup_world_replay()
        super()._setup_model()

    def _ent_coef(self, log_prob: th.Tensor, active: th.Tensor) -> tuple[th.Tensor, th.Tensor | None]:
        """alpha, and its loss when it is learnt (SB3's, averaged over the active egos).

        :param log_prob: ``[M, 1]`` log pi of the egos' sampled actions
        :param active: ``[M, 1]``
        :return: ``(alpha, loss or None)``
        """
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return self.ent_coef_tensor, None
        loss = -masked_mean(self.log_ent_coef * (log_prob + self.target_entropy).detach(), active)
        return th.exp(self.log_ent_coef.detach()), loss

    def _target_q(self, batch: EgoBatch, shape: tuple[int, int], ent_coef: th.Tensor) -> th.Tensor:
        """Eq. (4): every robot's next action sampled from the policy on its own next row, the
        ego's entropy bonus (zero where its next action will be ignored).

        :param batch: the ego rows
        :param shape: ``(B, N)``
        :param ent_coef: alpha
        :return: ``[B N, 1]``
        """
        next_a, next_log_prob = self.actor.action_log_prob(batch.next_obs)  # [B N, A], [B N]
        next_joint = self._joint(next_a, batch.next_active, shape)  # [B N, n_max, A]
        next_q = _min_q(self.critic_target(batch.next_obs, next_joint))  # [B N, 1]
        next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1) * batch.next_active
        return batch.rewards + (1 - batch.dones) * self.gamma * next_q

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """``gradient_steps`` updates of the entropy coefficient, the critics (eq. 4) and the
        actor (eq. 5), with Polyak target updates every ``target_update_interval``.

        :param gradient_steps: number of updates
        :param batch_size: world transitions per update
        """
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        ent_coef_losses, ent_coefs, actor_losses, critic_losses = [], [], [], []
        for gradient_step in range(gradient_steps):
            batch = self._ego_batch(batch_size)
            shape = (batch_size, batch.obs.shape[0] // batch_size)
            actions_pi, log_prob = self.actor.action_log_prob(batch.obs)  # [B N, A], [B N]
            log_prob = log_prob.reshape(-1, 1)
            ent_coef, ent_coef_loss = self._ent_coef(log_prob, batch.active)
            ent_coefs.append(ent_coef.item())
            if ent_coef_loss is not None:
                ent_coef_losses.append(ent_coef_loss.item())
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()

            with th.no_grad():
                target_q = self._target_q(batch, shape, ent_coef)  # [B N, 1]
            current_q = self.critic(batch.obs, batch.joint)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            min_q_pi = _min_q(self.critic(batch.obs, self._with_own_action(batch.joint, actions_pi)))  # (a~_i, a_-i)
            actor_loss = masked_mean(ent_coef * log_prob - min_q_pi, batch.active)  # eq. (5)
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if ent_coef_losses:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))

    def learn(self: SelfMASAC, total_timesteps: int, callback: MaybeCallback = None, log_interval: int = 4,
              tb_log_name: str | None = None, reset_num_timesteps: bool = True, progress_bar: bool = False) -> SelfMASAC:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name or type(self).__name__,
                             reset_num_timesteps, progress_bar)


__all__ = ["MADDPG", "MASAC", "MATD3", "EgoBatch", "MASACPolicy", "MATD3Policy", "masked_mean"]
