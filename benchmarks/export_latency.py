"""Latency of the exported controller (gbsrl_sb3.export.runtime) against SB3 ``predict``, per robot-step.

Run: ``.venv/bin/python benchmarks/export_latency.py [--run results/runs/ours/seed0] [--calls 200]``.
Exports the run into a temporary folder, collects observation rows by stepping 8 worlds of 4
robots with the run's own (screened) controller, then times, for batches of 1, 4 and 32 rows:

* SB3 ``model.predict(rows, deterministic=True)``;
* SB3 predict + screen: the built-in controller (:func:`gbsrl_sb3.run.build.make_controller`);
* the ONNX runtime's actor (``Controller.policy_actions``);
* the ONNX runtime's actor + screen (``Controller.act``: what a robot runs).

One thread for torch and for onnxruntime. The four are timed round-robin, ``--repeats`` times
``--calls`` calls each, on the same rows; the median is printed, in microseconds per robot-step
(per call / batch size), with ratios to SB3 predict of the same run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch as th

from gbsrl_sb3.export.exporter import export_run
from gbsrl_sb3.export.runtime import Controller
from gbsrl_sb3.run.build import load_trained, make_controller, make_env_fn

BATCHES = (1, 4, 32)


def collect_rows(cfg: object, model: object, n_worlds: int = 8, steps: int = 40) -> np.ndarray:
    """``[R, obs_dim]`` rows met by the run's controller in ``n_worlds`` worlds of the training N."""
    worlds = [make_env_fn(cfg)() for _ in range(n_worlds)]
    act = make_controller(model, cfg, worlds[0])
    obs = [w.reset(seed=k)[0] for k, w in enumerate(worlds)]
    rows = []
    for t in range(steps):
        for k, world in enumerate(worlds):
            if not world.agents:
                obs[k] = world.reset(seed=1000 + t * n_worlds + k)[0]
            r = np.stack(list(obs[k].values()))
            rows.append(r)
            obs[k] = world.step(dict(zip(world.agents, act(r)[0])))[0]
    return np.concatenate(rows)


def time_calls(fn: Callable[[np.ndarray], object], batches: list[np.ndarray]) -> float:
    """Seconds per call of ``fn`` over ``batches`` (one call each)."""
    t0 = time.perf_counter()
    for b in batches:
        fn(b)
    return (time.perf_counter() - t0) / len(batches)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", default="results/runs/ours/seed0", help="a trained run dir (with a screen)")
    parser.add_argument("--calls", type=int, default=200, help="calls per measurement")
    parser.add_argument("--repeats", type=int, default=5, help="round-robin measurements (median printed)")
    args = parser.parse_args()
    th.set_num_threads(1)
    cfg, model = load_trained(args.run)
    with tempfile.TemporaryDirectory() as tmp:
        result = export_run(args.run, Path(tmp) / "controller.onnx")
        controller = Controller.load(result.onnx, threads=1)
    builtin = make_controller(model, cfg, make_env_fn(cfg)())
    rows = collect_rows(cfg, model)
    screened = controller.screen_config is not None
    methods: dict[str, Callable[[np.ndarray], object]] = {
        "SB3 predict": lambda r: model.predict(r, deterministic=True),
        "SB3 predict + screen": builtin,
        "ONNX actor": controller.policy_actions,
        "ONNX actor + screen": controller.act,
    }
    if not screened:
        print(f"{args.run} has no screen: the '+ screen' columns time the actor alone")
    rate = float(np.mean(controller.act(rows).intervened)) if screened else float("nan")
    print(f"{args.run}: {len(rows)} rows of {make_env_fn(cfg)().config.n_agents}-robot worlds, screen intervened "
          f"on {rate:.1%}; torch {th.__version__}, 1 thread each; median of {args.repeats} x {args.calls} calls")
    print(f"{'batch':>5} " + " ".join(f"{m:>21}" for m in methods) + "   (us per robot-step; x SB3 predict)")
    rng = np.random.default_rng(0)
    for size in BATCHES:
        starts = rng.integers(0, len(rows) - size, args.calls)
        batches = [np.ascontiguousarray(rows[s : s + size]) for s in starts]
        for fn in methods.values():  # warm-up
            fn(batches[0])
        samples: dict[str, list[float]] = {m: [] for m in methods}
        for _ in range(args.repeats):
            for name, fn in methods.items():
                samples[name].append(time_calls(fn, batches))
        us = {m: float(np.median(s)) * 1e6 / size for m, s in samples.items()}
        base = us["SB3 predict"]
        print(f"{size:>5} " + " ".join(f"{us[m]:>10.1f} ({us[m] / base:>5.2f}x)  " for m in methods))


if __name__ == "__main__":
    main()
