"""Training throughput of a zoo config with and without the rollout's numpy actor, in one process.

Run: ``.venv/bin/python benchmarks/rollout_actor.py [--config zoo/ours.yml] [--rounds 5] [--steps 16384]``.

One model of the config (its env, screen, monitor and reward scaling, as ``gbsrl train`` builds
them), trained in turns of ``--steps`` agent-steps under two settings of the same policy:

- **numpy actor** (the default): the rollout's action means from :mod:`gbsrl_sb3.nn.numpy_actor`,
  SB3's Adam with ``foreach=True``;
- **torch actor**: ``policy.numpy_rollouts = False`` and SB3's Adam as SB3 makes it (a loop over
  the parameters): what the policy did before both.

The turns alternate, so the machine's drift (large on a shared 2-core VM: 20-30% from minute to
minute) hits both alike; the table gives each turn's agent-steps/s, the medians and the median of
the paired ratios. One core, one torch thread. The training itself is the same algorithm under both
(the weights differ only by float rounding and by the turns' order).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch as th

from gbsrl_sb3.run.build import build_vec_env, make_model
from gbsrl_sb3.run.config import import_path, load_config
from gbsrl_sb3.run.monitor import WorldMonitor
from gbsrl_sb3.run.train import reward_scaling


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="zoo/ours.yml")
    parser.add_argument("--rounds", type=int, default=5, help="turns of each setting")
    parser.add_argument("--steps", type=int, default=16384, help="agent-steps per turn")
    args = parser.parse_args()
    th.set_num_threads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    cfg = load_config(args.config)
    venv, probe = build_vec_env(cfg, cfg.n_worlds, cfg.seed)
    venv = WorldMonitor(venv, probe.config.n_agents)
    if cfg.scale_reward:
        venv = reward_scaling(venv, cfg)
    model = make_model(cfg, import_path(cfg.algo, "algo"), venv, probe)
    policy = model.policy
    if not hasattr(policy, "numpy_rollouts"):
        raise SystemExit(f"{args.config}: its policy has no numpy rollout actor (GraphActorCriticPolicy only)")
    lr = policy.optimizer.param_groups[0]["lr"]
    settings = {
        "numpy actor": (True, policy.optimizer),
        "torch actor": (False, th.optim.Adam(policy.parameters(), lr=lr, eps=1e-5)),  # SB3's Adam: a loop over parameters
    }
    model.learn(args.steps)  # warm-up: numba compiles the screen's loops, the buffers fill
    rates: dict[str, list[float]] = {name: [] for name in settings}
    for _ in range(args.rounds):
        for name, (numpy_rollouts, optimizer) in settings.items():
            policy.numpy_rollouts, policy.optimizer = numpy_rollouts, optimizer
            t0 = time.perf_counter()
            model.learn(args.steps, reset_num_timesteps=False)
            rates[name].append(args.steps / (time.perf_counter() - t0))
    print(f"{args.config}: {args.rounds} turns of {args.steps} agent-steps per setting, alternating; one core, one thread")
    print(f"{'setting':14s} {'agent-steps/s per turn':>40s} {'median':>8s}")
    for name, values in rates.items():
        print(f"{name:14s} {' '.join(f'{v:6.0f}' for v in values):>40s} {np.median(values):8.0f}")
    paired = np.array(rates["numpy actor"]) / np.array(rates["torch actor"])
    print(f"numpy / torch: median of the paired ratios {np.median(paired):.2f} (range {paired.min():.2f}-{paired.max():.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
