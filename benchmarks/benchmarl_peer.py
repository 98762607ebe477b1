"""End-to-end training throughput on one core: ``gbsrl train zoo/ours.yml`` beside BenchMARL's MAPPO on VMAS navigation.

Run: ``.venv/bin/python benchmarks/benchmarl_peer.py [--timesteps 40960] [--frames 60000] [--config zoo/ours.yml]
[--benchmarl-python PATH] [--side-by-side]``.

Both sides train from scratch, one process each, pinned to one core where the OS allows it
(``os.sched_setaffinity``), with one torch / OpenMP thread, and the figure is **agent-steps per
second** of the whole training loop (rollouts, the screen, the updates):

- **ours**: ``gbsrl train CONFIG --timesteps T`` into a temporary run dir; the rate is the agent-steps
  trained (a row per robot) over the training's ``wall_seconds`` in ``meta.json``: every rollout and
  every update, the last one included (SB3's ``time/fps`` is logged before the last update), after a
  short first run that leaves numba's compiled screen in its cache (a one-off of about 20 s on a fresh
  checkout, which would otherwise count in a 40k-step measurement);
- **BenchMARL** (1.5.2, with VMAS and TorchRL; a benchmark-only install, ``pip install benchmarl vmas``,
  never a dependency of this package): ``Experiment(task=VmasTask.NAVIGATION, MappoConfig,
  MlpConfig, MlpConfig)`` on CPU for ``--frames`` frames (BenchMARL's frames are env steps of one
  agent team), no evaluation, no logger, no rendering; the rate is ``frames x n_agents / wall``.
  ``--benchmarl-python`` names the interpreter of a separate virtual environment that holds them
  (``python -m venv bm && bm/bin/pip install -c constraints.txt torch benchmarl==1.5.2 vmas``, so that
  pip keeps the torch on disk), run as a child process on the same core.

Without BenchMARL (as in this package's own environment) its row says so and the script still
measures ours, exit status 0. The issue-29 figures to beat: ours 5,834 agent-steps/s vs BenchMARL
856 on one core (6.8x); goal >= 10x. Timings on a shared machine vary: run both in one call.

On a shared 2-core VM the machine's speed swings by 20-30% from minute to minute, and a 40k-step
training of ours (15-25 s) samples one moment of it while BenchMARL's run (about 7 min) averages
over many. ``--side-by-side`` times both over the same minutes: BenchMARL on the first core, and
meanwhile ours on the second, trained again and again; ours' figure is the median of the trainings
that ran entirely while BenchMARL ran. Both then share the machine (its memory, and its two cores
where they are hyperthreads of one), so both run slower than alone.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def one_core() -> None:
    """Pin this process (and its children) to one core and one thread, where the OS allows it."""
    os.environ.update(ONE_THREAD)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def ours(config: str, timesteps: int) -> tuple[float, float]:
    """(agent-steps/s of SB3's last ``time/fps``, wall seconds) of ``gbsrl train config`` for ``timesteps``."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "gbsrl_sb3", "train", config, "--timesteps", str(timesteps), "--run-dir",
                        str(run_dir), "--no-progress", "--log-every", "-1"], check=True, cwd=ROOT,
                       env={**os.environ, **ONE_THREAD}, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        segment = json.loads((run_dir / "meta.json").read_text())["segments"][-1]
        return segment["timesteps"] / segment["wall_seconds"], wall


def benchmarl_available(python: str | None = None) -> bool:
    """Whether BenchMARL and VMAS import here, or in the interpreter ``python``."""
    if python is None:
        return all(importlib.util.find_spec(name) is not None for name in ("benchmarl", "vmas"))
    return subprocess.run([python, "-c", "import benchmarl, vmas"], capture_output=True).returncode == 0


def benchmarl_in(python: str, frames: int) -> tuple[float, float]:
    """:func:`benchmarl` in the interpreter ``python`` (a child process of this one, on its core)."""
    return benchmarl_result(subprocess.run(benchmarl_command(python, frames), check=True, text=True, capture_output=True,
                                           env={**os.environ, **ONE_THREAD}).stdout)


def benchmarl_command(python: str, frames: int) -> list[str]:
    """The command line of this script's BenchMARL child in the interpreter ``python``."""
    return [python, __file__, "--only-benchmarl", "--frames", str(frames)]


def benchmarl_result(stdout: str) -> tuple[float, float]:
    """(agent-steps/s, wall seconds) from the last line the BenchMARL child printed."""
    rate, wall = json.loads(stdout.strip().splitlines()[-1])
    return rate, wall


def side_by_side(config: str, timesteps: int, python: str, frames: int, cores: list[int]) -> tuple[list[float], float]:
    """BenchMARL on ``cores[0]`` and, meanwhile, ``gbsrl train`` again and again on ``cores[1]``, so
    that both are timed over the same minutes of the machine.

    :return: the agent-steps/s of each of our trainings that ran entirely while BenchMARL ran, and BenchMARL's
    """
    child = subprocess.Popen(benchmarl_command(python, frames), text=True, stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, env={**os.environ, **ONE_THREAD})  # it pins itself to cores[0]
    os.sched_setaffinity(0, {cores[1]})
    rates = []
    while child.poll() is None:
        rate, _ = ours(config, timesteps)
        if child.poll() is None:  # ended before BenchMARL did
            rates.append(rate)
    out, _ = child.communicate()
    if child.returncode:
        raise SystemExit(f"the BenchMARL child failed (exit status {child.returncode})")
    return rates, benchmarl_result(out)[0]


def benchmarl(frames: int) -> tuple[float, float]:
    """(agent-steps/s, wall seconds) of BenchMARL's MAPPO on VMAS navigation for ``frames`` frames, CPU."""
    import torch
    from benchmarl.algorithms import MappoConfig
    from benchmarl.environments import VmasTask
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    torch.set_num_threads(1)
    config = ExperimentConfig.get_from_yaml()
    config.sampling_device = config.train_device = "cpu"
    config.max_n_frames, config.max_n_iters = frames, None
    config.evaluation, config.render, config.loggers, config.create_json = False, False, [], False
    config.checkpoint_interval = 0
    task = VmasTask.NAVIGATION.get_from_yaml()
    n_agents = int(task.config.get("n_agents", 3))
    with tempfile.TemporaryDirectory() as tmp:
        config.save_folder = tmp
        experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                                model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
                                seed=0, config=config)
        t0 = time.perf_counter()
        experiment.run()
        wall = time.perf_counter() - t0
    return frames * n_agents / wall, wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="zoo/ours.yml", help="our training config")
    parser.add_argument("--timesteps", type=int, default=40960,
                        help="our agent-steps (whole rollouts: 8 x 256 x 4 = 8192 each)")
    parser.add_argument("--frames", type=int, default=60000, help="BenchMARL frames (one batch of its navigation default)")
    parser.add_argument("--benchmarl-python", default=None,
                        help="the interpreter of a separate venv with benchmarl and vmas (default: this one)")
    parser.add_argument("--no-warmup", action="store_true",
                        help="measure ours without a first short run (that fills numba's cache of the compiled screen)")
    parser.add_argument("--side-by-side", action="store_true",
                        help="BenchMARL on one core and ours, again and again, on a second one meanwhile: both timed over "
                             "the same minutes (needs two cores and --benchmarl-python)")
    parser.add_argument("--only-benchmarl", action="store_true", help=argparse.SUPPRESS)  # the child of --benchmarl-python
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
    one_core()
    if args.only_benchmarl:
        print(json.dumps(benchmarl(args.frames)))
        return 0
    if args.side_by_side:
        if len(cores) < 2 or args.benchmarl_python is None or not benchmarl_available(args.benchmarl_python):
            raise SystemExit("--side-by-side needs two cores and --benchmarl-python with benchmarl and vmas")
        os.sched_setaffinity(0, {cores[1]})
        ours(args.config, 8192)  # numba's cache, as below
        os.sched_setaffinity(0, {cores[0]})  # the child inherits it, and pins itself to it
        rates, peer = side_by_side(args.config, args.timesteps, args.benchmarl_python, args.frames, cores)
        if not rates:
            raise SystemExit("no training of ours ran entirely while BenchMARL ran: lower --timesteps")
        rate = float(np.median(rates))
        print(f"{'ours':10s} {args.config:22s} {rate:>10,.0f} agent-steps/s  (median of {len(rates)} trainings of "
              f"{args.timesteps} agent-steps on core {cores[1]}: {', '.join(f'{r:,.0f}' for r in rates)})")
        print(f"{'BenchMARL':10s} {'mappo / vmas navigation':22s} {peer:>10,.0f} agent-steps/s  "
              f"({args.frames} frames on core {cores[0]}, meanwhile)")
        print(f"ratio: {rate / peer:.1f}x (goal >= 10x)")
        return 0
    if not args.no_warmup:  # numba compiles the screen's loops on their first call and caches them: a one-off
        ours(args.config, 8192)
    rate, wall = ours(args.config, args.timesteps)
    print(f"{'ours':10s} {args.config:22s} {rate:>10,.0f} agent-steps/s  ({args.timesteps} agent-steps, {wall:.0f} s wall)")
    if not benchmarl_available(args.benchmarl_python):
        where = args.benchmarl_python or sys.executable
        print(f"{'BenchMARL':10s} {'mappo / vmas navigation':22s} skipped: benchmarl and vmas do not import in {where} "
              "(a benchmark-only install: pip install benchmarl vmas, or --benchmarl-python)")
        return 0
    peer, wall = benchmarl(args.frames) if args.benchmarl_python is None else benchmarl_in(args.benchmarl_python, args.frames)
    print(f"{'BenchMARL':10s} {'mappo / vmas navigation':22s} {peer:>10,.0f} agent-steps/s  "
          f"({args.frames} frames, {wall:.0f} s wall)")
    print(f"ratio: {rate / peer:.1f}x (goal >= 10x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
