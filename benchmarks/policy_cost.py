"""Cost of GraphActorCriticPolicy against SB3's MlpPolicy on the same env, in one run.

Prints, per policy: parameters, forward + backward time of one PPO minibatch (evaluate_actions,
the PPO loss, backward), rollout forward time for one vector step (the actor alone for the graph
policy, whose values MAPPO computes after the rollout; its action means from the numpy actor, and
once from the torch modules), and PPO training throughput
in agent-steps/s (rollouts + updates: the median of ``--rounds`` rounds, every policy in turn, so
that the machine's drift hits them alike), with ratios to MlpPolicy. Every policy trains with the
zoo's algorithm, MAPPO (SB3's PPO plus active masks); the graph policy once with MAPPO's
minibatches of whole world-steps (its GAT critic runs once per world) and once with SB3's
row-by-row shuffle (the critic runs once per robot), so both are in the same run.

    python benchmarks/policy_cost.py                      # fake env: random rows, no physics (worst case)
    python benchmarks/policy_cost.py --env coop_nav       # the project env through SuperSuit
    python benchmarks/policy_cost.py --env coop_nav --rows 32 --n-steps 256 --batch 2048 --epochs 5   # zoo/ours.yml
"""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from gbsrl_sb3.algos.ppo import MAPPO
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.nn.policies import GraphActorCriticPolicy

th.set_num_threads(1)


class RowPoolEnv(gym.Env):
    """Replays random, geometrically consistent ObsLayout rows: almost free to step, so the
    policy's cost dominates (the worst case for the graph policy)."""

    def __init__(self, layout: ObsLayout, seed: int = 0, pool: int = 512) -> None:
        self.layout = layout
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (layout.size,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        rng = np.random.default_rng(seed)
        n_max = layout.n_max
        present = np.arange(n_max)[None] < rng.integers(1, n_max + 1, pool)[:, None]  # [P, N]
        p = rng.uniform(0.0, 4.0, (pool, n_max, 2)) * present[..., None]  # [P, N, 2]
        dist = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)  # [P, N, N]
        adjacency = (dist <= 2.0) & present[:, :, None] & present[:, None]  # [P, N, N]
        nodes = rng.normal(size=(pool, n_max, layout.node_dim)) * present[..., None]
        poses = np.concatenate([p - p[:, :1], np.zeros((pool, n_max, 1))], -1) * present[..., None]
        self.rows = layout.build(nodes, poses, adjacency[:, 0], present, adjacency)
        self.rng, self._t = rng, 0

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t = 0
        return self.rows[self.rng.integers(len(self.rows))], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self._t += 1
        reward = -float(np.square(action).mean())
        return self.rows[self.rng.integers(len(self.rows))], reward, False, self._t >= 100, {}


def make_env(name: str, n_rows: int) -> tuple[VecEnv, ObsLayout]:
    if name == "fake":
        layout = ObsLayout(8, 36)
        return DummyVecEnv([lambda k=k: RowPoolEnv(layout, seed=k) for k in range(n_rows)]), layout
    from envs import coop_nav_v0
    from gbsrl_sb3.vec_env import make_vec_env

    n_agents = 4
    layout = coop_nav_v0.parallel_env(scenario="random", n_agents=n_agents).layout
    venv = make_vec_env(
        lambda: coop_nav_v0.parallel_env(scenario="random", n_agents=n_agents), max(1, n_rows // n_agents), seed=0
    )
    return venv, layout


def minibatch_step(policy: Any, obs: th.Tensor, actions: th.Tensor) -> None:
    """One PPO minibatch's forward and backward: ``evaluate_actions``, a loss of the same terms
    as PPO's (policy, value, entropy) and ``backward`` (no optimiser step)."""
    values, log_prob, entropy = policy.evaluate_actions(obs, actions)
    loss = -(log_prob * th.exp(log_prob.detach())).mean() + values.pow(2).mean() - 0.01 * entropy.mean()
    policy.optimizer.zero_grad()
    loss.backward()


def median_ms(fn: Callable[[], object], reps: int, warmup: int = 3, clock: Callable[[], float] = time.perf_counter) -> float:
    """Median time of ``fn()`` in ms on ``clock`` (wall time by default), over ``reps`` calls
    after ``warmup`` untimed ones (``benchmarks/policy_parts.py`` and ``scale_cost.py`` use it too)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return 1e3 * float(np.median(times))


def minibatch_ms(model: PPO, obs: th.Tensor, actions: th.Tensor, reps: int) -> float:
    """Median forward + backward time of one PPO minibatch, in ms."""
    return median_ms(lambda: minibatch_step(model.policy, obs, actions), reps)


def rollout_ms(model: PPO, obs: th.Tensor, reps: int) -> float:
    """Median time of one rollout forward for one vector step, in ms, as the algorithm's rollout
    calls it: actions, values and log-probs, or without the values where MAPPO computes them
    after the rollout (``batched_values`` and ``policy.deferring_values``; that pass is not in it)."""
    deferring = getattr(model.policy, "deferring_values", None)
    deferred = getattr(model, "batched_values", False) and deferring is not None

    def forward() -> None:
        with th.no_grad(), deferring() if deferred else contextlib.nullcontext():
            model.policy(obs)

    return median_ms(forward, reps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", choices=["fake", "coop_nav"], default="fake")
    parser.add_argument("--rows", type=int, default=16, help="agent rows per vector step")
    parser.add_argument("--steps", type=int, default=8192, help="agent-steps of PPO training per policy")
    parser.add_argument("--batch", type=int, default=256, help="PPO minibatch size")
    parser.add_argument("--epochs", type=int, default=10, help="PPO n_epochs")
    parser.add_argument("--n-steps", type=int, default=0, help="PPO n_steps (0: 4 minibatches per rollout)")
    parser.add_argument("--reps", type=int, default=50, help="repetitions of the minibatch / rollout timings")
    parser.add_argument("--rounds", type=int, default=3, help="training rounds of every policy, in turn (median)")
    args = parser.parse_args()

    venv, layout = make_env(args.env, args.rows)
    n_steps = args.n_steps or max(args.batch // venv.num_envs, 8) * 4
    zoo = dict(layout=layout, gat_layers=2, critic_graph="full")  # zoo/ours.yml's networks
    rows = dict(world_minibatches=False)  # SB3's row-by-row shuffle
    torch_actor = dict(numpy_rollouts=False)  # the rollout's action means from the torch modules
    variants: list[tuple[str, Any, dict, dict, dict]] = [
        ("MlpPolicy", "MlpPolicy", {}, {}, {}),
        ("graph att+gat 1 layer", GraphActorCriticPolicy, dict(layout=layout), {}, {}),
        ("graph att+gat 2 layers (zoo)", GraphActorCriticPolicy, zoo, {}, {}),
        ("  same, row minibatches", GraphActorCriticPolicy, zoo, rows, {}),
        ("  same, torch rollout actor", GraphActorCriticPolicy, zoo, {}, torch_actor),
        ("graph mlp+mlp", GraphActorCriticPolicy, dict(layout=layout, actor="mlp", critic="mlp"), {}, {}),
    ]
    rng = np.random.default_rng(0)
    obs_np = venv.reset()
    pool = np.concatenate([obs_np] * (args.batch // len(obs_np) + 1))[: args.batch]  # whole worlds, in order
    shuffled = pool[rng.permutation(len(pool))]  # the same rows as SB3's shuffle hands them over
    batch_act = th.as_tensor(rng.uniform(-1, 1, (args.batch, 2)), dtype=th.float32)
    step_obs = th.as_tensor(obs_np)

    models, results = [], []
    for name, policy, kwargs, algo_kwargs, attributes in variants:
        th.manual_seed(0)
        ppo_kwargs = dict(n_steps=n_steps, batch_size=args.batch, n_epochs=args.epochs, seed=0, device="cpu")
        model = MAPPO(policy, venv, policy_kwargs=kwargs, **ppo_kwargs, **algo_kwargs)
        for key, value in attributes.items():
            setattr(model.policy, key, value)
        n_params = sum(p.numel() for p in model.policy.parameters())
        batch_obs = th.as_tensor(shuffled if algo_kwargs.get("world_minibatches") is False else pool)
        mb = minibatch_ms(model, batch_obs, batch_act, args.reps)
        ro = rollout_ms(model, step_obs, args.reps)
        model.learn(n_steps * venv.num_envs)  # warm-up iteration
        models.append(model)
        results.append([name, n_params, mb, ro, []])
    for _ in range(args.rounds):  # the policies in turn, so that the machine's drift hits them alike
        for model, result in zip(models, results):
            start, t0 = model.num_timesteps, time.perf_counter()
            model.learn(args.steps, reset_num_timesteps=False)
            result[4].append((model.num_timesteps - start) / (time.perf_counter() - t0))
    results = [(name, n, mb, ro, float(np.median(rates))) for name, n, mb, ro, rates in results]

    base = results[0]
    print(
        f"env={args.env} {layout} rows/step={venv.num_envs} minibatch={args.batch} n_steps={n_steps} "
        f"n_epochs={args.epochs} torch threads={th.get_num_threads()}; agent-steps/s: the median of {args.rounds} "
        f"rounds of {args.steps} agent-steps, the policies in turn"
    )
    header = ("policy", "params", "fwd+bwd ms/minibatch", "x Mlp", "rollout ms/step", "x Mlp", "agent-steps/s", "% of Mlp")
    widths = (30, 8, 21, 7, 16, 7, 14, 9)
    print("".join(f"{h:<{w}}" if k == 0 else f"{h:>{w}}" for k, (h, w) in enumerate(zip(header, widths))))
    for name, n_params, mb, ro, sps in results:
        x_mb, x_ro, x_sps = mb / base[2], ro / base[3], sps / base[4]
        cells = (name, n_params, f"{mb:.2f}", f"{x_mb:.2f}", f"{ro:.3f}", f"{x_ro:.2f}", f"{sps:.0f}", f"{x_sps:.0%}")
        print("".join(f"{c:<{w}}" if k == 0 else f"{c!s:>{w}}" for k, (c, w) in enumerate(zip(cells, widths))))


if __name__ == "__main__":
    main()
