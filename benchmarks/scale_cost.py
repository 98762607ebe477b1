"""Cost of one control step as the team grows: env, policy and screen, per step and per robot, and memory.

Run: ``.venv/bin/python benchmarks/scale_cost.py [--run results/runs/ours/seed0] [--n 4 16 64 256 1024]
[--rows nearest full] [--reps 20] [--clock wall]``.

Each N is one world grown at the training density by the zero-shot protocol's ``task`` rule
(``gbsrl_sb3.run.scale.grown_world``: 4 robots and 4 obstacles per 36 m^2, tiled into training
worlds; N = 4 is the training world), the run's policy and its screen. ``--rows nearest``: the
rows of the ego and its 7 nearest robots within R_c (``max_neighbours: 7``, the trained layout's 8
slots: the policy as trained, rebuilt for the rows' robots block); ``--rows full``: every robot in
every row (``n_max = N``, the policy rebuilt for it with ``with_layout``), today's rows before issue 29.
Timed on one thread, median of ``--reps`` calls after two warm-up calls (``--clock cpu``: the
process's CPU time instead of wall time, for a machine shared with other jobs): ``env`` = one
``step`` of the PettingZoo world (LiDAR, collisions, reward, the N rows), ``policy`` = ``predict``
of the N rows, ``screen`` = the screen of the N rows; ``critic`` = the values of the N rows
(training only, not in ``total``: on nearest rows the GAT rebuilds the world's graph from the rows
and runs once over it). Every N runs in its own process, whose peak resident memory
(``ru_maxrss``) is the column ``MB``. ``x per robot`` is each cost per robot over that of the first
N. Without the shipped run (``--run`` missing) a fresh ``GraphActorCriticPolicy`` with the zoo's
settings is timed instead.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch as th
from policy_cost import median_ms  # this directory: wall time, median after warm-up calls

from envs import coop_nav_v0
from envs.scenario import ScenarioConfig, load_scenario
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.run.scale import grown_world, with_layout
from gbsrl_sb3.safety.adapter import ScreenAdapter
from gbsrl_sb3.safety.cblf import CBLFConfig
from gbsrl_sb3.safety.wrappers import screen_rows

th.set_num_threads(1)
ROWS = ("nearest", "full")
"""Values of ``--rows``: the ego and its K nearest robots within R_c, or every robot of the world."""
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
"""Values of ``--clock``."""


def load_policy(run: Path):
    """(policy, screen config kwargs) of a run, or a fresh zoo-sized graph policy and the zoo's screen."""
    if (run / "model.zip").is_file():
        from gbsrl_sb3.run.build import load_trained

        cfg, model = load_trained(run)
        return model.policy, cfg.screen or {}
    from stable_baselines3 import PPO

    from gbsrl_sb3.nn.policies import GraphActorCriticPolicy
    from gbsrl_sb3.vec_env import make_vec_env

    venv = make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=4), 1, seed=0)
    kwargs = dict(actor="attention", critic="gat", d_model=64, n_heads=4, gat_layers=2, critic_graph="full")
    return PPO(GraphActorCriticPolicy, venv, policy_kwargs=kwargs, n_steps=8, batch_size=8).policy, {"horizon_steps": 5}


def world(n: int, rows: str) -> ScenarioConfig:
    """The scenario of ``n`` robots: the task rule's grown world (the training world at its own N).

    :param n: robots
    :param rows: one of :data:`ROWS`
    """
    train = load_scenario("random")
    if rows == "nearest":
        keys = grown_world(train, n, rule="task") if n > train.n_agents else {"max_neighbours": train.n_max - 1}
    else:
        keys = {k: v for k, v in grown_world(train, n, rule="task").items() if k != "max_neighbours"} \
            if n > train.n_agents else {}
        keys["n_max"] = max(n, train.n_max)
    return load_scenario("random", **keys)


def measure(n: int, rows: str, run: Path, reps: int, clock: str = "wall") -> dict:
    """One N's costs (ms per step) and this process's peak resident memory (MB)."""
    policy, screen_kwargs = load_policy(run)
    scenario = world(n, rows)
    env = coop_nav_v0.parallel_env(scenario)
    obs, _ = env.reset(seed=0)
    block = np.stack(list(obs.values()))
    pol = with_layout(policy, scenario.obs_layout)  # more slots, or nearest rows
    config = CBLFConfig.from_env(env, **screen_kwargs)
    adapter = ScreenAdapter.for_layout(env.layout, env.robot, env.lidar)
    actions = pol.predict(block, deterministic=True)[0]
    still = dict(zip(env.agents, np.tile(np.array([-1.0, 0.0], np.float32), (n, 1))))  # stand still: no episode end

    def env_step() -> None:
        env.step(still)
        if not env.agents:
            env.reset(seed=0)

    def screen() -> None:
        screen_rows(actions, adapter.scan_fn(block), config, adapter.to_unicycle, adapter.from_unicycle)

    def critic() -> None:
        with th.no_grad():
            pol.predict_values(pol.obs_to_tensor(block)[0])

    costs = [median_ms(fn, reps, warmup=2, clock=CLOCKS[clock])
             for fn in (env_step, lambda: pol.predict(block, deterministic=True), screen, critic)]
    return {"n": n, "rows": rows, "width": scenario.width, "row": block.shape[1], "env": costs[0], "policy": costs[1],
            "screen": costs[2], "critic": costs[3], "mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def child(n: int, rows: str, run: Path, reps: int, clock: str) -> dict:
    """:func:`measure` in a fresh process, so that its peak memory is that N's alone."""
    out = subprocess.run([sys.executable, __file__, "--child", str(n), "--rows", rows, "--run", str(run),
                          "--reps", str(reps), "--clock", clock], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, default=Path("results/runs/ours/seed0"), help="a trained run dir")
    parser.add_argument("--n", type=int, nargs="+", default=[4, 16, 64, 256, 1024], help="team sizes")
    parser.add_argument("--rows", nargs="+", default=["nearest"], choices=ROWS, help="observation rows")
    parser.add_argument("--reps", type=int, default=20, help="timed calls per cell")
    parser.add_argument("--clock", default="wall", choices=sorted(CLOCKS), help="what a call's time is")
    parser.add_argument("--max-full", type=int, default=256, help="largest N timed with full rows (memory: N^3)")
    parser.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        print(json.dumps(measure(args.child, args.rows[0], args.run, args.reps, args.clock)))
        return
    print(f"policy from {args.run if (args.run / 'model.zip').is_file() else 'a fresh init'}; "
          f"one thread, median of {args.reps} calls, {args.clock} time")
    print(f"{'rows':>7} {'N':>5} {'world m':>8} {'row':>7} | {'env ms':>8} {'policy ms':>9} {'screen ms':>9} "
          f"{'total ms':>8} | {'us/robot-step':>13} | x per robot vs first N: {'env':>5} {'policy':>6} {'screen':>6} | "
          f"{'critic ms':>9} | {'MB':>6}")
    for rows in args.rows:
        base = None
        for n in args.n:
            if rows == "full" and n > args.max_full:
                gb = n * ObsLayout(n, 36).size * 12 / 1e9  # the rows (float32) and the env's gather index (int64)
                print(f"{rows:>7} {n:>5}  skipped: full rows need about {gb:.0f} GB here (--max-full {args.max_full})")
                continue
            r = child(n, rows, args.run, args.reps, args.clock)
            per = [r[k] / n for k in ("env", "policy", "screen")]
            base = base or per
            ratio = [p / b for p, b in zip(per, base)]
            print(f"{rows:>7} {n:>5} {r['width']:>8.1f} {r['row']:>7} | {r['env']:>8.2f} {r['policy']:>9.2f} "
                  f"{r['screen']:>9.2f} {r['env'] + r['policy'] + r['screen']:>8.2f} | {1000 * sum(per):>13.1f} | "
                  f"{'':>23}{ratio[0]:>5.2f} {ratio[1]:>6.2f} {ratio[2]:>6.2f} | {r['critic']:>9.2f} | {r['mb']:>6.0f}",
                  flush=True)


if __name__ == "__main__":
    main()
