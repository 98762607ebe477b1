"""Cost of the CBLF screen per agent-step, against the env step it is added to.

Run: ``.venv/bin/python benchmarks/screen_cost.py [--steps 400]``. One batched ``screen`` call
on 32 rows (default Turtlebot3 / 36-beam LiDAR settings) for synthetic scans: open space
(every action safe), random clutter, and a wall right ahead with full speed forward (every
action unsafe, the full candidate search runs), compiled (numba, what ``screen`` runs) and the
numpy reference side by side. Then ``coop_nav_v0`` (8 worlds x 4 robots in the batched engine,
random policy, screened): the screen and the env step are timed in the same
loop on the same rows, so the ratio holds under a changing machine load.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from envs.spec import LidarSpec, RobotSpec
from gbsrl_sb3.safety import cblf_jit
from gbsrl_sb3.safety.cblf import CBLFConfig, screen

ROWS = 32


def synthetic(config: CBLFConfig, rng: np.random.Generator) -> dict[str, tuple]:
    """Scans ``[ROWS, n_beams]`` and nominal actions for the synthetic cases."""
    phi = config.angles
    v = rng.uniform(config.v_min, config.v_max, ROWS)
    w = rng.uniform(-1.0, 1.0, ROWS)
    cos = np.cos(phi)
    wall = np.where(cos > 1e-9, 0.35 / np.where(cos > 1e-9, cos, 1.0), config.r_max)  # [n_beams] a wall 0.35 m ahead
    return {
        "open space (all safe)": (np.full((ROWS, phi.size), config.r_max), v, w),
        "random clutter": (rng.uniform(0.3, config.r_max, (ROWS, phi.size)), v, w),
        "wall ahead (all unsafe)": (np.tile(np.minimum(wall, config.r_max), (ROWS, 1)), np.full(ROWS, config.v_max),
                                    np.zeros(ROWS)),
    }


def time_screen(ranges: np.ndarray, v: np.ndarray, w: np.ndarray, config: CBLFConfig, steps: int,
                compiled: bool = True) -> tuple[float, float]:
    """Microseconds per call and the intervention rate; ``compiled=False`` times the numpy
    reference (what runs without numba) instead of the compiled loop."""
    available = cblf_jit.AVAILABLE
    cblf_jit.AVAILABLE = available and compiled
    try:
        screen(ranges, v, w, config)
        t0 = time.perf_counter()
        for _ in range(steps):
            out = screen(ranges, v, w, config)
        return (time.perf_counter() - t0) / steps * 1e6, float(out[2].mean())
    finally:
        cblf_jit.AVAILABLE = available


def env_run(steps: int) -> tuple[float, float, float] | None:
    """Screen and env step on coop_nav_v0 rows, timed in one loop: (screen us, env us, rate)."""
    try:
        from envs import coop_nav_v0
    except ImportError:
        return None
    from gbsrl_sb3.safety.adapter import ScreenAdapter, env_specs
    from gbsrl_sb3.vec_env import make_vec_env

    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=4), ROWS // 4, seed=0)
    config = CBLFConfig.from_env(venv)
    adapter = ScreenAdapter.from_specs(env_specs(venv))
    scan_fn, to_unicycle, from_unicycle = adapter.scan_fn, adapter.to_unicycle, adapter.from_unicycle
    obs = venv.reset()
    rng = np.random.default_rng(0)
    t_screen = t_env = 0.0
    n_int = 0
    for k in range(steps + 20):
        a = rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32)
        t0 = time.perf_counter()
        v, w = to_unicycle(a)
        v_s, w_s, iv, _ = screen(scan_fn(obs), v, w, config)
        a[iv] = from_unicycle(v_s[iv], w_s[iv])
        t1 = time.perf_counter()
        obs, _, _, _ = venv.step(a)
        t2 = time.perf_counter()
        if k >= 20:  # warm-up excluded
            t_screen += t1 - t0
            t_env += t2 - t1
            n_int += int(iv.sum())
    return t_screen / steps * 1e6, t_env / steps * 1e6, n_int / (steps * venv.num_envs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=400, help="calls per measurement")
    args = parser.parse_args()
    config = CBLFConfig.from_specs(RobotSpec(), LidarSpec(), 0.1)
    print(config)
    print(f"{'case (32 rows)':<34} {'us/call':>9} {'us/agent-step':>14} {'intervened':>11} {'screen/env':>11} "
          f"{'numpy us/call':>14} {'x faster':>9}")
    rng = np.random.default_rng(0)
    for name, (ranges, v, w) in synthetic(config, rng).items():
        us, rate = time_screen(ranges, v, w, config, args.steps)
        ref, _ = time_screen(ranges, v, w, config, args.steps, compiled=False)
        print(f"{name:<34} {us:>9.0f} {us / ROWS:>14.1f} {rate:>10.0%} {'':>11} {ref:>14.0f} {ref / us:>9.1f}")
    res = env_run(args.steps)
    if res is None:
        print("coop_nav_v0 not importable: no env comparison")
        return
    us_s, us_e, rate = res
    print(f"{'coop_nav_v0 random policy: screen':<34} {us_s:>9.0f} {us_s / ROWS:>14.1f} {rate:>10.0%} {us_s / us_e:>10.0%}")
    print(f"{'coop_nav_v0: env step (batched)':<34} {us_e:>9.0f} {us_e / ROWS:>14.1f} {'':>11} {'':>11}")
    print(f"compiled screen: {cblf_jit.AVAILABLE} (numba); the numpy column is the reference implementation")


if __name__ == "__main__":
    main()
