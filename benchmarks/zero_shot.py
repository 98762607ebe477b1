"""Zero-shot to many robots: the protocol's trials on grown worlds, with per-robot arrivals and the rule's values.

Run: ``.venv/bin/python benchmarks/zero_shot.py [--run results/runs/ours/seed0] [--n 16 64 256 1024]
[--episodes 20 10 5 3] [--variant old new] [--rule task] [-o results/zero_shot/zero_shot.csv]``.

The trials of ``gbsrl evaluate`` (seeds 1,000,000 + k, the policy's mean action, the run's
screen, arrival at ``--arrival`` m), one world at a time, on the world that
``gbsrl_sb3.run.scale.grown_world(train, N, rule)`` grows from the ``random`` scenario, with what
``gbsrl evaluate`` cannot write: the rule's values in every row (``rule``, ``tile``, ``t_max``,
``max_neighbours``, the start-goal distances it allows and the mean drawn), the share of robots
that arrived (a team succeeds only when all N do, so at N = 1024 a trial fails on one robot in a
thousand), and the screen variant (those of ``benchmarks/liveness_eval.py``: ``old``, the run's
own screen; ``new``, the same with ``liveness: escape``, ``docs/screen.md``; ``open``, the run's own
with the liveness layer's open escape side; ...). ``--episodes`` gives the trials per N (one value
for all, or one per N: fewer at the top).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch as th

from envs import coop_nav_v0
from envs.scenario import load_scenario
from gbsrl_sb3.run.build import load_trained, make_controller
from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE, play_episode
from gbsrl_sb3.run.monitor import count_interventions, intervention_rate
from gbsrl_sb3.run.scale import RULES, grown_world, trip_bounds

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from liveness_eval import VARIANTS  # noqa: E402  (the screen variants laid over the run's own, by name)

COLUMNS = ("run", "commit", "variant", "rule", "n_agents", "width", "height", "tile", "t_max", "max_neighbours",
           "trip_min", "trip_max", "trip_mean", "arrival_distance", "episodes", "success_rate", "collision_rate",
           "timeout_rate", "avg_steps", "robots_arrived", "intervention_rate", "wall_s")


def world_keys(n: int, rule: str) -> dict:
    """The scenario keys of ``n`` robots grown from ``random`` (``n`` = 4: the training world in nearest rows)."""
    train = load_scenario("random")
    return grown_world(train, n, rule=rule) if n > train.n_agents else {"max_neighbours": train.n_max - 1}


def trial(env, act, seed: int) -> dict:
    """One episode: outcome, length, robots arrived, trips drawn, screen counts."""
    counts = [0, 0]  # screened robot-steps, robot-steps of robots not arrived

    def count(env, step) -> None:
        if step.intervened is not None:
            h, m = count_interventions(step.intervened, env.arrived)
            counts[0], counts[1] = counts[0] + int(h), counts[1] + int(m)

    last = play_episode(env, act, seed, count)
    trips = np.linalg.norm(env.world.goals - env.world.starts[:, :2], axis=1)  # the episode's world: set at its reset
    return {"outcome": last["outcome"], "length": last["episode_length"], "arrived": float(env.arrived.mean()),
            "trip": float(trips.mean()), "hits": counts[0], "moving": counts[1]}


def cell(run: Path, cfg, model, variant: str, rule: str, n: int, episodes: int, arrival: float, commit: str) -> dict:
    """Every trial of one (variant, N) cell, summarised in one row."""
    keys = world_keys(n, rule)
    world = load_scenario("random", **keys, arrival_distance=arrival)
    env = coop_nav_v0.parallel_env(world)
    run_cfg = dataclasses.replace(cfg, screen={**(cfg.screen or {}), **VARIANTS[variant]})
    act = make_controller(model, run_cfg, env)
    t0 = time.perf_counter()
    trials = [trial(env, act, EVAL_SEED_BASE + k) for k in range(episodes)]
    outcomes = np.array([t["outcome"] for t in trials])
    ok = outcomes == "success"
    trip_min, trip_max = trip_bounds(world)
    return {"run": str(run), "commit": commit, "variant": variant, "rule": rule, "n_agents": n, "width": world.width,
            "height": world.height, "tile": "x".join(f"{s:g}" for s in world.random.tile) if world.random.tile else "",
            "t_max": world.t_max, "max_neighbours": world.max_neighbours, "trip_min": trip_min, "trip_max": trip_max,
            "trip_mean": float(np.mean([t["trip"] for t in trials])), "arrival_distance": arrival, "episodes": episodes,
            "success_rate": float(ok.mean()), "collision_rate": float((outcomes == "collision").mean()),
            "timeout_rate": float((outcomes == "timeout").mean()),
            "avg_steps": float(np.mean([t["length"] for t, s in zip(trials, ok) if s])) if ok.any() else float("nan"),
            "robots_arrived": float(np.mean([t["arrived"] for t in trials])),
            "intervention_rate": intervention_rate(sum(t["hits"] for t in trials), sum(t["moving"] for t in trials)),
            "wall_s": time.perf_counter() - t0}


def start_csv(path: Path) -> None:
    """Make ``path`` ready for rows to be appended: a new file gets the header; an existing one keeps
    its rows (one call per seed into one file) when its header is :data:`COLUMNS`.

    :raises SystemExit: when the file holds another table
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_file() and path.stat().st_size:
        with open(path, newline="") as f:
            header = next(csv.reader(f), [])
        if header != list(COLUMNS):
            raise SystemExit(f"-o {path}: the file holds another table (its header is not zero_shot.py's); "
                             "choose a new file")
        return
    with open(path, "w", newline="") as f:
        csv.DictWriter(f, fieldnames=COLUMNS).writeheader()


def main() -> None:
    th.set_num_threads(1)
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, default=Path("results/runs/ours/seed0"))
    parser.add_argument("--n", type=int, nargs="+", default=[16, 64, 256, 1024])
    parser.add_argument("--episodes", type=int, nargs="+", default=[20, 10, 5, 3], help="one per N, or one for all")
    parser.add_argument("--variant", nargs="+", default=["old", "new"], choices=sorted(VARIANTS))
    parser.add_argument("--rule", default="task", choices=RULES)
    parser.add_argument("--arrival", type=float, default=1.0)
    parser.add_argument("-o", "--out", type=Path, default=None,
                        help="CSV to append a row per cell to as it ends (its header when new; earlier calls' rows kept)")
    args = parser.parse_args()
    episodes = args.episodes * len(args.n) if len(args.episodes) == 1 else args.episodes
    if len(episodes) != len(args.n):
        raise SystemExit(f"--episodes: one value, or one per N ({len(args.n)}), got {len(args.episodes)}")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    cfg, model = load_trained(args.run)
    if args.out is not None:
        start_csv(args.out)
    print(f"{'variant':7s} {'N':>5s} {'world':>9s} {'t_max':>5s} {'eps':>4s} {'success':>7s} {'coll':>5s} {'timeout':>7s} "
          f"{'steps':>6s} {'arrived':>8s} {'interv':>6s} {'wall_s':>7s}", flush=True)
    for variant in args.variant:
        for n, eps in zip(args.n, episodes):
            r = cell(args.run, cfg, model, variant, args.rule, n, eps, args.arrival, commit)
            print(f"{variant:7s} {n:>5d} {r['width']:>4.0f}x{r['height']:<4.0f} {r['t_max']:>5d} {eps:>4d} "
                  f"{r['success_rate']:>7.2f} {r['collision_rate']:>5.2f} {r['timeout_rate']:>7.2f} {r['avg_steps']:>6.1f} "
                  f"{r['robots_arrived']:>8.4f} {r['intervention_rate']:>6.3f} {r['wall_s']:>7.0f}", flush=True)
            if args.out is not None:
                with open(args.out, "a", newline="") as f:
                    csv.DictWriter(f, fieldnames=COLUMNS).writerow(r)


if __name__ == "__main__":
    main()
