"""MAPPO's rollout buffer: SB3's :class:`~stable_baselines3.common.buffers.RolloutBuffer` with
an active mask, minibatches of whole world-steps and the rollout's values computed in one pass.

- **Active mask.** ``active [n_steps, n_envs]``: 1 where the robot could act at that step, 0
  where it had arrived (:mod:`gbsrl_sb3.algos.active`); :class:`~gbsrl_sb3.algos.ppo.MAPPO`
  hands it over just before SB3 calls :meth:`ActiveRolloutBuffer.add`, and leaves the inactive
  rows out of its losses.
- **Whole world-steps.** With :attr:`ActiveRolloutBuffer.world_size` set,
  :meth:`ActiveRolloutBuffer.get` permutes (world, step) pairs instead of rows and hands each out
  as its N rows in robot order, so that a critic that reads a whole world at once (the GAT) runs
  once per world.
- **Deferred values.** With :attr:`ActiveRolloutBuffer.value_fn` set, the values of every stored
  observation are computed in a few large calls just before GAE, instead of at every step.
- **Executed actions.** Rows handed over in :attr:`ActiveRolloutBuffer.pending_executed` store the
  action the env executed instead of the policy's (``replaced [n_steps, n_envs]``); with
  :attr:`ActiveRolloutBuffer.log_prob_fn` set, their log-probabilities under the rollout's policy
  are computed in a few large calls just before GAE.

Without any of them set the buffer samples as SB3's.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.vec_env import VecNormalize


class ActiveRolloutBufferSamples(NamedTuple):
    """SB3's ``RolloutBufferSamples`` plus the active mask."""

    observations: th.Tensor
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    active: th.Tensor
    """``[B]`` 1.0 where the robot could act at that step, 0.0 where it had arrived."""


class ActiveRolloutBuffer(RolloutBuffer):
    """SB3's rollout buffer with one more array, ``active [n_steps, n_envs]``.

    :meth:`add` stores :attr:`pending_active` (set by :class:`~gbsrl_sb3.algos.ppo.MAPPO` just
    before SB3 calls ``add``), or all ones when nobody set it (the buffer then behaves as SB3's).
    """

    active: np.ndarray
    world_size: int | None = None
    """Robots per world when the env's rows are whole worlds in robot order (set by
    :class:`~gbsrl_sb3.algos.ppo.MAPPO`)."""
    value_fn: Any = None
    """``value_fn(observations [n_steps * n_envs, ...]) -> values [n_steps * n_envs]``: set by
    :class:`~gbsrl_sb3.algos.ppo.MAPPO` while the rollout's values are deferred;
    :meth:`compute_returns_and_advantage` then fills :attr:`values` with it first."""
    log_prob_fn: Any = None
    """``log_prob_fn(observations [B, ...], actions [B, ...]) -> [B]``: set by
    :class:`~gbsrl_sb3.algos.ppo.MAPPO` with ``executed_actions``; :meth:`compute_returns_and_advantage`
    then gives the :attr:`replaced` rows the log-probabilities of their stored actions."""

    def reset(self) -> None:
        self.active = np.ones((self.buffer_size, self.n_envs), dtype=np.float32)
        self.replaced = np.zeros((self.buffer_size, self.n_envs), dtype=bool)
        self.pending_active: np.ndarray | None = None
        self.pending_executed: tuple[np.ndarray, np.ndarray] | None = None
        """``(rows [n_envs] bool, actions [n_envs, ...])``: the next :meth:`add` stores ``actions``
        in those rows instead of the policy's (their log-probabilities are then stale until
        :meth:`fill_log_probs`)."""
        super().reset()

    def add(self, *args: Any, **kwargs: Any) -> None:
        if self.pending_active is not None:
            self.active[self.pos] = self.pending_active
            self.pending_active = None
        pos = self.pos
        super().add(*args, **kwargs)
        if self.pending_executed is not None:
            rows, actions = self.pending_executed
            self.actions[pos][rows] = np.asarray(actions, dtype=self.actions.dtype).reshape(self.actions[pos].shape)[rows]
            self.replaced[pos] = rows
            self.pending_executed = None

    def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:
        """SB3's GAE, after the values of every step from :attr:`value_fn` when it is set (the
        rollout forward left them out), and the log-probabilities of the replaced rows from
        :attr:`log_prob_fn` when it is set."""
        if self.value_fn is not None:
            self.fill_values(self.buffer_size)
        if self.log_prob_fn is not None:
            self.fill_log_probs(self.buffer_size)
        super().compute_returns_and_advantage(last_values, dones)

    def fill_log_probs(self, steps: int) -> None:
        """:attr:`log_probs` of the :attr:`replaced` rows of the first ``steps`` steps, from
        :attr:`log_prob_fn` on their stored (executed) actions.

        :param steps: how many steps of the rollout are stored
        """
        step, env = np.nonzero(self.replaced[:steps])
        if len(step):
            self.log_probs[step, env] = np.asarray(
                self.log_prob_fn(self.observations[step, env], self.actions[step, env]), dtype=np.float32)

    def fill_values(self, steps: int) -> None:
        """:attr:`values` of the first ``steps`` steps from :attr:`value_fn`, in a few large calls.

        :param steps: how many steps of the rollout are stored (``pos``, or the whole buffer)
        """
        if steps:  # step-major: every world-step's rows together, in robot order
            obs = self.observations[:steps].reshape(steps * self.n_envs, *self.obs_shape)
            self.values[:steps] = np.asarray(self.value_fn(obs), dtype=np.float32).reshape(steps, self.n_envs)

    def get(self, batch_size: int | None = None) -> Generator[ActiveRolloutBufferSamples, None, None]:
        """SB3's ``RolloutBuffer.get``, with whole world-steps per minibatch when :attr:`world_size` is set."""
        assert self.full, "ActiveRolloutBuffer.get: the buffer is not full"
        indices = self.sample_order()
        if not self.generator_ready:  # as SB3: [n_steps, n_envs, ...] -> [n_envs * n_steps, ...], once
            for name in ("observations", "actions", "values", "log_probs", "advantages", "returns", "active"):
                self.__dict__[name] = self.swap_and_flatten(self.__dict__[name])
            self.generator_ready = True
        size = len(indices) if batch_size is None else batch_size
        for start in range(0, len(indices), size):
            yield self._get_samples(indices[start:start + size])

    def sample_order(self) -> np.ndarray:
        """The order in which :meth:`get` hands out the rows (flat index ``env * n_steps + step``).

        Without :attr:`world_size`: SB3's permutation of all rows. With it: a permutation of the
        world-steps (world, step), each expanded to its ``world_size`` rows in robot order, so
        that a minibatch of a multiple of ``world_size`` rows holds whole worlds.

        :return: ``[n_steps * n_envs]`` indices
        """
        steps, total = self.buffer_size, self.buffer_size * self.n_envs
        n = self.world_size
        if not n:
            return np.random.permutation(total)
        world, step = np.divmod(np.random.permutation(total // n), steps)  # [G] each
        return ((world[:, None] * n + np.arange(n)) * steps + step[:, None]).reshape(-1)  # [G * n]

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ActiveRolloutBufferSamples:
        """SB3's samples plus :attr:`active`, each gathered once: indexing with an integer array
        already copies, so the tensors take over those copies instead of copying them again, as
        SB3's ``to_torch`` does (timings in ``results/speed.md``)."""
        inds = np.asarray(batch_inds, dtype=np.intp)  # an index array, never a slice: every gather below is a copy
        data = (
            self.observations[inds],
            self.actions[inds].astype(np.float32, copy=False),
            self.values[inds].flatten(),
            self.log_probs[inds].flatten(),
            self.advantages[inds].flatten(),
            self.returns[inds].flatten(),
            self.active[inds].flatten(),
        )
        return ActiveRolloutBufferSamples(*(self.to_torch(x, copy=False) for x in data))


__all__ = ["ActiveRolloutBuffer", "ActiveRolloutBufferSamples"]
