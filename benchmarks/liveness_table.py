"""The deadlock study's table (issue 27): the CSVs of ``benchmarks/liveness_eval.py`` over seeds.

Run: ``.venv/bin/python benchmarks/liveness_table.py lever_*.csv [-o liveness_levers.md]``.

Each input CSV holds rows of ``liveness_eval.py`` (run = ``<config>/seed<k>``, scenario, variant,
...). A *lever* is a (config, variant) pair; each is shown per scenario as the mean success rate
over its seeds with a 95% stratified-bootstrap interval (``gbsrl_sb3.report.stats.seed_estimates``,
the tables' own statistics) and its worst seed in brackets (``90% [86, 94] (86)``), then the sums
over seeds of its collisions and unverified robot-steps, and the smallest h of any executed
action (``min_h``). Levers are named
by ``--name config:variant=label`` (default: ``config:variant``).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gbsrl_sb3.report.markdown import percent  # noqa: E402
from gbsrl_sb3.report.stats import seed_estimates  # noqa: E402


def read_rows(paths: list[str]) -> list[dict]:
    """Every row of the CSVs, numbers parsed."""
    rows = []
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                config, _, seed = row["run"].rpartition("/")
                rows.append({**row, "config": config, "seed": seed, "success": float(row["success"]),
                             "collision": float(row["collision"]), "episodes": int(row["episodes"]),
                             "unverified": int(row["unverified"]), "min_h": float(row.get("min_h") or "nan")})
    return rows


def lever_cells(rows: list[dict]) -> dict[tuple[str, str], dict[str, list[dict]]]:
    """The rows by lever (config, variant), then by scenario (first appearance first)."""
    out: dict[tuple[str, str], dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        out[(row["config"], row["variant"])][row["scenario"]].append(row)
    return out


def _num(rate: float) -> str:
    """A rate as a bare percentage number: ``0.86`` -> ``86``."""
    return percent(rate).rstrip("%")


def markdown(rows: list[dict], labels: dict[tuple[str, str], str]) -> str:
    """The table: a row per lever, a column per scenario."""
    cells = lever_cells(rows)
    scenarios = list(dict.fromkeys(row["scenario"] for row in rows))
    levers = [key for key in labels if key in cells] + [key for key in cells if key not in labels]
    head = "| lever | seeds | " + " | ".join(scenarios) + " | collisions | unverified | min h (m) |"
    lines = [head, "|" + "---|" * (5 + len(scenarios))]
    for key in levers:
        by_scenario = cells[key]
        est = seed_estimates({s: [r["success"] for r in by_scenario[s]] for s in scenarios if s in by_scenario})
        seeds = {r["seed"] for rs in by_scenario.values() for r in rs}
        texts = []
        for s in scenarios:
            if s not in by_scenario:
                texts.append("-")
                continue
            e, worst = est[s], min(r["success"] for r in by_scenario[s])
            texts.append(f"{percent(e.mean)} [{_num(e.lo)}, {_num(e.hi)}] ({_num(worst)})"
                         if len(by_scenario[s]) > 1 else percent(e.mean))
        all_rows = [r for rs in by_scenario.values() for r in rs]
        collisions = sum(round(r["collision"] * r["episodes"]) for r in all_rows)
        unverified = sum(r["unverified"] for r in all_rows)
        min_h = min((r["min_h"] for r in all_rows if math.isfinite(r["min_h"])), default=math.nan)
        lines.append(f"| {labels.get(key, ':'.join(key))} | {len(seeds)} | " + " | ".join(texts)
                     + f" | {collisions} | {unverified:,} | {min_h:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("csvs", nargs="+", help="CSVs written by liveness_eval.py -o")
    parser.add_argument("--name", action="append", default=[], metavar="CONFIG:VARIANT=LABEL",
                        help="a lever's label, in the table's row order; repeatable")
    parser.add_argument("-o", "--output", default=None, help="Markdown file to write (default: print)")
    args = parser.parse_args(argv)
    labels = {}
    for item in args.name:
        key, sep, label = item.partition("=")
        config, colon, variant = key.rpartition(":")
        if not (sep and colon and config and variant and label):
            parser.error(f"--name {item!r}: expected CONFIG:VARIANT=LABEL, e.g. ours_paper:new='(a) liveness only'")
        labels[(config, variant)] = label
    text = markdown(read_rows(args.csvs), labels)
    if args.output:
        Path(args.output).write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
