"""PPO with MAPPO's training details (Yu et al. 2022, "The Surprising Effectiveness of PPO in
Cooperative Multi-Agent Games"): active masks and value normalisation.

**Active masks.** A robot that has arrived stays in its world until the episode ends, and the
env ignores its actions. Plain PPO still trains the log-probabilities of those ignored actions
and regresses their values. :class:`MAPPO` records, for every row of the rollout, whether the
robot could act at that step (``info["arrived"]`` of the step before; every row of a fresh
episode is active) and leaves inactive rows out of the policy, entropy and value losses and out
of the advantage normalisation. Envs without ``info["arrived"]`` have every row active, so MAPPO
is then PPO.

**Value normalisation.** With a policy built with ``value_norm="running"`` or ``"popart"``
(:mod:`gbsrl_sb3.nn.value_norm`), the running statistics of the returns are updated once per
training phase, before the epochs, and the value loss is computed on normalised targets,
``((R - V) / sigma)^2``.

**Minibatches of whole world-steps.** With a policy whose critic reads a whole world at once
(:meth:`~gbsrl_sb3.nn.policies.GraphActorCriticPolicy.rows_per_world`: the GAT critic), the
rollout buffer (:class:`~gbsrl_sb3.algos.rollout.ActiveRolloutBuffer`) permutes (world, step)
pairs instead of rows and hands each out as its N rows in robot order, so the critic runs once
per world instead of once per robot. The losses are those of the row-by-row critic to float
rounding; only SB3's shuffle differs.

**The rollout's values in one pass.** With a policy that can leave its value out of the
rollout forward (:meth:`~gbsrl_sb3.nn.policies.GraphActorCriticPolicy.deferring_values`), the
critic does not run at every step of the rollout: the rollout buffer computes the values of all
stored observations in a few large calls just before GAE (each world-step still a whole world
for the GAT). The values are those of the step-by-step critic to float rounding (so a whole
training run parts from the step-by-step one after its first update); the actions, their
log-probabilities and the random draws of a rollout are unchanged. During the rollout, the
``values`` a callback reads in ``locals`` (and any ``policy(obs)`` call) are NaN.

**Executed actions.** Behind a safety screen the env executes ``u*`` where the screen
intervened, while PPO stores the policy's ``u`` and its log-probability: the returns follow
``u*``, the update credits ``u``. With ``executed_actions=True`` the rollout buffer stores
``u*`` in those rows (``info["cblf_action"]`` where ``info["cblf_intervened"]``, from
:mod:`gbsrl_sb3.safety.wrappers`), and before GAE their log-probabilities are recomputed under the
rollout's policy, ``log pi_old(u* | o)``, in a few large calls (the policy does not change during a
rollout, so they are those of the step). The ratio of the update is then ``pi(u*) / pi_old(u*)``,
clipped as PPO's: the policy is pushed towards the screen's action where it paid and away where it
did not. ``u*`` was not drawn from ``pi_old``, so those rows are off-policy; PPO's clip bounds each
update, and the rows' share is the intervention rate.

**Nearest rows.** With rows of the K nearest robots (the env's ``max_neighbours``) the GAT critic
puts each world back together from its rows (:func:`~gbsrl_sb3.nn.extractors.world_graph`) and
has no value for a lone row: minibatches are whole world-steps (an error otherwise), and the
values SB3 bootstraps a truncated episode with, which it asks for one row at a time, are computed
first over their whole worlds (:meth:`MAPPO._know_terminal_values`).

Everything else (clipping, GAE, bootstrapping on timeouts, logging) is SB3's PPO.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.utils import explained_variance

from gbsrl_sb3.algos.active import absent_after_reset, can_act_next
from gbsrl_sb3.algos.rollout import ActiveRolloutBuffer
from gbsrl_sb3.infos import info_flags


def masked_mean(x: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Mean of ``x`` over the entries where ``mask`` is 1 (0 when there are none).

    :param x: ``[B]``
    :param mask: ``[B]`` 0/1 float
    :return: scalar
    """
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


class MAPPO(PPO):
    """SB3's PPO with MAPPO's active masks and value normalisation (see the module docstring).

    Takes every argument of :class:`~stable_baselines3.PPO` (the rollout buffer defaults to
    :class:`~gbsrl_sb3.algos.rollout.ActiveRolloutBuffer`) plus:

    :param use_active_masks: leave rows of robots that could not act (arrived) out of the losses
    :param world_minibatches: with a policy that reads whole worlds at once (a GAT critic:
        ``policy.rows_per_world``), sample minibatches of whole world-steps, so that the critic
        runs once per world and not once per robot (same losses, a different shuffle); needs
        ``batch_size`` to be a multiple of the robots per world, else rows are shuffled as in SB3
    :param batched_values: with a policy that can defer its values (``policy.deferring_values``),
        compute the rollout's values in a few large critic calls before GAE instead of at every
        step (the same values to float rounding; NaN in a callback's ``locals["values"]``)
    :param executed_actions: store the screen's executed action instead of the policy's where the
        screen intervened, with its log-probability under the rollout's policy (see the module
        docstring); needs an env whose infos carry ``cblf_action`` (a CBLF wrapper)
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        learning_rate: Any = 3e-4,
        n_steps: int = 2048,
        batch_size: int = 64,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: Any = 0.2,
        clip_range_vf: Any = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        rollout_buffer_class: type[RolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        target_kl: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
        use_active_masks: bool = True,
        world_minibatches: bool = True,
        batched_values: bool = True,
        executed_actions: bool = False,
    ) -> None:
        self.use_active_masks, self.world_minibatches = use_active_masks, world_minibatches
        self.batched_values, self.executed_actions = batched_values, executed_actions
        self._last_active: np.ndarray | None = None
        super().__init__(
            policy, env, learning_rate=learning_rate, n_steps=n_steps, batch_size=batch_size, n_epochs=n_epochs,
            gamma=gamma, gae_lambda=gae_lambda, clip_range=clip_range, clip_range_vf=clip_range_vf,
            normalize_advantage=normalize_advantage, ent_coef=ent_coef, vf_coef=vf_coef, max_grad_norm=max_grad_norm,
            use_sde=use_sde, sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class or ActiveRolloutBuffer,
            rollout_buffer_kwargs=rollout_buffer_kwargs, target_kl=target_kl, stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log, policy_kwargs=policy_kwargs, verbose=verbose, seed=seed, device=device,
            _init_setup_model=_init_setup_model,
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_last_active"]

    # --- the active mask, from the infos SB3 hands over during collect_rollouts ----------------
    def _setup_learn(self, total_timesteps: int, callback: Any = None, reset_num_timesteps: bool = True,
                     tb_log_name: str = "run", progress_bar: bool = False) -> tuple[int, Any]:
        fresh = reset_num_timesteps or self._last_obs is None
        out = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if fresh or self._last_active is None:  # the env was reset: every robot of its episodes can act
            absent = absent_after_reset(self.env)
            self._last_active = np.ones(self.env.num_envs, dtype=np.float32) if absent is None else \
                (~absent).astype(np.float32)
        if isinstance(self.rollout_buffer, ActiveRolloutBuffer):
            self.rollout_buffer.world_size = self._world_size()
        elif self.executed_actions:
            raise ValueError(f"MAPPO: executed_actions=True needs an ActiveRolloutBuffer, got rollout_buffer_class="
                             f"{type(self.rollout_buffer).__name__}")
        return out

    def _world_size(self) -> int | None:
        """Robots per world for world-step minibatches (``world_minibatches``), or None; an error
        where the critic needs whole worlds (the GAT on nearest rows) and cannot have them."""
        rows_per_world = getattr(self.policy, "rows_per_world", None)
        whole = getattr(self.policy, "needs_whole_worlds", False)
        if rows_per_world is None or not isinstance(self._last_obs, np.ndarray) or not (self.world_minibatches or whole):
            return None
        n = rows_per_world(th.as_tensor(self._last_obs, device=self.device))
        if whole and (n is None or not self.world_minibatches or self.batch_size % n):
            raise ValueError(
                f"MAPPO: the GAT critic on nearest rows (max_neighbours) reads whole worlds; it needs world_minibatches="
                f"True and a batch_size that is a multiple of the robots per world ({n}), got world_minibatches="
                f"{self.world_minibatches}, batch_size={self.batch_size}")
        if whole:  # from now on every batch must be whole worlds of exactly n robots
            self.policy.vf_features_extractor.world_size = n
        return n if n is not None and self.batch_size % n == 0 else None

    def collect_rollouts(self, env: Any, callback: Any, rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        """SB3's rollout; with ``batched_values`` and a policy that can defer its values, the
        critic runs once over the whole rollout (in the buffer, before GAE) instead of at every
        step; with ``executed_actions`` the buffer recomputes the log-probabilities of the
        replaced rows there."""
        deferring = getattr(self.policy, "deferring_values", None)
        if self.executed_actions and isinstance(rollout_buffer, ActiveRolloutBuffer):
            rollout_buffer.log_prob_fn = self._log_probs_of
        try:
            if not isinstance(rollout_buffer, ActiveRolloutBuffer) or not self.batched_values or deferring is None:
                return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
            rollout_buffer.value_fn = self._values_of
            with deferring():
                complete = super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
            if not complete:  # a callback stopped the rollout before GAE: the values of the steps taken
                rollout_buffer.fill_values(rollout_buffer.pos)
            return complete
        finally:
            if isinstance(rollout_buffer, ActiveRolloutBuffer):
                rollout_buffer.value_fn = rollout_buffer.log_prob_fn = None
            if getattr(self.policy, "needs_whole_worlds", False):
                self.policy.forget_values()

    def _values_of(self, observations: np.ndarray, chunk: int = 16384) -> np.ndarray:
        """The policy's values of ``[B, ...]`` observations, in a few large no-grad calls."""
        step = self.env.num_envs
        chunk = max(chunk // step, 1) * step  # whole vector steps per call, so whole worlds
        out = []
        with th.no_grad():
            for start in range(0, len(observations), chunk):
                obs = th.as_tensor(observations[start:start + chunk], device=self.device)
                out.append(self.policy.predict_values(obs).flatten().cpu().numpy())
        return np.concatenate(out)

    def _log_probs_of(self, observations: np.ndarray, actions: np.ndarray, chunk: int = 16384) -> np.ndarray:
        """The policy's log-probabilities of ``[B, ...]`` actions after ``[B, ...]`` observations
        (rows of the actor alone), in a few large no-grad calls."""
        out = []
        with th.no_grad():
            for start in range(0, len(observations), chunk):
                obs = th.as_tensor(observations[start:start + chunk], device=self.device)
                distribution = self.policy.get_distribution(obs)
                out.append(distribution.log_prob(th.as_tensor(actions[start:start + chunk], device=self.device)).cpu().numpy())
        return np.concatenate(out)

    def _executed_rows(self, infos: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
        """The rows the screen intervened in and the actions it executed (``executed_actions``),
        in the policy's action space."""
        if "cblf_action" not in infos[0]:
            raise ValueError("MAPPO: executed_actions=True needs a safety screen between the policy and the env: the "
                             "step infos have no 'cblf_action' (wrap the env in gbsrl_sb3.safety.wrappers.CBLFVecEnvWrapper)")
        rows = info_flags(infos, "cblf_intervened")
        actions = np.zeros((len(infos), *self.action_space.shape), dtype=np.float32)
        for i in np.flatnonzero(rows):
            actions[i] = infos[i]["cblf_action"]
        if self.policy.squash_output:
            actions = self.policy.scale_action(actions)
        return rows, actions

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        # SB3's collect_rollouts calls this after env.step and right before rollout_buffer.add of
        # the observation that was stepped: hand that observation's active mask to the buffer,
        # then work out the mask of the new observation
        super()._update_info_buffer(infos, dones)
        if dones is not None and getattr(self.policy, "needs_whole_worlds", False):
            self._know_terminal_values(infos, dones)
        if dones is None or not isinstance(self.rollout_buffer, ActiveRolloutBuffer):
            return
        self.rollout_buffer.pending_active = self._last_active
        self._last_active = can_act_next(info_flags(infos, "arrived"), dones, info_flags(infos, "absent")).astype(np.float32)
        if self.executed_actions:
            self.rollout_buffer.pending_executed = self._executed_rows(infos)

    def _know_terminal_values(self, infos: list[dict[str, Any]], dones: np.ndarray) -> None:
        """The values SB3 bootstraps truncated episodes with, computed over whole worlds: SB3 asks
        the policy for them one row at a time right after this step's :meth:`_update_info_buffer`,
        and a critic that reads whole worlds has no value for one row. Every robot of a world ends its
        episode at the same step, so the truncated rows are whole worlds, in robot order."""
        rows = [i for i, done in enumerate(dones) if done and infos[i].get("terminal_observation") is not None
                and infos[i].get("TimeLimit.truncated", False)]
        if not rows:
            self.policy.forget_values()
            return
        last = np.stack([infos[i]["terminal_observation"] for i in rows])
        with th.no_grad():
            values = self.policy.predict_values(th.as_tensor(last, device=self.device)).flatten().cpu().numpy()
        self.policy.know_values(last, values)

    # --- the update -----------------------------------------------------------------------------
    def train(self) -> None:
        """SB3's ``PPO.train`` with active masks and value normalisation (module docstring)."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        clip_range_vf = None if self.clip_range_vf is None else self.clip_range_vf(self._current_progress_remaining)
        masked = self.use_active_masks and isinstance(self.rollout_buffer, ActiveRolloutBuffer)
        head = self.policy.value_net if hasattr(self.policy.value_net, "norm") else None
        if head is not None:  # the statistics of the returns of the rows that could act
            returns = self.rollout_buffer.returns
            head.update(th.as_tensor(returns[self.rollout_buffer.active > 0] if masked else returns, device=self.device))
            # values stored during the rollout are de-normalised with the old statistics; PopArt keeps them valid

        entropy_losses, pg_losses, value_losses, clip_fractions = [], [], [], []
        continue_training = True
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            for data in self.rollout_buffer.get(self.batch_size):
                actions = data.actions
                if isinstance(self.action_space, spaces.Discrete):
                    actions = data.actions.long().flatten()
                active = data.active if masked else th.ones_like(data.returns)  # [B]
                values, log_prob, entropy = self.policy.evaluate_actions(data.observations, actions)
                values = values.flatten()
                advantages = data.advantages
                if self.normalize_advantage and active.sum() > 1:
                    mean = masked_mean(advantages, active)
                    std = masked_mean((advantages - mean) ** 2, active).sqrt()
                    advantages = (advantages - mean) / (std + 1e-8)

                ratio = th.exp(log_prob - data.old_log_prob)
                surrogate = th.min(advantages * ratio, advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range))
                policy_loss = -masked_mean(surrogate, active)
                pg_losses.append(policy_loss.item())
                clip_fractions.append(masked_mean((th.abs(ratio - 1) > clip_range).float(), active).item())

                values_pred = values if clip_range_vf is None else \
                    data.old_values + th.clamp(values - data.old_values, -clip_range_vf, clip_range_vf)
                scale = 1.0 if head is None else head.scale()
                value_loss = masked_mean(((data.returns - values_pred) / scale) ** 2, active)
                value_losses.append(value_loss.item())

                entropy_loss = -masked_mean(-log_prob if entropy is None else entropy, active)
                entropy_losses.append(entropy_loss.item())
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss

                with th.no_grad():
                    log_ratio = log_prob - data.old_log_prob
                    approx_kl_div = masked_mean((th.exp(log_ratio) - 1) - log_ratio, active).cpu().numpy()
                    approx_kl_divs.append(approx_kl_div)
                if self.target_kl is not None and approx_kl_div > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {approx_kl_div:.2f}")
                    break

                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()

            self._n_updates += 1
            if not continue_training:
                break

        explained_var = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())
        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/value_loss", np.mean(value_losses))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        if masked:
            self.logger.record("train/active_fraction", float(self.rollout_buffer.active.mean()))
        if head is not None:
            mu, sigma = head.norm.stats()
            self.logger.record("train/value_norm_mu", mu.item())
            self.logger.record("train/value_norm_sigma", sigma.item())
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)
