"""Success per seed and per scenario, for a before / after comparison of run dirs (issue 27).

Run: ``.venv/bin/python benchmarks/seed_table.py --runs before='results/before_suite_hard/ours/seed*'
--runs after='results/runs/ours/seed*' [--variant after=guide-map] [--arrival 1.0] [--no-screen] [--trials 50:150]
[-o seeds.md]``.

Each group of run dirs is read from its ``eval_<scenario>.csv`` files (``gbsrl evaluate
--scenario ...``; with ``--no-screen``, ``eval_<scenario>_noscreen.csv``; with ``--variant
LABEL=PART``, that group's ``eval_<scenario>_PART.csv`` and ``eval_PART.csv``, e.g. ``PART`` =
``screen-escape-side-open_guide-map`` for ``--screen-set escape_side=open --guide map``) at one arrival
distance. The table has one row per seed of each group (the success rate of each scenario), then
the group's mean over seeds with its 95% stratified-bootstrap interval and its worst seed
(``gbsrl_sb3.report.stats.seed_estimates``, the tables' own statistics), then its collision rate.
A scenario that a run was not evaluated on reads ``-``. With ``--trials FIRST:STOP`` the rates are
those of the trials ``FIRST <= trial < STOP`` alone, from each file's ``_episodes.csv`` (groups with
a ``--variant``): e.g. the trials of a 150-trial cell that an earlier 50-trial cell did not play.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import glob
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from envs.scenario import load_scenario, scenario_names  # noqa: E402
from gbsrl_sb3.report.markdown import percent  # noqa: E402
from gbsrl_sb3.report.stats import seed_estimates  # noqa: E402
from gbsrl_sb3.store.rundir import read_eval_file, read_scenario_evals  # noqa: E402


def trial_metrics(path: Path, arrival: float, trials: tuple[int, int]) -> dict[str, dict[str, float]]:
    """Success and collision rates of the trials ``first <= trial < stop`` of an evaluation file, by
    scenario, from the per-trial file beside it (``<name>_episodes.csv``).

    :param path: an ``eval*.csv`` file
    :param arrival: the arrival distance in metres
    :param trials: ``(first, stop)``
    :raises ValueError: when the per-trial file is missing or holds none of those trials
    """
    episodes = path.with_name(f"{path.stem}_episodes.csv")
    if not episodes.is_file():
        raise ValueError(f"--trials: {path} has no per-trial file {episodes.name} beside it")
    outcomes: dict[str, list[str]] = {}
    with open(episodes, newline="") as f:
        for row in csv.DictReader(f):
            if abs(float(row["arrival_distance"]) - arrival) < 1e-6 and trials[0] <= int(row["trial"]) < trials[1]:
                outcomes.setdefault(row["scenario"], []).append(row["outcome"])
    if not outcomes:
        raise ValueError(f"--trials: {episodes} holds no trial in [{trials[0]}, {trials[1]}) at {arrival} m")
    return {scenario: {"success_rate": got.count("success") / len(got), "collision_rate": got.count("collision") / len(got)}
            for scenario, got in outcomes.items()}


def group_cells(run_dirs: list[Path], arrival: float, unscreened: bool,
                variant: str = "", trials: tuple[int, int] | None = None) -> dict[int, dict[str, dict[str, float]]]:
    """The metrics of each seed's cells at ``arrival``, by seed then scenario.

    :param run_dirs: the group's run dirs
    :param arrival: the arrival distance in metres
    :param unscreened: read the evaluations of the policy alone
    :param variant: read the files ``eval_<scenario>_<variant>.csv`` and ``eval_<variant>.csv`` instead ("": the plain ones)
    :param trials: ``(first, stop)``: the success and collision rates of those trials only (:func:`trial_metrics`;
        with ``variant`` only)
    :raises ValueError: when two run dirs of the group hold the same seed
    """
    if trials is not None and not variant:
        raise ValueError("--trials reads the files of a --variant group; give the group a --variant")
    out: dict[int, dict[str, dict[str, float]]] = {}
    for run in run_dirs:
        if variant:
            # a row counts only in its scenario's own file, so that with PART = guide-map the files of
            # another screen with the guide (eval_door_screen-..._guide-map.csv) are not read as well
            found, mixture = [], f"eval_{variant}.csv"
            for path in sorted(run.glob(f"eval*{variant}.csv")):
                rows = [r for r in read_eval_file(path) if path.name in (mixture, f"eval_{r.scenario}_{variant}.csv")]
                if rows and trials is not None:
                    some = trial_metrics(path, arrival, trials)
                    rows = [dataclasses.replace(r, metrics=some[r.scenario]) for r in rows if r.scenario in some]
                found += rows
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
    parser.add_argument("--trials", default=None, metavar="FIRST:STOP",
                        help="only the trials FIRST <= trial < STOP of each cell (read from its _episodes.csv; "
                             "--variant groups only), e.g. 50:150 for trials that an earlier 50-trial cell did not play")
    parser.add_argument("-o", "--output", default=None, help="Markdown file to write (default: print)")
    args = parser.parse_args(argv)
    trials = None
    if args.trials is not None:
        first, sep, stop = args.trials.partition(":")
        if not (sep and first.isdigit() and stop.isdigit() and int(first) < int(stop)):
            parser.error(f"--trials {args.trials!r}: expected FIRST:STOP, two integers with FIRST < STOP, e.g. 50:150")
        trials = (int(first), int(stop))
    variants = dict(item.partition("=")[::2] for item in args.variant)
    groups = {}
    for item in args.runs:
        label, sep, pattern = item.partition("=")
        if not (sep and label and pattern):
            parser.error(f"--runs {item!r}: expected LABEL=GLOB, e.g. after='results/runs/ours/seed*'")
        runs = sorted(Path(p) for p in glob.glob(pattern) if Path(p).is_dir())
        if not runs:
            parser.error(f"--runs {item!r}: no run dir matches {pattern!r}")
        groups[label] = group_cells(runs, args.arrival, args.no_screen, variants.get(label, ""), trials)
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
