"""Evaluation on several scenarios (``gbsrl evaluate --scenario``) and the generalisation matrix."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from gbsrl_sb3.cli import main as gbsrl_main
from gbsrl_sb3.report.tables import build_generalisation, generalisation_rows
from gbsrl_sb3.store.records import EVAL_COLUMNS
from gbsrl_sb3.store.rundir import read_csv, read_scenario_evals, write_csv

ROOT = Path(__file__).resolve().parents[1]
OURS = ROOT / "results" / "runs" / "ours" / "seed0"


def fake_run(root: Path, name: str, seed: int, train: str, success: dict[str, float]) -> Path:
    """A run dir with config.yml and one eval_<scenario>.csv per scenario (arrival 1.0, N = 4)."""
    run = root / name / f"seed{seed}"
    run.mkdir(parents=True)
    (run / "config.yml").write_text(yaml.safe_dump({"name": name, "seed": seed, "env": {"scenario": train, "n_agents": 4}}))
    for scenario, rate in success.items():
        row = {"config": name, "seed": seed, "n_agents": 4, "arrival_distance": 1.0, "episodes": 10,
               "success_rate": rate, "collision_rate": 1 - rate, "timeout_rate": 0.0, "avg_steps": 100.0,
               "min_separation": 0.5, "intervention_rate": 0.1, "width": 6.0, "height": 6.0, "scenario": scenario}
        write_csv(run / f"eval_{scenario}.csv", [row], EVAL_COLUMNS)
    return run


def test_scenario_evals_are_found_and_checkpoints_irsim_and_episodes_left_out(tmp_path):
    run = fake_run(tmp_path, "ours", 0, "random", {"swap": 0.9, "corridor": 0.5})
    shutil.copy(run / "eval_swap.csv", run / "eval_model_400000_swap.csv")  # a checkpoint's
    shutil.copy(run / "eval_swap.csv", run / "eval_irsim_world.csv")  # another simulator's
    (run / "eval_swap_episodes.csv").write_text("trial\n0\n")
    rows = read_scenario_evals(run)
    assert sorted((r.scenario, r.metrics["success_rate"]) for r in rows) == [("corridor", 0.5), ("swap", 0.9)]


def test_generalisation_matrix_means_over_seeds_with_intervals(tmp_path):
    runs = [fake_run(tmp_path, "ours", s, "suite", {"swap": 0.9 + 0.02 * s, "corridor": 0.8}) for s in range(3)]
    runs += [fake_run(tmp_path, "mappo", s, "random", {"swap": 0.2, "corridor": 0.1 * s}) for s in range(2)]
    columns, rows, scenarios = generalisation_rows(runs, reps=200)
    assert columns[:4] == ["config", "train_scenario", "n_seeds", "arrival_distance"] and "success@swap" in columns
    assert scenarios == ["corridor", "swap"]
    ours, mappo = rows
    assert (ours["config"], ours["train_scenario"], ours["n_seeds"]) == ("ours", "suite", 3)
    assert ours["success@swap"] == pytest.approx(0.92) and ours["success_lo@swap"] <= 0.92 <= ours["success_hi@swap"]
    assert ours["success_lo@corridor"] == ours["success_hi@corridor"] == pytest.approx(0.8)  # identical seeds
    assert mappo["success@corridor"] == pytest.approx(0.05) and mappo["collisions@swap"] == pytest.approx(0.8)
    paths = build_generalisation(runs, tmp_path / "out", reps=200)
    text = paths["markdown"].read_text()
    assert "| ours | suite | 3 | 80% [80%, 80%] (20%) | 92% [" in text and "| mappo | random | 2 |" in text
    assert read_csv(paths["csv"])[0]["config"] == "ours"


def test_generalisation_matrix_reads_one_n_per_scenario(tmp_path):
    """A run also evaluated at N = 5 .. 8 (Table II) keeps its own scenario at the training N, and a
    scenario evaluated at several other N at the smallest."""
    run = fake_run(tmp_path, "ours", 0, "suite", {"suite": 0.9})
    rows = [read_csv(run / "eval_suite.csv")[0]]
    for n, rate in ((6, 0.5), (8, 0.3)):
        rows.append({**rows[0], "n_agents": n, "success_rate": rate, "collision_rate": 0.0})
    write_csv(run / "eval_suite.csv", rows, EVAL_COLUMNS)
    write_csv(run / "eval_dense.csv", [{**r, "scenario": "dense"} for r in rows[1:]], EVAL_COLUMNS)
    _, (row,), _ = generalisation_rows([run], reps=200)
    assert row["success@suite"] == pytest.approx(0.9) and row["success@dense"] == pytest.approx(0.5)


def test_the_matrix_shows_learned_safety_where_runs_were_evaluated_without_the_screen(tmp_path):
    """The intervention rate of every screened cell, and the collision rate of the policy alone from
    ``eval_<scenario>_noscreen.csv`` (mean over the seeds that have it), in the CSV and in a second
    Markdown table; a scenario without a --no-screen evaluation shows '-'."""
    runs = [fake_run(tmp_path, "ours", s, "suite", {"swap": 0.9, "corridor": 0.8}) for s in range(2)]
    for s, run in enumerate(runs):
        row = {**read_csv(run / "eval_swap.csv")[0], "success_rate": 0.3, "collision_rate": 0.4 + 0.2 * s}
        write_csv(run / "eval_swap_noscreen.csv", [row], EVAL_COLUMNS)
    assert [r.metrics["collision_rate"] for r in read_scenario_evals(runs[1], unscreened=True)] == [pytest.approx(0.6)]
    assert [r.scenario for r in read_scenario_evals(runs[1])] == ["corridor", "swap"]  # the screened ones only
    _, (row,), _ = generalisation_rows(runs, reps=200)
    assert row["success@swap"] == pytest.approx(0.9)  # the screened evaluation's, not the unscreened
    assert row["interventions@swap"] == pytest.approx(0.1) and row["collisions_unscreened@swap"] == pytest.approx(0.5)
    assert row["collisions_unscreened@corridor"] != row["collisions_unscreened@corridor"]  # nan: none evaluated
    text = build_generalisation(runs, tmp_path / "out", reps=200)["markdown"].read_text()
    assert "## Learned safety" in text and "| ours | suite | 2 | 10% / - | 10% / 50% |" in text


def test_the_matrix_gives_the_steps_of_successful_episodes_over_the_seeds_with_a_success(tmp_path):
    """Steps per scenario: the mean over seeds of each seed's mean length of successful episodes,
    with its interval; a seed without a success (avg_steps nan) is left out and the cell says how
    many seeds it holds."""
    runs = [fake_run(tmp_path, "ours", s, "suite", {"swap": 0.9, "door": 0.5}) for s in range(3)]
    for s, run in enumerate(runs):
        for scenario, steps in (("swap", 100.0 + 10 * s), ("door", float("nan") if s == 2 else 300.0 + 30 * s)):
            row = read_csv(run / f"eval_{scenario}.csv")[0]
            write_csv(run / f"eval_{scenario}.csv", [{**row, "avg_steps": steps}], EVAL_COLUMNS)
    _, (row,), _ = generalisation_rows(runs, reps=200)
    assert row["steps@swap"] == pytest.approx(110.0) and row["steps_lo@swap"] <= 110.0 <= row["steps_hi@swap"]
    assert (row["steps@door"], row["steps_seeds@door"], row["steps_seeds@swap"]) == (pytest.approx(315.0), 2, 3)
    text = build_generalisation(runs, tmp_path / "out", reps=200)["markdown"].read_text()
    steps = text.split("## Steps of the successful episodes")[1]
    assert "| ours | suite | 3 | 315 [" in steps and "(2 seeds)" in steps and "| 110 [" in steps


def test_no_learned_safety_table_without_unscreened_evaluations(tmp_path):
    runs = [fake_run(tmp_path, "ours", 0, "suite", {"swap": 0.9})]
    assert "Learned safety" not in build_generalisation(runs, tmp_path / "out", reps=200)["markdown"].read_text()


def test_no_scenario_evals_no_matrix(tmp_path):
    run = fake_run(tmp_path, "ours", 0, "random", {})
    assert generalisation_rows([run])[1] == [] and build_generalisation([run], tmp_path / "out") == {}


@pytest.mark.skipif(not (OURS / "model.zip").is_file(), reason="the shipped ours run is not in this checkout")
def test_evaluate_on_several_scenarios_writes_one_file_each_with_the_scenario(tmp_path, capsys):
    run = tmp_path / "ours" / "seed0"
    run.mkdir(parents=True)
    for name in ("config.yml", "model.zip", "meta.json", "eval.csv"):
        if (OURS / name).is_file():
            shutil.copy(OURS / name, run / name)
    gbsrl_main(["evaluate", str(run), "--scenario", "swap", "circle", "--arrival", "1.0", "--episodes", "2"])
    for scenario, n in (("swap", 4), ("circle", 8)):  # each scenario at its own N
        rows = read_csv(run / f"eval_{scenario}.csv")
        assert [(r["scenario"], int(r["n_agents"])) for r in rows] == [(scenario, n)]
        assert {r["scenario"] for r in read_csv(run / f"eval_{scenario}_episodes.csv")} == {scenario}
    gbsrl_main(["table", str(run), "-o", str(tmp_path / "tables"), "--reps", "100"])
    matrix = (tmp_path / "tables" / "generalisation.md").read_text()  # the shipped ours trained on suite_hard
    assert "| ours | suite_hard | 1 |" in matrix and "| circle | suite | swap |" in matrix  # eval.csv: its suite column
    with pytest.raises(SystemExit, match="--out is a folder"):
        gbsrl_main(["evaluate", str(run), "--scenario", "swap", "circle", "--out", str(tmp_path / "x.csv")])
