"""Agent-steps per second of the env engines, with W worlds of 4 robots, in one run.

Run: ``.venv/bin/python benchmarks/env_throughput.py [--seconds 2] [--worlds 1 8 64]``.

Rows, each measured for W = 1, 8, 64 worlds on one thread:

- ``batched``: the default training env (``make_vec_env``, :class:`envs.vector.CoopNavVectorEnv`),
  all worlds advanced by one set of array operations;
- ``supersuit``: the same worlds through SuperSuit (``make_vec_env(engine="supersuit")``),
  one PettingZoo world after the other;
- ``batched + screen``: the batched env behind the CBLF screen (``CBLFVecEnvWrapper``), and the
  screen's share of that step (uniformly random actions: many need replacing); the screen's time
  is all of the wrapper's step but the engine's (scan read, action maps, eq. 9, the info entries
  and the wiring watch: :class:`InnerClock`);
- ``screen + guide``: ``batched + screen`` with the map-based guide (``guide: map``, :mod:`envs.guide`):
  the random layout's obstacles hide some goals, so those rows get waypoints (paths built at every
  episode's start, sight lines every step). Episodes that end sooner cost more here: every start
  builds the paths;
- ``screen, trained``: the same share when the actions are those of a trained policy (``--run``,
  default the shipped ``results/runs/ours/seed0``; skipped without it), in a live rollout: each
  step the policy acts (not timed), then the wrapper steps;
- ``ir-sim`` (if installed): ir-sim 2.12 worlds with the same robots, LiDAR and obstacles,
  stepped one after the other (it has no batch);
- ``vmas navigation`` (if installed): VMAS's ``navigation`` scenario, 4 agents, its 12-ray
  LiDAR, torch on CPU with one thread.

Uniformly random actions; our worlds and ir-sim's reset as episodes end (resets are in the
time), VMAS's navigation episodes do not end under random actions. The ratio column is each
row over VMAS at the same W (or over SuperSuit without VMAS). Every number comes from this
run, each rate the median of 5 time windows; timings on a shared machine vary by 10-20% between runs.
With numba installed (a dependency) the engine's LiDAR and the screen run as compiled loops
(``envs.lidar_jit``, ``gbsrl_sb3.safety.cblf_jit``); the first call compiles them (cached on disk).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from envs import coop_nav_v0
from gbsrl_sb3.safety.cblf import CBLFConfig
from gbsrl_sb3.safety.wrappers import CBLFVecEnvWrapper
from gbsrl_sb3.vec_env import make_vec_env

N = 4


WINDOWS = 5
"""Every rate is the median over this many equal time windows (this machine's speed drifts by
10-20% over seconds; the median keeps one slow or fast window from deciding a row)."""


def rate(step: Callable[[int], None], rows: int, seconds: float) -> float:
    """Agent-steps/s of ``step(k)`` (one vector step of ``rows`` agents) after a warm-up: the
    median of :data:`WINDOWS` windows of ``seconds / WINDOWS`` each."""
    for k in range(5):
        step(k)
    rates, k = [], 0
    for _ in range(WINDOWS):
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds / WINDOWS:
            for _ in range(20):
                step(k)
                k += 1
            steps += 20
        rates.append(rows * steps / (time.perf_counter() - t0))
    return float(np.median(rates))


class InnerClock:
    """Time spent inside a wrapped VecEnv's ``step_async`` and ``step_wait`` (the engine): the rest
    of a :class:`CBLFVecEnvWrapper` step is the screen's (reading the scans, eq. 9, the action
    maps, the info entries and the wiring watch).

    :param venv: the VecEnv inside the wrapper; its two methods are timed from now on
    """

    def __init__(self, venv) -> None:
        self.seconds = 0.0
        for name in ("step_async", "step_wait"):
            setattr(venv, name, self._timed(getattr(venv, name)))

    def _timed(self, method: Callable) -> Callable:
        def timed(*args):
            t0 = time.perf_counter()
            out = method(*args)
            self.seconds += time.perf_counter() - t0
            return out

        return timed


def trained_share(worlds: int, run: str, steps: int = 64) -> float | None:
    """The screen's share of the screened step in a live rollout of a trained policy, or None
    without the run: every step the policy acts (not timed), then the wrapper steps (timed), and
    the share is the wrapper's time besides the engine's (:class:`InnerClock`) over its time."""
    from pathlib import Path

    from gbsrl_sb3.run.build import load_trained

    if not (Path(run) / "model.zip").is_file():
        return None
    cfg, model = load_trained(run)
    fn = lambda: coop_nav_v0.parallel_env(n_agents=N)  # noqa: E731
    venv = CBLFVecEnvWrapper(make_vec_env(fn, worlds, seed=0), CBLFConfig.from_env(fn(), **(cfg.screen or {})))
    obs, clock, shares = venv.reset(), InnerClock(venv.venv), []
    for _ in range(3):  # the first calls compile or load the compiled loops
        obs, *_ = venv.step(model.predict(obs, deterministic=True)[0])
    for _ in range(WINDOWS):  # a median of windows of live steps
        total, inner = 0.0, clock.seconds
        for _ in range(steps):
            actions = model.predict(obs, deterministic=True)[0]
            t0 = time.perf_counter()
            obs, *_ = venv.step(actions)
            total += time.perf_counter() - t0
        shares.append(1.0 - (clock.seconds - inner) / total)
    return float(np.median(shares))


def ours(worlds: int, engine: str, seconds: float, screened: bool = False, guide: str = "none") -> tuple[float, float]:
    """(agent-steps/s, the screen's share of the step: :class:`InnerClock`) of ``worlds`` worlds of our env
    (``guide``: the scenario key, :mod:`envs.guide`)."""
    fn = lambda: coop_nav_v0.parallel_env(n_agents=N, guide=guide)  # noqa: E731
    venv = make_vec_env(fn, worlds, seed=0, engine=engine)
    clock = None
    if screened:
        venv = CBLFVecEnvWrapper(venv, CBLFConfig.from_env(fn()))
        clock = InnerClock(venv.venv)
    venv.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, size=(64, venv.num_envs, 2)).astype(np.float32)
    for k in range(3):  # the first calls compile or load the compiled loops: not in the share
        venv.step(actions[k])
    t0, inner = time.perf_counter(), clock.seconds if clock else 0.0
    r = rate(lambda k: venv.step(actions[k % 64]), venv.num_envs, seconds)
    share = float("nan") if clock is None else 1.0 - (clock.seconds - inner) / (time.perf_counter() - t0)
    return r, share


IRSIM_WORLD = """
world: {height: 6, width: 6, step_time: 0.1, collision_mode: stop, control_mode: auto}
robot:
  - number: 4
    distribution: {name: random, range_low: [0.5, 0.5, -3.14], range_high: [5.5, 5.5, 3.14]}
    kinematics: {name: diff}
    shape: {name: circle, radius: 0.105}
    vel_min: [0.0, -2.84]
    vel_max: [0.22, 2.84]
    goal: [[5, 5, 0], [1, 5, 0], [5, 1, 0], [1, 1, 0]]
    sensors:
      - {name: lidar2d, range_min: 0, range_max: 3.5, angle_range: 3.14159, number: 36}
obstacle:
  - {shape: {name: circle, radius: 0.3}, state: [2, 4, 0]}
  - {shape: {name: circle, radius: 0.25}, state: [4, 2, 0]}
  - {shape: {name: rectangle, length: 0.6, width: 0.4}, state: [3, 3, 0.5]}
  - {shape: {name: rectangle, length: 0.5, width: 0.5}, state: [1.5, 2, 0.0]}
  - {shape: {name: linestring, vertices: [[0, 0], [6, 0], [6, 6], [0, 6], [0, 0]]}, state: [0, 0, 0]}
"""


def irsim(worlds: int, seconds: float) -> float | None:
    """Agent-steps/s of ``worlds`` ir-sim worlds stepped one after the other (None: not installed)."""
    try:
        import irsim as ir
    except ImportError:
        return None
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        f.write(IRSIM_WORLD)
    envs = [ir.make(f.name, display=False, log_level="ERROR", seed=k) for k in range(worlds)]
    os.unlink(f.name)
    rng = np.random.default_rng(0)
    acts = [[np.array([[rng.uniform(0, 0.22)], [rng.uniform(-2.84, 2.84)]]) for _ in range(N)] for _ in range(64)]

    def step(k: int) -> None:
        for env in envs:
            env.step(acts[k % 64], action_id=list(range(N)))
            if env.done():
                env.reset()

    return rate(step, worlds * N, seconds)


def vmas(worlds: int, seconds: float) -> float | None:
    """Agent-steps/s of VMAS ``navigation`` with ``worlds`` vectorised envs (None: not installed)."""
    try:
        import torch
        import vmas as vm
    except ImportError:
        return None
    torch.set_num_threads(1)
    env = vm.make_env("navigation", num_envs=worlds, device="cpu", continuous_actions=True, n_agents=N, seed=0)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    acts = [[torch.rand(worlds, 2, generator=gen) * 2 - 1 for _ in range(N)] for _ in range(16)]
    return rate(lambda k: env.step(acts[k % 16]), worlds * N, seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--worlds", type=int, nargs="+", default=[1, 8, 64], help="numbers of worlds W")
    parser.add_argument("--run", default="results/runs/ours/seed0", help="a trained run for the 'screen, trained' row")
    args = parser.parse_args()
    import warnings

    warnings.filterwarnings("ignore")
    print(f"{'W':>3}  {'engine':<18} {'agent-steps/s':>14} {'x VMAS':>8} {'screen share':>13}")
    for w in args.worlds:
        rows = [("batched", *ours(w, "batched", args.seconds)),
                ("supersuit", *ours(w, "supersuit", args.seconds)),
                ("batched + screen", *ours(w, "batched", args.seconds, screened=True)),
                ("screen + guide", *ours(w, "batched", args.seconds, screened=True, guide="map")),
                ("ir-sim", irsim(w, args.seconds) if w <= 8 else None, float("nan")),
                ("vmas navigation", vmas(w, args.seconds), float("nan"))]
        ref = rows[-1][1] or rows[1][1]
        for name, r, share in rows:
            if r is None:
                print(f"{w:>3}  {name:<18} {'(not run)':>14}")
                continue
            print(f"{w:>3}  {name:<18} {r:>14,.0f} {r / ref:>8.2f} {'' if share != share else f'{share:.0%}':>13}")
        share = trained_share(w, args.run)
        print(f"{w:>3}  {'screen, trained':<18} {'':>14} {'':>8} {'(no run)' if share is None else f'{share:.0%}':>13}")
    print("ir-sim is run up to W = 8 (one world after the other: its rate does not grow with W)")


if __name__ == "__main__":
    main()
