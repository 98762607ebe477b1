"""Cost of one control step as the team grows: env, policy and screen, per step and per robot.

Run: ``.venv/bin/python benchmarks/scale_cost.py [--run results/runs/ours/seed0] [--n 4 8 16 32 64]``.

Each N is one world grown at the training density (``gbsrl_sb3.run.scale.grown_world``: 4
robots and 4 obstacles per 36 m^2), the run's policy rebuilt for ``n_max = N`` with the same
weights (``with_layout``), and the run's screen. Timed on one thread, median of repeated calls:
``env`` = one ``step`` of the PettingZoo world (LiDAR, collisions, reward, the N rows of
``N x n_max`` slots), ``policy`` = ``predict`` of the N rows, ``screen`` = the screen of the N
rows. The observation row grows as O(N^2) (the adjacency block), the critic's attention as
O(N^2) per row; the column ``x per robot`` is each cost per robot over that at N = 4.
Without the shipped run (``--run`` missing) a fresh ``GraphActorCriticPolicy`` with the zoo's
settings is timed instead.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch as th
from policy_cost import median_ms  # this directory: wall time, median after warm-up calls

from envs import coop_nav_v0
from envs.scenario import load_scenario
from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.run.scale import grown_world, with_layout
from gbsrl_sb3.safety.adapter import ScreenAdapter
from gbsrl_sb3.safety.cblf import CBLFConfig
from gbsrl_sb3.safety.wrappers import screen_rows

th.set_num_threads(1)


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


def measure(n: int, policy, screen_kwargs: dict, reps: int) -> tuple[float, int, tuple[float, float, float]]:
    """(world side, row length, (env, policy, screen) ms per step) for a grown world of n robots."""
    train = load_scenario("random")
    scenario = load_scenario("random", **grown_world(train, n)) if n > train.n_agents else train
    env = coop_nav_v0.parallel_env(scenario)
    obs, _ = env.reset(seed=0)
    rows = np.stack(list(obs.values()))
    pol = with_layout(policy, ObsLayout(scenario.n_max, scenario.lidar.n_beams))
    config = CBLFConfig.from_env(env, **screen_kwargs)
    adapter = ScreenAdapter.for_layout(env.layout, env.robot, env.lidar)
    actions = pol.predict(rows, deterministic=True)[0]
    still = dict(zip(env.agents, np.tile(np.array([-1.0, 0.0], np.float32), (n, 1))))  # stand still: no episode end

    def env_step() -> None:
        env.step(still)
        if not env.agents:
            env.reset(seed=0)

    def screen() -> None:
        screen_rows(actions, adapter.scan_fn(rows), config, adapter.to_unicycle, adapter.from_unicycle)

    costs = tuple(median_ms(fn, reps, warmup=2) for fn in (env_step, lambda: pol.predict(rows, deterministic=True), screen))
    return scenario.width, rows.shape[1], costs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, default=Path("results/runs/ours/seed0"), help="a trained run dir")
    parser.add_argument("--n", type=int, nargs="+", default=[4, 8, 16, 32, 64], help="team sizes")
    parser.add_argument("--reps", type=int, default=30, help="timed calls per cell")
    args = parser.parse_args()
    policy, screen_kwargs = load_policy(args.run)
    rows_out, base = [], None
    for n in args.n:
        width, size, costs = measure(n, policy, screen_kwargs, args.reps)
        per_robot = [c / n for c in costs]
        base = base or per_robot
        rows_out.append((n, width, size, costs, [p / b for p, b in zip(per_robot, base)]))
    print(f"policy: {type(policy).__name__} from {args.run if (args.run / 'model.zip').is_file() else 'a fresh init'}")
    print(f"{'N':>3} {'world m':>8} {'row':>6} | {'env ms':>7} {'policy ms':>9} {'screen ms':>9} {'total ms':>8} | "
          f"x per robot vs N={args.n[0]}: {'env':>5} {'policy':>6} {'screen':>6}")
    for n, width, size, costs, ratio in rows_out:
        print(f"{n:>3} {width:>8.1f} {size:>6} | {costs[0]:>7.2f} {costs[1]:>9.2f} {costs[2]:>9.2f} {sum(costs):>8.2f} | "
              f"{'':>20}{ratio[0]:>5.2f} {ratio[1]:>6.2f} {ratio[2]:>6.2f}")


if __name__ == "__main__":
    main()
