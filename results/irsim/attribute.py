"""Attribute the sim-to-sim gap of results/irsim/README.md: the built-in evaluation once more, with
ir-sim's forward-Euler kinematics in place of the exact arc, compared trial by trial with ir-sim.

    .venv/bin/python results/irsim/attribute.py          # about 2 minutes on 2 cores

Reads ``irsim_episodes.csv`` and ``builtin_episodes.csv`` beside this file, writes
``builtin_euler_episodes.csv`` and prints one line per variant. A diagnostic only: the env keeps
its exact integration (``envs.geometry.integrate_unicycle``); the Euler step is swapped in for
this process.
"""

from __future__ import annotations

import contextlib
import csv
from collections.abc import Iterator
from pathlib import Path

import numpy as np

import envs.engine
from envs.geometry import wrap_angle
from gbsrl_sb3.run.build import load_trained
from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE, run_trials
from gbsrl_sb3.run.irsim_eval import seeded_env_fn
from gbsrl_sb3.store.rundir import write_csv

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
RUN = ROOT / "results" / "runs" / "ours" / "seed0"
WORLD = ROOT / "tests" / "data" / "irsim" / "eval_random4.yaml"
COLUMNS = ("trial", "env_seed", "outcome", "length", "team_return", "min_separation", "interventions", "moving_steps")


def euler(pose: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """ir-sim 2.12's ``differential_kinematics``: one step along the heading at its start.

    :param pose: ``[..., R, 3]`` poses
    :param v: ``[..., R]`` linear velocities
    :param w: ``[..., R]`` angular velocities
    :param dt: time step
    """
    out = np.empty_like(pose)
    out[..., 0] = pose[..., 0] + v * dt * np.cos(pose[..., 2])
    out[..., 1] = pose[..., 1] + v * dt * np.sin(pose[..., 2])
    out[..., 2] = wrap_angle(pose[..., 2] + w * dt)
    return out


@contextlib.contextmanager
def euler_kinematics() -> Iterator[None]:
    """Swap the engine's exact arc for the Euler step while the block runs."""
    exact = envs.engine.integrate_unicycle
    envs.engine.integrate_unicycle = euler
    try:
        yield
    finally:
        envs.engine.integrate_unicycle = exact


def read(name: str) -> list[dict]:
    """The trial rows of an episodes CSV beside this file."""
    with open(HERE / name, newline="") as f:
        return list(csv.DictReader(f))


def compare(name: str, trials: list[dict], irsim: list[dict]) -> str:
    """One line: outcome counts, and the trials with ir-sim's outcome / outcome and length."""
    outcomes = [str(t["outcome"]) for t in trials]
    counts = ", ".join(f"{o} {outcomes.count(o)}" for o in ("success", "collision", "timeout"))
    same = [str(t["outcome"]) == r["outcome"] for t, r in zip(trials, irsim, strict=True)]
    exact = [s and int(t["length"]) == int(r["length"]) for s, t, r in zip(same, trials, irsim, strict=True)]
    differ = [int(r["trial"]) for s, r in zip(same, irsim, strict=True) if not s]
    return (f"{name:<22} {counts}; ir-sim's outcome in {sum(same)}, and its length in {sum(exact)} of "
            f"{len(trials)}; other outcome in trials {differ}")


def main() -> None:
    irsim, arc = read("irsim_episodes.csv"), read("builtin_episodes.csv")
    cfg, model = load_trained(RUN)
    seeds = [EVAL_SEED_BASE + int(r["trial"]) for r in irsim]
    with euler_kinematics():
        trials = run_trials(model, cfg, seeds, env_of=seeded_env_fn(WORLD, arrival_distance=1.0))
    write_csv(HERE / "builtin_euler_episodes.csv", trials, COLUMNS)
    print(compare("ir-sim", irsim, irsim))
    print(compare("built-in (exact arc)", arc, irsim))
    print(compare("built-in, Euler step", trials, irsim))


if __name__ == "__main__":
    main()
