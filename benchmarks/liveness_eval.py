"""Lever (a) of issue 27: the screen's liveness layer on the committed models, without retraining.

Run: ``.venv/bin/python benchmarks/liveness_eval.py [--runs results/runs/ours/seed0 ...]
[--episodes 50] [--arrival 1.0] [--scenarios corridor swap ...] [--variant old new ...] [-o liveness.csv]``.

For every shipped run that has a ``model.zip``, every scenario and every *variant* of the
screen, the evaluation protocol's trials (:func:`gbsrl_sb3.run.evaluate.cell_setup` and ``cell_trials``, hence
:func:`gbsrl_sb3.run.evaluate.run_trials`: the same seeds ``EVAL_SEED_BASE + k``, the policy's mean
action, ``--arrival`` metres, the scenario's own robot count) with the run's configuration whose
screen settings are replaced (``dataclasses.replace(cfg, screen={**cfg.screen, **variant})``):

- ``old``: the run's own screen (``liveness="none"``, the paper's, for the runs of ``zoo/`` before 0.3);
- ``paper``: the paper's screen whatever the run trained with (``liveness="none"``, ``keep_r_safe=False``);
- ``new``: ``liveness="escape"`` (:mod:`gbsrl_sb3.safety.liveness`), its default parameters, ``keep_r_safe=False``;
- ``new+keep``: ``new`` with ``keep_r_safe=True`` (the stop stays verifiable, ``docs/screen.md``);
- ``open``: the run's own screen with ``liveness="escape"`` and ``escape_side="open"`` (an escape
  turns toward the clearly more open half of the scan, else to the right);
- ``open+r0.15``: ``open`` with the safety radius ``r_safe`` 0.15 m instead of 0.2 (a smaller margin
  round the predicted centre; the footprint's checks, hence the collision guarantee, are unchanged);
- ``open+r0.15+sp``: ``open+r0.15`` with ``stall_count="since_progress"`` (a stall counts the screened
  steps since the robot last made progress, not only those in a row);
- ``open+r0.15+nt``: ``open+r0.15`` with ``fallback_turn="nominal"`` (a robot the screen stops turns
  in place the way its policy asks, not toward the most open beam; an escaping robot still turns
  to its escape's side);
- ``open+r0.15+sp+nt``: both.

Scenarios: the suite's components (``envs/scenarios/suite.yaml``) and the held-out,
evaluation-only ``corridor_long``, ``swap_crowd`` and ``door`` (``envs/scenarios``).

The trials are played by the evaluation's own controller (:func:`gbsrl_sb3.run.build.make_controller`,
which keeps the liveness state per robot, reset per trial): what ``gbsrl evaluate`` plays with these
screen settings. The unverified robot-steps are the trial records' (the executed action's ``h < 0``,
of robots that had not arrived); the escapes begun are read from the controller, which
:func:`observed` only records as :func:`run_trials` builds it.

Columns: run, scenario, variant, N, episodes, success, collision, timeout (rates), avg_steps (of
the successes), unverified (robot-steps), escapes, min_h (the smallest h of eq. 8 of any executed
action of any robot, parked ones included, metres: an unverified stop keeps its one-step reach,
the first checkpoint's disk ``robot_radius + obstacle_speed dt``, while ``min_h > -(r_safe -
robot_radius - obstacle_speed dt)``, -0.078 m with the zoo's screen), wall_s.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from envs.scenario import load_scenario  # noqa: E402
from gbsrl_sb3.run import evaluate  # noqa: E402
from gbsrl_sb3.run.build import load_trained  # noqa: E402

HELD_OUT = ("corridor_long", "swap_crowd", "door")
"""Evaluation-only scenarios (``envs/scenarios``, not in ``suite.yaml``)."""
VARIANTS = {"old": {}, "paper": {"liveness": "none", "keep_r_safe": False},
            "new": {"liveness": "escape", "keep_r_safe": False}, "new+keep": {"liveness": "escape", "keep_r_safe": True},
            "open": {"liveness": "escape", "escape_side": "open"},
            "open+r0.15": {"liveness": "escape", "escape_side": "open", "r_safe": 0.15}}
"""Screen settings laid over the run's own, by name."""
VARIANTS |= {"open+r0.15+sp": {**VARIANTS["open+r0.15"], "stall_count": "since_progress"},
             "open+r0.15+nt": {**VARIANTS["open+r0.15"], "fallback_turn": "nominal"},
             "open+r0.15+sp+nt": {**VARIANTS["open+r0.15"], "stall_count": "since_progress", "fallback_turn": "nominal"}}
COLUMNS = ("run", "scenario", "variant", "n_agents", "episodes", "success", "collision", "timeout", "avg_steps",
           "unverified", "escapes", "min_h", "wall_s")


@contextlib.contextmanager
def observed(controllers: list):
    """:func:`run_trials` unchanged, each controller it builds appended to ``controllers``."""
    make_controller = evaluate.make_controller

    def build(*args: Any, **kwargs: Any) -> Any:
        controller = make_controller(*args, **kwargs)
        step, controller.min_h = controller.step, math.inf

        def watched(*a: Any, **k: Any) -> Any:
            out = step(*a, **k)
            if controller.last_h is not None and controller.last_h.size:
                controller.min_h = min(controller.min_h, float(controller.last_h.min()))
            return out

        controller.step = watched
        controllers.append(controller)
        return controller

    evaluate.make_controller = build
    try:
        yield
    finally:
        evaluate.make_controller = make_controller


def variant_cell(cfg: Any, model: Any, scenario: str, variant: str, n: int | None = None) -> tuple[Any, evaluate.CellSetup]:
    """The evaluation's configuration with the screen ``variant`` laid over the run's, and its cell on
    ``scenario`` (:func:`gbsrl_sb3.run.evaluate.cell_setup`).

    :param scenario: a name of ``envs/scenarios`` or a YAML file
    :param n: the robot count (None: the scenario's own)
    """
    where = scenario if Path(scenario).suffix else str(ROOT / "envs" / "scenarios" / f"{scenario}.yaml")
    run_cfg = dataclasses.replace(cfg, screen={**(cfg.screen or {}), **VARIANTS[variant]})
    evaluated = evaluate.eval_config(run_cfg, where)
    return evaluated, evaluate.cell_setup(model, run_cfg, evaluated, where, n=n)


def cell(run_dir: Path, cfg: Any, model: Any, scenario: str, variant: str, episodes: int, arrival: float,
         n_parallel: int) -> dict:
    """One (run, scenario, variant) cell: the protocol's trials and their figures."""
    evaluated, (world, overrides, actor) = variant_cell(cfg, model, scenario, variant)
    seeds = [evaluate.EVAL_SEED_BASE + k for k in range(episodes)]
    controllers: list = []
    t0 = time.perf_counter()
    with observed(controllers):
        trials = evaluate.cell_trials(actor, evaluated, "builtin", None, seeds, n_parallel, arrival, overrides)
    wall = time.perf_counter() - t0
    fig = evaluate.summarise(trials, True)
    escapes = sum(c.liveness.n_escapes for c in controllers if getattr(c, "liveness", None) is not None)
    min_h = min((c.min_h for c in controllers), default=math.inf)
    return {"run": f"{run_dir.parent.name}/{run_dir.name}", "scenario": scenario, "variant": variant,
            "n_agents": world.n_agents,
            "episodes": len(trials), "success": fig["success_rate"], "collision": fig["collision_rate"],
            "timeout": fig["timeout_rate"], "avg_steps": fig["avg_steps"],
            "unverified": sum(t.unverified for t in trials), "escapes": escapes,
            "min_h": min_h if math.isfinite(min_h) else math.nan, "wall_s": wall}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", nargs="+", default=sorted(str(p) for p in (ROOT / "results/runs/ours").glob("seed*")),
                        help="run dirs (those without a model.zip are skipped)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--arrival", type=float, default=1.0)
    parser.add_argument("--scenarios", nargs="+", default=None, help="default: the suite's components, then the held-out")
    parser.add_argument("--variant", nargs="+", default=["old", "new"], choices=sorted(VARIANTS))
    parser.add_argument("--parallel", type=int, default=10, help="worlds stepped together")
    parser.add_argument("-o", "--out", default=None, help="CSV to write")
    args = parser.parse_args(argv)
    scenarios = args.scenarios or [item.scenario for item in load_scenario("suite").mixture] + list(HELD_OUT)
    rows = []
    print(f"{'run':24s} {'scenario':14s} {'variant':9s} {'N':>2s} {'eps':>4s} {'success':>7s} {'coll':>5s} {'timeout':>7s} "
          f"{'steps':>6s} {'unverified':>10s} {'escapes':>7s} {'min_h':>7s} {'wall_s':>6s}", flush=True)
    for run in map(Path, args.runs):
        if not (run / "model.zip").is_file():
            print(f"{run}: no model.zip, skipped", flush=True)
            continue
        cfg, model = load_trained(run)
        for scenario in scenarios:
            for variant in args.variant:
                r = cell(run, cfg, model, scenario, variant, args.episodes, args.arrival, args.parallel)
                rows.append(r)
                print(f"{r['run']:24s} {scenario:14s} {variant:9s} {r['n_agents']:2d} {r['episodes']:4d} {r['success']:7.2f} "
                      f"{r['collision']:5.2f} {r['timeout']:7.2f} {r['avg_steps']:6.1f} {r['unverified']:10d} "
                      f"{r['escapes']:7d} {r['min_h']:7.3f} {r['wall_s']:6.1f}", flush=True)
    if args.out:
        with open(args.out, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    return 1 if any(r["collision"] > 0 for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
