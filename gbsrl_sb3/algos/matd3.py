"""MATD3 and MADDPG on the shared-parameter vector env, as SB3's TD3 and DDPG: decentralised
deterministic actors, centralised joint-action critics, world-level replay.

MADDPG is MATD3 with its tricks off (one critic, an actor update every critic update, no target
policy smoothing), as SB3's DDPG is TD3's; the losses are eq. (1)-(3) of
:mod:`gbsrl_sb3.algos.offpolicy`, which holds what both share with MASAC.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.td3.policies import TD3Policy
from torch import nn
from torch.nn import functional as F

from gbsrl_sb3.algos.offpolicy import DEFAULT_NET_ARCH, EgoBatch, JointCriticPolicy, WorldOffPolicy, masked_mean, min_q
from gbsrl_sb3.algos.replay import WorldReplayBuffer
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.extractors import GraphActorExtractor


class MATD3Policy(JointCriticPolicy, TD3Policy):
    """Deterministic decentralised actor and centralised joint-action critic(s) of MADDPG / MATD3.

    Actor: :class:`~gbsrl_sb3.nn.extractors.GraphActorExtractor` (the ego and the slots within
    ``R_c`` only; ``actor="mlp"`` as in the papers, ``"attention"`` possible), then
    ``net_arch["pi"]`` and a tanh output. Critic: :class:`~gbsrl_sb3.nn.joint_critic.JointCritic`
    with ``net_arch["qf"]``. Activation ``activation_fn`` everywhere.

    :param observation_space: a flat Box of ObsLayout rows
    :param action_space: one robot's action space
    :param lr_schedule: learning rate schedule
    :param net_arch: SB3 format, a list for both or ``dict(pi=[...], qf=[...])``
        (default :data:`~gbsrl_sb3.algos.offpolicy.DEFAULT_NET_ARCH`)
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


# --- the algorithms ------------------------------------------------------------------------
SelfMATD3 = TypeVar("SelfMATD3", bound="MATD3")


class MATD3(WorldOffPolicy, TD3):
    """MATD3: MADDPG with TD3's twin centralised critics, delayed actor updates and target policy
    smoothing, eq. (1)-(3) of :mod:`gbsrl_sb3.algos.offpolicy`.

    Paper: Ackermann et al. 2019, "Reducing Overestimation Bias in Multi-Agent Domains Using
    Double Centralized Critics"; TD3: Fujimoto et al. 2018, "Addressing Function Approximation
    Error in Actor-Critic Methods".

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
        next_q = min_q(self.critic_target(batch.next_obs, next_joint))  # [B N, 1]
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
    """MADDPG: one centralised critic ``Q(x_i, a_1 .. a_N)``, an actor update every critic update,
    no target policy smoothing (MATD3 with ``n_critics=1``, ``policy_delay=1``, no target noise,
    as SB3's DDPG relates to TD3).

    Paper: Lowe et al. 2017, "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive
    Environments" (centralised critic ``Q_i(x, a_1 .. a_N)``, decentralised actors ``mu_i(o_i)``).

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


__all__ = ["MADDPG", "MATD3", "MATD3Policy"]
