"""benchmarks/screen_stress.py on a tiny budget: its table and CSV, a screened run without
collisions, and, without the screen, collisions counted and exit status 1."""

from __future__ import annotations

import csv
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "screen_stress.py"


@pytest.fixture(scope="module")
def stress():
    spec = importlib.util.spec_from_file_location("screen_stress", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["screen_stress"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    yield module
    del sys.modules["screen_stress"]


def read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_the_scenarios_are_the_suites(stress):
    names = [item.scenario for item in stress.load_scenario("suite").mixture]
    assert len(names) >= 6
    own = stress.scenarios("suite", None, False, 0.05, None)
    assert [c.name for c in own] == names and all(c.lidar.range_std == 0.05 for c in own)
    assert {c.name: c.n_agents for c in own}["circle"] == 8  # each scenario's own file
    assert {c.n_agents for c in stress.scenarios("suite", None, True, 0.0, None)} == {4}  # as the suite builds them


def test_screened_run_writes_one_row_per_cell_and_holds(stress, tmp_path):
    lines: list[str] = []
    out = tmp_path / "stress.csv"
    rc = stress.main(["--scenarios", "swap", "--noise", "0", "0.05", "--episodes", "2", "--worlds", "2",
                      "-o", str(out)], out=lines.append)
    rows = read_csv(out)
    assert list(rows[0]) == list(stress.COLUMNS)
    cells = {(r["scenario"], r["policy"], r["noise_std"]) for r in rows[:-1]}
    assert cells == {("swap", p, n) for p in stress.POLICIES for n in ("0.0", "0.05")}
    assert len(rows) == len(cells) + 1 and rows[-1]["scenario"] == "total"
    for r in rows[:-1]:
        assert int(r["episodes"]) >= 2 and int(r["robot_steps"]) > 0 and r["robots"] == "4"
        assert int(r["success"]) + int(r["timeout"]) + int(r["coll_eps"]) == int(r["episodes"])
        assert 0 <= float(r["interv"]) <= 1 and int(r["moving_steps"]) > 0
    total = rows[-1]
    for key in ("episodes", "robot_steps", "coll_eps", "rr", "ro", "rw", "unverified"):
        assert int(total[key]) == sum(int(r[key]) for r in rows[:-1]), key
    assert float(total["min_rr"]) == min(float(r["min_rr"]) for r in rows[:-1])
    # the screen holds: no contact, the robots' disks (radius 0.105 m) never touch
    assert rc == 0 and int(total["coll_eps"]) == 0
    assert float(total["min_rr"]) > 0.21 and float(total["min_ro"]) > 0.105
    # the printed table: the settings, a header, a line per cell, the totals
    text = "\n".join(lines)
    assert "budget: 2 episodes per cell" in text and "zoo/ours.yml" in text
    assert sum(line.startswith("swap ") for line in lines) == len(cells)
    assert lines[-1].startswith("total: ") and "0 collision episodes" in lines[-1]


def test_without_the_screen_collisions_are_counted_and_exit_1(tmp_path):
    out = tmp_path / "stress.csv"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, str(SCRIPT), "--no-screen", "--scenarios", "swap", "--policies", "chase",
                          "--noise", "0", "--episodes", "2", "--worlds", "2", "-o", str(out)],
                         capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert res.returncode == 1, res.stderr[-2000:]
    assert "screen: none (--no-screen)" in res.stdout
    cell, total = read_csv(out)
    assert (cell["scenario"], cell["policy"]) == ("swap", "chase")
    assert int(cell["coll_eps"]) == int(cell["episodes"]) >= 2  # every chase ends in a crash
    assert int(cell["rr"]) >= 2 and float(cell["min_rr"]) < 0.21
    assert cell["interv"] == "" and int(total["coll_eps"]) == int(cell["coll_eps"])
