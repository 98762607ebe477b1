"""MASAC on the shared-parameter vector env, as SB3's SAC: decentralised squashed-Gaussian actors,
twin centralised joint-action critics, world-level replay, automatic entropy tuning.

The losses are eq. (2), (4) and (5) of :mod:`gbsrl_sb3.algos.offpolicy`, which holds what MASAC
shares with MATD3 and MADDPG.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import SACPolicy
from torch import nn
from torch.nn import functional as F

from gbsrl_sb3.algos.offpolicy import DEFAULT_NET_ARCH, EgoBatch, JointCriticPolicy, WorldOffPolicy, masked_mean, min_q
from gbsrl_sb3.algos.replay import WorldReplayBuffer
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.extractors import GraphActorExtractor


class MASACPolicy(JointCriticPolicy, SACPolicy):
    """Squashed-Gaussian decentralised actor and twin centralised joint-action critics of MASAC.

    The actor and critic are as in :class:`~gbsrl_sb3.algos.matd3.MATD3Policy`; the actor's head
    is SB3's SAC head (mean and log-std, tanh squashing).

    :param observation_space: a flat Box of ObsLayout rows
    :param action_space: one robot's action space
    :param lr_schedule: learning rate schedule
    :param net_arch: SB3 format, a list for both or ``dict(pi=[...], qf=[...])``
        (default :data:`~gbsrl_sb3.algos.offpolicy.DEFAULT_NET_ARCH`)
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


# --- the algorithm -------------------------------------------------------------------------
SelfMASAC = TypeVar("SelfMASAC", bound="MASAC")


class MASAC(WorldOffPolicy, SAC):
    """MASAC: SAC with twin centralised joint-action critics and decentralised squashed-Gaussian
    actors, eq. (4)-(5) of :mod:`gbsrl_sb3.algos.offpolicy`, SB3's automatic entropy tuning
    (``ent_coef="auto"``, target entropy ``-dim(A)`` per robot), as MASAC is used in MARL
    benchmarks.

    Paper: SAC, Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications" (with
    automatic entropy tuning); the critics are MADDPG's centralised ones (Lowe et al. 2017).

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
        next_q = min_q(self.critic_target(batch.next_obs, next_joint))  # [B N, 1]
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

            min_q_pi = min_q(self.critic(batch.obs, self._with_own_action(batch.joint, actions_pi)))  # (a~_i, a_-i)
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


__all__ = ["MASAC", "MASACPolicy"]
