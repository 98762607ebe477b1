"""Agent-steps per second of coop_nav_v0, alone and through SuperSuit, and the LiDAR's share.

Run: ``.venv/bin/python benchmarks/env_throughput.py [--seconds 3]``. Uniformly random
actions, episodes reset as they end (resets included in the time). The LiDAR share is the
time of the ray casting of one step over the time of the whole step, measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from envs import coop_nav_v0
from envs.geometry import cast_rays
from gbsrl_sb3.vec_env import make_vec_env


def bench_world(n: int, seconds: float) -> tuple[float, float]:
    """Agent-steps/s of one ParallelEnv and the LiDAR's share of a step."""
    env = coop_nav_v0.parallel_env(n_agents=n)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(1024, n, 2)).astype(np.float32)
    steps, k, t0 = 0, 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(200):
            if not env.agents:
                env.reset()
            env.step(dict(zip(env.agents, actions[k % 1024])))
            k += 1
        steps += 200
    rate = n * steps / (time.perf_counter() - t0)
    # LiDAR alone on the current state, same number of calls
    pos, angles = env.pose[:, :2], env.pose[:, 2:3] + env._beams
    t1, reps = time.perf_counter(), 2000
    for _ in range(reps):
        cast_rays(pos, angles, env.world.segments, env._circles, env.lidar.r_max, env._self_mask)
    lidar_s = (time.perf_counter() - t1) / reps
    return rate, lidar_s * rate / n


def bench_vec(n: int, worlds: int, seconds: float) -> float:
    """Agent-steps/s of ``worlds`` worlds stacked by SuperSuit into one SB3 VecEnv."""
    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=n), worlds, seed=0)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(64, venv.num_envs, 2)).astype(np.float32)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for k in range(50):
            venv.step(actions[k % 64])
        steps += 50
    return venv.num_envs * steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    args = parser.parse_args()
    print(f"{'N':>3} {'setting':<22} {'agent-steps/s':>14} {'LiDAR share':>12}")
    for n in (4, 8):
        rate, share = bench_world(n, args.seconds)
        print(f"{n:>3} {'1 world':<22} {rate:>14,.0f} {share:>11.0%}")
        vec = bench_vec(n, 8, args.seconds)
        print(f"{n:>3} {'8 worlds (SuperSuit)':<22} {vec:>14,.0f} {'':>12}")
    print("target: >= 20,000 agent-steps/s for 1 world of 4 robots on one core")


if __name__ == "__main__":
    main()
