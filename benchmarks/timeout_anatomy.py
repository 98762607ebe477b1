"""What holds the robots of a timed-out trial: a jam between robots, or a robot alone at an obstacle.

Run: ``.venv/bin/python benchmarks/timeout_anatomy.py [--runs results/runs/ours/seed0 ...]
[--scenarios door corridor_long ...] [--n-agents 8] [--episodes 50] [--variant old|open ...] [-o anatomy.csv]``.

Every trial of the evaluation protocol (seeds ``EVAL_SEED_BASE + k``, the policy's mean action,
arrival at ``--arrival`` metres, the scenario's own robot count or ``--n-agents``) is replayed one world at a time by
the evaluation's own controller on the protocol's world (``gbsrl_sb3.run.evaluate.cell_setup``),
with the run's screen (``old``) or ``--variant`` laid over it as in ``benchmarks/liveness_eval.py``.
For every robot that has not arrived when a trial times out, :func:`classify` says what holds it,
from the last ``--window`` steps:

- ``jam``: another robot within ``--near`` metres of it, moving or parked at its goal (a deadlock
  between robots, or a robot stopped by a parked one: what the screen's liveness layer addresses);
- ``alone``: no robot that close (the robot stands or wanders at an obstacle: the policy does not
  find its way round it, which no rule between robots can fix);

and whether it is ``stuck`` (it moved less than ``--stuck`` metres over the window) or still moving.

Columns: run, scenario, variant, episodes, timeouts, robots_left, jam_stuck, jam_moving,
alone_stuck, alone_moving, wall_s. The per-robot lines are printed as the trials end.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from liveness_eval import VARIANTS, variant_cell  # noqa: E402  (the screen variants, by name)

from gbsrl_sb3.run import evaluate  # noqa: E402
from gbsrl_sb3.run.build import load_trained, make_controller, make_env_fn  # noqa: E402
from gbsrl_sb3.store.rundir import check_writable  # noqa: E402

KINDS = ("jam_stuck", "jam_moving", "alone_stuck", "alone_moving")
COLUMNS = ("run", "scenario", "variant", "episodes", "timeouts", "robots_left", *KINDS, "wall_s")


def nearest_robot(positions: np.ndarray) -> np.ndarray:
    """``[N]`` each robot's distance to the nearest other robot (centre to centre), metres.

    :param positions: ``[N, 2]`` the robots' positions
    """
    positions = np.asarray(positions, dtype=np.float64)
    gaps = np.hypot(*(positions[:, None, :] - positions[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(gaps, np.inf)
    return gaps.min(axis=1)


def classify(positions: np.ndarray, earlier: np.ndarray, arrived: np.ndarray, near: float = 0.6,
             stuck: float = 0.1) -> dict[int, str]:
    """What holds each robot that has not arrived.

    :param positions: ``[N, 2]`` every robot's position at the time limit, metres
    :param earlier: ``[N, 2]`` the same robots ``window`` steps earlier
    :param arrived: ``[N]`` the robots that have arrived
    :param near: a robot within this distance (centre to centre) makes it a ``jam``, else ``alone``
    :param stuck: it is ``stuck`` when it moved less than this over the window, else ``moving``
    :return: robot index -> one of :data:`KINDS`
    """
    positions, earlier = np.asarray(positions, dtype=np.float64), np.asarray(earlier, dtype=np.float64)
    nearest, moved = nearest_robot(positions), np.hypot(*(positions - earlier).T)
    return {int(i): f"{'jam' if nearest[i] < near else 'alone'}_{'stuck' if moved[i] < stuck else 'moving'}"
            for i in np.flatnonzero(~np.asarray(arrived, dtype=bool))}


def cell(run_dir: Path, cfg: Any, model: Any, scenario: str, variant: str, episodes: int, arrival: float, window: int,
         near: float, stuck: float, n: int | None = None) -> dict:
    """One (run, scenario, variant): the protocol's trials replayed, the robots left at each timeout classified
    (``n`` robots; None: the scenario's own count)."""
    evaluated, (_, overrides, actor) = variant_cell(cfg, model, scenario, variant, n)
    env = make_env_fn(evaluated, arrival_distance=arrival, arrival_distances=[], **overrides)()
    controller = make_controller(actor, evaluated, env)
    counts = dict.fromkeys(KINDS, 0)
    timeouts = 0
    t0 = time.perf_counter()
    for k in range(episodes):
        # one world at a time (run_trials steps ten, and keeps no trace of the poses)
        trace: list[np.ndarray] = []
        last = evaluate.play_episode(env, controller, evaluate.EVAL_SEED_BASE + k,
                                     lambda env, _, trace=trace: trace.append(env.pose[:, :2].copy()))
        if last.get("outcome") != "timeout":
            continue
        timeouts += 1
        positions = env.pose[:, :2]
        kinds = classify(positions, trace[max(0, len(trace) - window)], env.arrived, near, stuck)
        nearest = nearest_robot(positions)
        for i, kind in kinds.items():
            counts[kind] += 1
            print(f"  {scenario} trial {k} robot {i}: {kind}, nearest robot {nearest[i]:.2f} m, "
                  f"min LiDAR {float(env.ranges[i].min()):.2f} m, at ({positions[i, 0]:.2f}, {positions[i, 1]:.2f})",
                  flush=True)
    return {"run": f"{run_dir.parent.name}/{run_dir.name}", "scenario": Path(scenario).stem, "variant": variant,
            "episodes": episodes, "timeouts": timeouts, "robots_left": sum(counts.values()), **counts,
            "wall_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", nargs="+", default=sorted(str(p) for p in (ROOT / "results/runs/ours").glob("seed*")),
                        help="run dirs with a model.zip")
    parser.add_argument("--scenarios", nargs="+", default=["corridor", "swap", "corridor_long", "swap_crowd", "door"],
                        help="scenario names (envs/scenarios) or YAML files")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--arrival", type=float, default=1.0)
    parser.add_argument("--n-agents", type=int, default=None, help="robots per trial (default: the scenario's own)")
    parser.add_argument("--variant", nargs="+", default=["old"], choices=sorted(VARIANTS))
    parser.add_argument("--window", type=int, default=150, help="steps before the time limit over which progress counts")
    parser.add_argument("--near", type=float, default=0.6, help="metres: a robot this close makes a jam")
    parser.add_argument("--stuck", type=float, default=0.1, help="metres: moved less over the window is stuck")
    parser.add_argument("-o", "--out", default=None, help="CSV to write")
    args = parser.parse_args(argv)
    if args.n_agents is not None and args.n_agents < 1:
        parser.error(f"--n-agents must be >= 1, got {args.n_agents}")
    for name, value in (("--episodes", args.episodes), ("--window", args.window)):
        if value < 1:
            parser.error(f"{name} must be >= 1, got {value}")
    for name, value in (("--near", args.near), ("--stuck", args.stuck)):
        if not value > 0:
            parser.error(f"{name} must be > 0 metres, got {value}")
    for run in map(Path, args.runs):
        if not (run / "model.zip").is_file():
            parser.error(f"--runs {run}: no model.zip there")
    if args.out:
        check_writable(Path(args.out))  # before the trials, not after
    rows = []
    for run in map(Path, args.runs):
        cfg, model = load_trained(run)
        for scenario in args.scenarios:
            for variant in args.variant:
                r = cell(run, cfg, model, scenario, variant, args.episodes, args.arrival, args.window, args.near,
                         args.stuck, args.n_agents)
                rows.append(r)
                print(f"{r['run']:24s} {r['scenario']:14s} {variant:5s} {r['timeouts']:3d}/{r['episodes']} timeouts, "
                      f"{r['robots_left']} robots left: " + ", ".join(f"{k} {r[k]}" for k in KINDS)
                      + f"  ({r['wall_s']:.0f} s)", flush=True)
    if args.out:
        with open(args.out, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
