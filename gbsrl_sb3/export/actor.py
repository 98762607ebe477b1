"""The deterministic actor of an SB3 policy as one torch module: rows -> what ``predict`` returns.

SB3's ``policy.predict(obs, deterministic=True)`` is ``_predict`` (the network) followed by numpy
post-processing (``BasePolicy.predict``): with ``squash_output`` the action is rescaled from
[-1, 1] to the action space (``low + 0.5 (a + 1) (high - low)``), otherwise it is clipped to it.
:class:`DeterministicActor` puts both into one traceable ``forward``, with the same float32
operations in the same order, for the policy families below:

* ``ActorCriticPolicy`` (PPO, :class:`gbsrl_sb3.algos.ppo.MAPPO`, its
  :class:`~gbsrl_sb3.nn.policies.GraphActorCriticPolicy`) with a diagonal Gaussian: the mean,
  ``action_net(mlp_extractor.forward_actor(pi_features_extractor(obs)))``, then clipped;
* ``TD3Policy`` (TD3, DDPG, MATD3, MADDPG: :class:`~gbsrl_sb3.algos.matd3.MATD3Policy`): the
  actor's tanh output, then rescaled;
* ``SACPolicy`` (SAC, MASAC: :class:`~gbsrl_sb3.algos.masac.MASACPolicy`): ``tanh`` of the
  Gaussian mean, then rescaled.

gSDE (``use_sde=True``) and non-Box action spaces are not supported.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

SUPPORTED = ("ActorCriticPolicy (PPO / MAPPO, diagonal Gaussian)", "TD3Policy (TD3 / DDPG / MATD3 / MADDPG)",
             "SACPolicy (SAC / MASAC)")
"""The policy families :class:`DeterministicActor` exports."""


def _network(policy: BasePolicy) -> Any:
    """``obs -> raw action`` of ``policy._predict(obs, deterministic=True)``, or a TypeError."""
    who = type(policy).__name__
    if getattr(policy, "use_sde", False):
        raise TypeError(f"{who}: gSDE policies (use_sde=True) are not supported by the export")
    if isinstance(policy, ActorCriticPolicy):
        if type(policy.action_dist) is not DiagGaussianDistribution:
            raise TypeError(f"{who}: only diagonal Gaussian action distributions are exported, got "
                            f"{type(policy.action_dist).__name__}")

        def forward(obs: th.Tensor) -> th.Tensor:
            features = policy.pi_features_extractor(obs)
            return policy.action_net(policy.mlp_extractor.forward_actor(features))  # the Gaussian's mode

        return forward
    if isinstance(policy, TD3Policy):
        actor = policy.actor

        def forward(obs: th.Tensor) -> th.Tensor:
            return actor.mu(actor.features_extractor(obs))  # tanh output

        return forward
    if isinstance(policy, SACPolicy):
        actor = policy.actor

        def forward(obs: th.Tensor) -> th.Tensor:
            return th.tanh(actor.mu(actor.latent_pi(actor.features_extractor(obs))))  # the squashed Gaussian's mode

        return forward
    raise TypeError(f"{who}: cannot export this policy; supported: {'; '.join(SUPPORTED)}")


class DeterministicActor(nn.Module):
    """``forward(obs [B, obs_dim]) -> [B, action_dim]``: ``policy.predict(obs, deterministic=True)``
    as one module (network and SB3's post-processing).

    :param policy: a trained SB3 policy (``model.policy``) with a Box action space, on the CPU
    """

    def __init__(self, policy: BasePolicy) -> None:
        super().__init__()
        space = policy.action_space
        if not isinstance(space, spaces.Box):
            raise TypeError(f"{type(policy).__name__}: only Box action spaces are exported, got {space}")
        self.policy = policy  # registers its parameters (the module is only traced, never trained)
        self._net = _network(policy)
        self.squash = bool(policy.squash_output)
        self.register_buffer("low", th.as_tensor(space.low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(space.high, dtype=th.float32))
        self.action_dim = int(space.shape[0])

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """
        :param obs: ``[B, obs_dim]`` float32 rows
        :return: ``[B, action_dim]`` the actions ``predict`` returns
        """
        a = self._net(obs).reshape(-1, self.action_dim)  # [B, A]
        if self.squash:  # BasePolicy.unscale_action
            return self.low + (0.5 * (a + 1.0) * (self.high - self.low))
        return th.minimum(th.maximum(a, self.low), self.high)  # np.clip(a, low, high)
