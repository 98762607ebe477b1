"""The policy alone: ``gbsrl evaluate --no-screen`` measures the safety a screened policy has learned."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gbsrl_sb3.run.evaluate import evaluate_run
from gbsrl_sb3.store.rundir import EVAL_FILE, EVAL_NOSCREEN_FILE, read_eval_file

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "results" / "runs"


@pytest.fixture
def ours(tmp_path) -> Path:
    run = tmp_path / "ours"
    shutil.copytree(SHIPPED / "ours" / "seed0", run, ignore=shutil.ignore_patterns("eval*", "monitor.csv", "progress*"))
    return run


def test_no_screen_evaluates_the_policy_alone_into_its_own_file(ours):
    screened = evaluate_run(ours, episodes=4, arrivals=[1.0], scenario="corridor")
    alone = evaluate_run(ours, episodes=4, arrivals=[1.0], scenario="corridor", screen=False)
    assert (ours / "eval_corridor.csv").is_file() and (ours / "eval_corridor_noscreen.csv").is_file()
    assert math.isnan(alone[0]["intervention_rate"]) and screened[0]["intervention_rate"] > 0
    assert screened[0]["collision_rate"] == 0.0
    assert alone[0]["collision_rate"] > 0.0  # this policy leans on its screen in the corridor's mouth
    assert not (ours / EVAL_FILE).exists()  # neither overwrote the run's own evaluation


def test_no_screen_on_the_cli_writes_eval_noscreen(ours):
    res = subprocess.run([sys.executable, "-m", "gbsrl_sb3", "evaluate", str(ours), "--episodes", "2", "--arrival",
                          "1.0", "--no-screen"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    (row,) = read_eval_file(ours / EVAL_NOSCREEN_FILE)
    assert row.config == "ours" and math.isnan(row.metrics["intervention_rate"])


def test_no_screen_on_a_run_without_a_screen_is_refused(tmp_path):
    run = tmp_path / "mappo"
    shutil.copytree(SHIPPED / "mappo" / "seed0", run, ignore=shutil.ignore_patterns("eval*", "monitor.csv", "progress*"))
    with pytest.raises(ValueError, match="trained without a screen"):
        evaluate_run(run, episodes=1, arrivals=[1.0], screen=False)
