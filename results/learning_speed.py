"""Learning speed of run dirs, read from their monitor.csv: agent-steps (and training seconds) until
the rolling success over 100 world episodes first reaches 90%, and the success / collision share of
the last 300 world episodes before a budget (default 1M agent-steps), for comparing runs of
different lengths at an equal budget.

    python results/learning_speed.py results/random/runs/ours/seed0 results/random/before/ours/seed0 ...
"""

from __future__ import annotations

import argparse

from gbsrl_sb3.report.efficiency import run_efficiency
from gbsrl_sb3.store.rundir import read_monitor_rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+")
    parser.add_argument("--budget", type=int, default=1_000_000, help="agent-steps of the equal-budget window")
    args = parser.parse_args()
    print(f"{'run':<40} {'to 90%':>10} {'seconds':>8} {'succ@budget':>12} {'coll@budget':>12}")
    for run in args.run_dirs:
        rows = read_monitor_rows(f"{run}/monitor.csv").dicts()
        fig = run_efficiency([float(r["timesteps"]) for r in rows], [float(r["t"]) for r in rows],
                             [r["outcome"] for r in rows], budget=max(float(rows[-1]["timesteps"]), 1.0))
        window = [r["outcome"] for r in rows if int(r["timesteps"]) <= args.budget][-300:]
        steps, secs = ((f"{int(fig['steps_to_90']):,}", f"{fig['seconds_to_90']:.0f}") if fig["reached_90"]
                       else ("never", "-"))
        print(f"{run:<40} {steps:>10} {secs:>8} {window.count('success') / len(window):>12.0%} "
              f"{window.count('collision') / len(window):>12.0%}")


if __name__ == "__main__":
    main()
