"""Table II beyond the training n_max: means over seeds, and "cannot run" where the actor cannot act."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from gbsrl_sb3.report.beyond import beyond_rows, build_beyond
from gbsrl_sb3.store.records import EVAL_COLUMNS
from gbsrl_sb3.store.rundir import read_csv, write_csv


def fake_run(root: Path, name: str, seed: int, actor: str, success: dict[int, float],
             file: str = "eval_random_beyond.csv") -> Path:
    """A run dir with config.yml and an evaluation on random (arrival 1.0), one row per N."""
    run = root / name / f"seed{seed}"
    run.mkdir(parents=True)
    config = {"name": name, "seed": seed, "env": {"scenario": "suite", "n_agents": 4}, "policy_kwargs": {"actor": actor}}
    (run / "config.yml").write_text(yaml.safe_dump(config))
    rows = [{"config": name, "seed": seed, "n_agents": n, "arrival_distance": 1.0, "episodes": 10,
             "success_rate": rate, "collision_rate": 0.0, "timeout_rate": 1 - rate, "avg_steps": 100.0 + n,
             "min_separation": 0.5, "intervention_rate": 0.1, "width": 6.0, "height": 6.0, "scenario": "random"}
            for n, rate in success.items()]
    write_csv(run / file, rows, EVAL_COLUMNS)
    return run


def test_an_mlp_actor_cannot_run_beyond_its_slots_and_the_graph_actor_is_averaged(tmp_path):
    ours = [fake_run(tmp_path, "ours", s, "attention", {4: 1.0, 8: 0.9, 16: 0.6 + 0.1 * s}) for s in range(3)]
    mlp = [fake_run(tmp_path, "mlp", s, "mlp", {4: 0.9, 8: 0.8}) for s in range(2)]
    n_max = {run: 8 for run in ours + mlp}
    rows = beyond_rows(ours + mlp, n_max, reps=200)
    at = {(r["config"], r["n_agents"]): r for r in rows}
    assert sorted({n for _, n in at}) == [4, 8, 16]
    assert at["ours", 16]["success_rate"] == pytest.approx(0.7) and at["ours", 16]["n_seeds"] == 3
    assert at["ours", 16]["success_rate_lo"] <= 0.7 <= at["ours", 16]["success_rate_hi"]
    assert at["mlp", 16]["status"] == "cannot run" and at["mlp", 8]["status"] == "ok"
    assert at["mlp", 8]["avg_steps"] == pytest.approx(108.0)


def test_a_cell_within_n_max_that_was_not_run_is_not_evaluated_and_the_files_say_so(tmp_path):
    ours = [fake_run(tmp_path, "ours", 0, "attention", {4: 1.0, 6: 0.5})]
    mlp = [fake_run(tmp_path, "mlp", 0, "mlp", {4: 0.9})]
    paths = build_beyond(ours + mlp, tmp_path / "out", {ours[0]: 8, mlp[0]: 8}, reps=200)
    rows = read_csv(paths["csv"])
    assert [(r["config"], r["n_agents"], r["status"]) for r in rows] == [
        ("ours", "4", "ok"), ("ours", "6", "ok"), ("mlp", "4", "ok"), ("mlp", "6", "not evaluated")]
    text = paths["markdown"].read_text()
    assert "| mlp (1) | 90% | not evaluated |" in text and "| ours (1) | 100% | 50% |" in text


def test_nothing_is_written_without_evaluations_on_the_scenario(tmp_path):
    run = fake_run(tmp_path, "ours", 0, "attention", {4: 1.0})
    assert build_beyond([run], tmp_path / "out", {run: 8}, scenario="corridor") == {}
    assert not (tmp_path / "out").exists()


def test_the_beyond_file_wins_over_the_generalisation_matrix_file(tmp_path):
    """eval_random_beyond.csv holds the beyond-n_max protocol (all N, its trials): it is read where a
    run has one, and the generalisation matrix does not read it."""
    from gbsrl_sb3.store.rundir import read_scenario_evals

    run = fake_run(tmp_path, "ours", 0, "attention", {4: 0.5}, file="eval_random.csv")
    fake_run(tmp_path / "other", "ours", 0, "attention", {4: 0.9, 16: 0.8}, file="eval_random_beyond.csv")
    (run / "eval_random_beyond.csv").write_bytes((tmp_path / "other/ours/seed0/eval_random_beyond.csv").read_bytes())
    rows = beyond_rows([run], {run: 8}, reps=200)
    assert [(r["n_agents"], r["success_rate"]) for r in rows] == [(4, 0.9), (16, 0.8)]
    assert [r.metrics["success_rate"] for r in read_scenario_evals(run)] == [0.5]


def test_another_rule_has_its_own_file_and_table(tmp_path):
    """With the task rule's nearest rows an MLP actor acts beyond n_max: its cells are numbers there."""
    mlp = fake_run(tmp_path, "mlp", 0, "mlp", {4: 0.9}, file="eval_random_beyond.csv")
    fake_run(tmp_path / "t", "mlp", 0, "mlp", {12: 0.7}, file="eval_random_task_beyond.csv")
    (mlp / "eval_random_task_beyond.csv").write_bytes((tmp_path / "t/mlp/seed0/eval_random_task_beyond.csv").read_bytes())
    paths = build_beyond([mlp], tmp_path / "out", {mlp: 8}, reps=200)
    assert sorted(paths) == ["csv", "csv_task", "markdown", "markdown_task"]
    assert "the task rule" in paths["markdown_task"].read_text() and "| mlp (1) | 70% |" in paths["markdown_task"].read_text()
    assert [r["rule"] for r in read_csv(paths["csv"])] == ["density"]
