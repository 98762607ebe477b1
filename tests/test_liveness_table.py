"""benchmarks/liveness_table.py: the deadlock study's CSVs over seeds, as a Markdown table."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("liveness_table", ROOT / "benchmarks" / "liveness_table.py")
liveness_table = importlib.util.module_from_spec(spec)
spec.loader.exec_module(liveness_table)

COLUMNS = ("run", "scenario", "variant", "n_agents", "episodes", "success", "collision", "timeout", "avg_steps",
           "unverified", "escapes", "min_h", "wall_s")


def write(path: Path, rows: list[dict]) -> str:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({c: row.get(c, 0) for c in COLUMNS})
    return str(path)


def test_levers_are_means_over_seeds_with_the_worst_seed_and_sums(tmp_path):
    files = []
    for seed, (ok_old, ok_new) in enumerate(((0.8, 1.0), (0.6, 0.9), (1.0, 1.0))):
        rows = [{"run": f"ours_paper/seed{seed}", "scenario": "corridor", "variant": v, "episodes": 50, "success": ok,
                 "collision": 0.0, "unverified": 10 * seed, "min_h": -0.01 * seed}
                for v, ok in (("old", ok_old), ("new", ok_new))]
        files.append(write(tmp_path / f"s{seed}.csv", rows))
    text = liveness_table.markdown(liveness_table.read_rows(files), {("ours_paper", "new"): "(a) liveness",
                                                                     ("ours_paper", "old"): "paper"})
    lines = text.splitlines()
    assert lines[0].startswith("| lever | seeds | corridor |")
    assert lines[2].startswith("| (a) liveness | 3 | 97% [") and "] (90) |" in lines[2]  # labels in their order
    assert lines[3].startswith("| paper | 3 | 80% [") and "] (60) |" in lines[3]
    assert lines[3].endswith("| 0 | 30 | -0.020 |")


def test_a_bad_name_is_refused(tmp_path, capsys):
    path = write(tmp_path / "a.csv", [{"run": "ours/seed0", "scenario": "swap", "variant": "old", "success": 1}])
    with pytest.raises(SystemExit):
        liveness_table.main([path, "--name", "ours-old"])
    assert "CONFIG:VARIANT=LABEL" in capsys.readouterr().err
