"""Success per seed and per scenario, for a before / after comparison of run dirs (issue 27).

Run: ``.venv/bin/python benchmarks/seed_table.py --runs before='results/before_suite_hard/ours/seed*'
--runs after='results/runs/ours/seed*' [--variant after=guide-map] [--arrival 1.0] [--no-screen] [-o seeds.md]``.

Each group of run dirs is read from its ``eval_<scenario>.csv`` files (``gbsrl evaluate
--scenario ...``; with ``--no-screen``, ``eval_<scenario>_noscreen.csv``; with ``--variant
LABEL=PART``, that group's ``eval_<scenario>_PART.csv`` and ``eval_PART.csv``, e.g. ``PART`` =
``screen-escape-side-open_guide-map`` for ``--screen-set escape_side=open --guide map``) at one arrival
distance. The table has one row per seed of each group (the success rate of each scenario), then
the group's mean over seeds with its 95% stratified-bootstrap interval and its worst seed
(``gbsrl_sb3.report.stats.seed_estimates``, the tables' own statistics), then its collision rate.
A scenario that a run was not evaluated on reads ``-``.
"""

from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from envs.scenario import load_scenario, scenario_names  # noqa: E402
from gbsrl_sb3.report.markdown import percent  # noqa: E402
from gbsrl_sb3.report.stats import seed_estimates  # noqa: E402
from gbsrl_sb3.store.rundir import read_eval_file, read_scenario_evals  # noqa: E402


def group_cells(run_dirs: list[Path], arrival: float, unscreened: bool,
                variant: str = "") -> dict[int, dict[str, dict[str, float]]]:
    """The metrics of each seed's cells at ``arrival``, by seed then scenario.

    :param run_dirs: the group's run dirs
    :param arrival: the arrival distance in metres
    :param unscreened: read the evaluations of the policy alone
    :param variant: read the files ``eval_<scenario>_<variant>.csv`` and ``eval_<variant>.csv`` instead ("": the plain ones)
    :raises ValueError: when two run dirs of the group hold the same seed
    """
    out: dict[int, dict[str, dict[str, float]]] = {}
    for run in run_dirs:
        if variant:
            # a row counts only in its scenario's own file, so that with PART = guide-map the files of
            # another screen with the guide (eval_door_screen-..._guide-map.csv) are not read as well
            found = [r for path in sorted(run.glob(f"eval*{variant}.csv")) for r in read_eval_file(path)
                     if path.name in (f"eval_{variant}.csv", f"eval_{r.scenario}_{variant}.csv")]
        else:
            found = read_scenario_evals(run, unscreened)
        rows = [r for r in found if abs(r.arrival_distance - arrival) < 1e-6]
        seeds = {r.seed for r in rows}
        for seed in seeds:
            if seed in out:
                raise ValueError(f"--runs: {run} holds seed {seed}, which another run dir of its group holds too")
            out[seed] = {r.scenario: r.metrics for r in rows if r.seed == seed}
    return dict(sorted(out.items()))


def markdown(groups: dict[str, dict[int, dict[str, dict[str, float]]]], scenarios: list[str]) -> str:
    """The table: per group, a row per seed, then the mean [interval] (worst seed) and the collision rate."""
    lines = ["| runs | seed | " + " | ".join(scenarios) + " |", "|" + "---|" * (2 + len(scenarios))]
    for label, seeds in groups.items():
        for seed, cells in seeds.items():
            texts = [percent(cells[s]["success_rate"]) if s in cells else "-" for s in scenarios]
            lines.append(f"| {label} | {seed} | " + " | ".join(texts) + " |")
        success = {s: [c[s]["success_rate"] for c in seeds.values() if s in c] for s in scenarios}
        est = seed_estimates({s: v for s, v in success.items() if v})
        texts = []
        for s in scenarios:
            values = success[s]
            if not values:
                texts.append("-")
            elif len(values) == 1:
                texts.append(percent(values[0]))
            else:
                e = est[s]
                texts.append(f"**{percent(e.mean)}** [{percent(e.lo)}, {percent(e.hi)}] ({percent(min(values))})")
        lines.append(f"| {label} | mean [95%] (worst) | " + " | ".join(texts) + " |")
        collisions = [sum(c[s]["collision_rate"] for c in seeds.values() if s in c) / len(success[s])
                      if success[s] else None for s in scenarios]
        lines.append(f"| {label} | collisions, mean | "
                     + " | ".join("-" if c is None else percent(c) for c in collisions) + " |")
    return "\n".join(lines) + "\n"


def _is_mixture(scenario: str) -> bool:
    """Whether ``scenario`` (an evaluation's scenario column) is a shipped mixture: its row is the
    run's Table I (``eval.csv``), not a column of the per-scenario table."""
    return scenario in scenario_names() and load_scenario(scenario).layout == "mixture"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", action="append", required=True, metavar="LABEL=GLOB",
                        help="a group of run dirs under a label, e.g. after='results/runs/ours/seed*'; repeatable")
    parser.add_argument("--variant", action="append", default=[], metavar="LABEL=PART",
                        help="the group LABEL's files are eval_<scenario>_PART.csv (and eval_PART.csv), e.g. "
                             "guided=screen-escape-side-open_guide-map; repeatable")
    parser.add_argument("--arrival", type=float, default=1.0, help="arrival distance in metres (default: 1.0)")
    parser.add_argument("--no-screen", action="store_true", help="the policy alone (eval_<scenario>_noscreen.csv)")
    parser.add_argument("--scenarios", nargs="+", default=None,
                        help="columns, in order (default: every scenario found, first appearance first)")
    parser.add_argument("-o", "--output", default=None, help="Markdown file to write (default: print)")
    args = parser.parse_args(argv)
    variants = dict(item.partition("=")[::2] for item in args.variant)
    groups = {}
    for item in args.runs:
        label, sep, pattern = item.partition("=")
        if not (sep and label and pattern):
            parser.error(f"--runs {item!r}: expected LABEL=GLOB, e.g. after='results/runs/ours/seed*'")
        runs = sorted(Path(p) for p in glob.glob(pattern) if Path(p).is_dir())
        if not runs:
            parser.error(f"--runs {item!r}: no run dir matches {pattern!r}")
        groups[label] = group_cells(runs, args.arrival, args.no_screen, variants.get(label, ""))
        if not groups[label]:
            part = f"_{variants[label]}" if label in variants else "_noscreen" if args.no_screen else ""
            parser.error(f"--runs {item!r}: no eval_<scenario>{part}.csv at {args.arrival} m in {len(runs)} run dir(s)")
    unknown = sorted(set(variants) - set(groups))
    if unknown:
        parser.error(f"--variant: no --runs group is labelled {unknown[0]!r} (groups: {list(groups)})")
    found = list(dict.fromkeys(s for seeds in groups.values() for cells in seeds.values() for s in cells))
    scenarios = args.scenarios or [s for s in found if not _is_mixture(s)]
    text = markdown(groups, scenarios)
    if args.output:
        Path(args.output).write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
