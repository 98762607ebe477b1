"""``benchmarks/seed_table.py``: success per seed and scenario, before against after."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import pytest
import yaml

from gbsrl_sb3.store.records import EVAL_COLUMNS
from gbsrl_sb3.store.rundir import write_csv

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("seed_table", ROOT / "benchmarks" / "seed_table.py")
seed_table = importlib.util.module_from_spec(spec)
spec.loader.exec_module(seed_table)


def fake_run(root: Path, name: str, seed: int, train: str, success: dict[str, float], part: str = "") -> Path:
    """A run dir with one eval_<scenario>.csv per scenario (arrival 1.0, N = 4, collisions 1 - success),
    or eval_<scenario>_<part>.csv."""
    run = root / name / f"seed{seed}"
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.yml").write_text(yaml.safe_dump({"name": name, "seed": seed, "env": {"scenario": train}}))
    for scenario, rate in success.items():
        row = {"config": name, "seed": seed, "n_agents": 4, "arrival_distance": 1.0, "episodes": 10,
               "success_rate": rate, "collision_rate": 1 - rate, "timeout_rate": 0.0, "avg_steps": 100.0,
               "min_separation": 0.5, "intervention_rate": 0.1, "width": 6.0, "height": 6.0, "scenario": scenario}
        write_csv(run / f"eval_{scenario}{'_' + part if part else ''}.csv", [row], EVAL_COLUMNS)
    return run


def test_each_seed_is_a_row_and_the_group_gets_its_mean_interval_and_worst_seed(tmp_path, capsys):
    for s, door in enumerate([0.2, 0.4, 0.6]):
        fake_run(tmp_path / "before", "ours", s, "suite", {"door": door, "swap": 1.0, "suite": 0.9})
    fake_run(tmp_path / "after", "ours", 0, "suite_hard", {"door": 0.8})
    out = tmp_path / "seeds.md"
    assert seed_table.main(["--runs", f"before={tmp_path}/before/ours/seed*", "--runs", f"after={tmp_path}/after/ours/seed*",
                            "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "| runs | seed | door | swap |"  # the mixtures' own rows left out
    assert lines[2:5] == ["| before | 0 | 20% | 100% |", "| before | 1 | 40% | 100% |", "| before | 2 | 60% | 100% |"]
    mean = lines[5].split(" | ")
    assert mean[1] == "mean [95%] (worst)" and mean[2].startswith("**40%** [") and mean[2].endswith("(20%)")
    assert lines[6] == "| before | collisions, mean | 60% | 0% |"  # fake_run's collision rate is 1 - success
    assert lines[7] == "| after | 0 | 80% | - |" and lines[8] == "| after | mean [95%] (worst) | 80% | - |"
    assert capsys.readouterr().out == out.read_text()


def test_no_evaluations_and_a_seed_held_twice_are_named(tmp_path):
    (tmp_path / "empty" / "seed0").mkdir(parents=True)
    with pytest.raises(SystemExit):
        seed_table.main(["--runs", f"x={tmp_path}/empty/seed*"])
    fake_run(tmp_path / "a", "ours", 0, "suite", {"door": 0.5})
    fake_run(tmp_path / "b", "ours", 0, "suite", {"door": 0.5})
    with pytest.raises(ValueError, match="holds seed 0, which another run dir of its group holds too"):
        seed_table.main(["--runs", f"x={tmp_path}/[ab]/ours/seed0"])


def test_a_variant_group_reads_its_own_files_and_a_plain_group_leaves_them_out(tmp_path):
    for s in (0, 1):
        fake_run(tmp_path, "ours", s, "suite", {"door": 0.5})
        fake_run(tmp_path, "ours", s, "suite", {"door": 0.9}, part="guide-map")
        fake_run(tmp_path, "ours", s, "suite", {"door": 0.1}, part="screen-escape-side-open_guide-map")  # another screen
    out = tmp_path / "seeds.md"
    runs = f"{tmp_path}/ours/seed*"
    assert seed_table.main(["--runs", f"plain={runs}", "--runs", f"guided={runs}", "--variant", "guided=guide-map",
                            "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[2:4] == ["| plain | 0 | 50% |", "| plain | 1 | 50% |"]
    assert lines[6:8] == ["| guided | 0 | 90% |", "| guided | 1 | 90% |"]
    with pytest.raises(SystemExit):  # a variant of no group
        seed_table.main(["--runs", f"plain={runs}", "--variant", "other=guide-map"])


def test_trials_reads_the_per_trial_file_for_a_range_of_trials(tmp_path):
    """``--trials 2:6`` counts the outcomes of trials 2-5 of each cell, from the _episodes.csv beside its
    file; a group without a variant, or a file without its per-trial file, is an error that says so."""
    part = "screen-r-safe-0.15"
    run = fake_run(tmp_path, "ours", 0, "suite", {"door": 0.5}, part=part)
    outcomes = ["timeout", "timeout", "success", "success", "collision", "success", "timeout", "timeout"]
    with open(run / f"eval_door_{part}_episodes.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["config", "seed", "arrival_distance", "trial", "outcome", "scenario"])
        writer.writerows(["ours", 0, 1.0, k, outcome, "door"] for k, outcome in enumerate(outcomes))
    out = tmp_path / "seeds.md"
    runs = f"{tmp_path}/ours/seed*"
    assert seed_table.main(["--runs", f"x={runs}", "--variant", f"x={part}", "--trials", "2:6", "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[2] == "| x | 0 | 75% |" and lines[4] == "| x | collisions, mean | 25% |"
    with pytest.raises(ValueError, match="give the group a --variant"):
        seed_table.main(["--runs", f"x={runs}", "--trials", "2:6"])
    with pytest.raises(SystemExit):
        seed_table.main(["--runs", f"x={runs}", "--variant", f"x={part}", "--trials", "6:2"])
    (run / f"eval_door_{part}_episodes.csv").unlink()
    with pytest.raises(ValueError, match="has no per-trial file"):
        seed_table.main(["--runs", f"x={runs}", "--variant", f"x={part}", "--trials", "2:6"])
