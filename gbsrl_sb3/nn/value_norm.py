"""Value normalisation of MAPPO (Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative
Multi-Agent Games"), with PopArt's output-preserving update as an option (van Hasselt et al. 2016,
"Learning values across many orders of magnitude").

The value head predicts a *normalised* value ``v``; the policy hands out ``V = mu + sigma * v``
(de-normalised), so SB3's rollout, GAE and bootstrapping see values in return units and need no
change. The algorithm (:class:`gbsrl_sb3.algos.ppo.MAPPO`) updates the running statistics of the
returns before each training phase and scales the value loss by ``1 / sigma^2``, i.e. it regresses
``v`` on the normalised returns ``(R - mu) / sigma``.

This is not reward scaling: SB3's ``VecNormalize(norm_reward=True)`` (the config key
``scale_reward``) divides the *rewards* by a running std of the discounted return.
"""

from __future__ import annotations

import torch as th
from torch import nn

VALUE_NORMS = (None, "running", "popart")
"""Values of ``value_norm``: none, MAPPO's running mean / std (ValueNorm), or that plus PopArt's
rescaling of the value head so its de-normalised outputs do not jump when the statistics move."""


class ValueNorm(nn.Module):
    """Debiased exponential running mean and variance of the value targets.

    .. math::
        \\hat\\mu = \\frac{m_1}{d}, \\quad \\hat\\sigma^2 = \\max\\Big(\\frac{m_2}{d} - \\hat\\mu^2, \\epsilon\\Big), \\quad
        m_k \\leftarrow \\beta m_k + (1 - \\beta) \\overline{R^k}, \\quad d \\leftarrow \\beta d + (1 - \\beta)

    Before the first update ``mu = 0`` and ``sigma = 1`` (the identity). The statistics are
    buffers: they are saved and loaded with the policy.

    :param beta: weight of the old statistics at each update (one update per PPO training phase)
    :param min_var: lower bound of the variance
    """

    def __init__(self, beta: float = 0.99, min_var: float = 1e-4) -> None:
        super().__init__()
        if not 0.0 <= beta < 1.0:
            raise ValueError(f"ValueNorm: beta must be in [0, 1), got {beta!r}")
        self.beta, self.min_var = beta, min_var
        self.register_buffer("m1", th.zeros((), dtype=th.float64))
        self.register_buffer("m2", th.zeros((), dtype=th.float64))
        self.register_buffer("debias", th.zeros((), dtype=th.float64))

    def stats(self) -> tuple[th.Tensor, th.Tensor]:
        """:return: ``(mu, sigma)`` as float32 scalars"""
        if self.debias <= 0:
            return th.zeros((), device=self.m1.device), th.ones((), device=self.m1.device)
        mean = self.m1 / self.debias
        var = (self.m2 / self.debias - mean**2).clamp(min=self.min_var)
        return mean.float(), var.sqrt().float()

    @th.no_grad()
    def update(self, targets: th.Tensor) -> None:
        """Fold a batch of value targets into the statistics.

        :param targets: returns, any shape
        """
        x = targets.detach().double().flatten()
        self.m1.mul_(self.beta).add_((1 - self.beta) * x.mean())
        self.m2.mul_(self.beta).add_((1 - self.beta) * (x**2).mean())
        self.debias.mul_(self.beta).add_(1 - self.beta)

    def extra_repr(self) -> str:
        mu, sigma = self.stats()
        return f"beta={self.beta}, mu={mu.item():.4g}, sigma={sigma.item():.4g}"


class NormalisedValueHead(nn.Module):
    """SB3's linear ``value_net`` predicting normalised values, returning de-normalised ones.

    :param linear: the value head, ``Linear(latent_dim_vf, 1)``
    :param preserve_outputs: PopArt: when the statistics move from ``(mu, sigma)`` to
        ``(mu', sigma')``, rescale ``w' = w sigma / sigma'``, ``b' = (sigma b + mu - mu') / sigma'``
        so that ``V(s)`` is unchanged by the update
    :param beta: see :class:`ValueNorm`
    """

    def __init__(self, linear: nn.Linear, preserve_outputs: bool = False, beta: float = 0.99) -> None:
        super().__init__()
        self.linear, self.preserve_outputs = linear, preserve_outputs
        self.norm = ValueNorm(beta)

    def forward(self, latent: th.Tensor) -> th.Tensor:
        """
        :param latent: ``[B, latent_dim_vf]``
        :return: ``[B, 1]`` values in return units
        """
        mu, sigma = self.norm.stats()
        return self.linear(latent) * sigma + mu

    @th.no_grad()
    def update(self, targets: th.Tensor) -> None:
        """Update the statistics with a batch of value targets (and, for PopArt, the head).

        :param targets: returns in return units
        """
        mu, sigma = self.norm.stats()
        self.norm.update(targets)
        if self.preserve_outputs:
            mu_new, sigma_new = self.norm.stats()
            self.linear.weight.mul_(sigma / sigma_new)
            self.linear.bias.mul_(sigma).add_(mu - mu_new).div_(sigma_new)

    def scale(self) -> th.Tensor:
        """:return: sigma, the scale of the value targets"""
        return self.norm.stats()[1]
