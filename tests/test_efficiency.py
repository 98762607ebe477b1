"""Sample efficiency from monitor.csv (gbsrl_sb3.report.efficiency) and its place in `gbsrl table`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gbsrl_sb3.report.efficiency import efficiency_rows, rolling_success, run_efficiency
from gbsrl_sb3.report.tables import build_tables
from gbsrl_sb3.store.records import EVAL_COLUMNS
from gbsrl_sb3.store.rundir import read_csv, write_csv


def test_rolling_success_by_hand():
    out = rolling_success(["success", "timeout", "success", "success"], window=2)
    np.testing.assert_allclose(out, [1.0, 0.5, 0.5, 1.0])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.sampled_from(["success", "timeout", "collision"]), min_size=1, max_size=60), st.integers(1, 10))
def test_rolling_success_is_the_windowed_mean(outcomes, window):
    got = rolling_success(outcomes, window)
    want = [np.mean([o == "success" for o in outcomes[max(0, k + 1 - window): k + 1]]) for k in range(len(outcomes))]
    np.testing.assert_allclose(got, want)


def test_steps_to_a_level_need_a_full_window_and_the_area_is_the_step_curve():
    """Window 2, budget 100: episodes end at 10, 20, 30, 40 agent-steps; the rate is 1 after the
    first episode but its window is not full, so 90% is first reached at the third episode."""
    fig = run_efficiency([10, 20, 30, 40], [1, 2, 3, 4], ["success", "timeout", "success", "success"], 100, window=2)
    assert fig["steps_to_90"] == 40 and fig["seconds_to_90"] == 4 and fig["reached_90"] == 1.0
    # rate after each episode: 1, .5, .5, 1 over [10, 20), [20, 30), [30, 40), [40, 100]
    assert fig["success_auc"] == pytest.approx((1 * 10 + 0.5 * 10 + 0.5 * 10 + 1 * 60) / 100)


def test_a_run_that_never_reaches_a_level_is_censored_at_its_budget():
    fig = run_efficiency([10, 20], [5, 9], ["timeout", "success"], 50, window=1)
    assert fig["steps_to_90"] == 20  # window 1: the second episode reaches it
    fig = run_efficiency([10, 20], [5, 9], ["timeout", "timeout"], 50, window=1)
    assert (fig["steps_to_95"], fig["seconds_to_95"], fig["reached_95"], fig["success_auc"]) == (50, 9, 0.0, 0.0)
    with pytest.raises(ValueError, match="budget"):
        run_efficiency([10], [1], ["success"], 0)


def fake_run(root: Path, name: str, seed: int, learn_at: int, budget: int = 400_000) -> Path:
    """A run dir whose 400 episodes of 1,000 agent-steps fail until ``learn_at`` agent-steps, then succeed."""
    run = root / name / f"seed{seed}"
    run.mkdir(parents=True)
    (run / "config.yml").write_text(yaml.safe_dump({"name": name, "seed": seed, "n_timesteps": budget,
                                                    "env": {"scenario": "suite", "n_agents": 4}}))
    lines = ['#{"t_start": 0, "n_worlds": 8, "n_agents": 4}', "timesteps,r,l,t,outcome,min_separation,intervention_rate"]
    for k in range(1, budget // 1000 + 1):
        outcome = "success" if k * 1000 > learn_at else "timeout"
        lines.append(f"{k * 1000},1.0,100,{k * 0.5},{outcome},0.5,0.1")
    (run / "monitor.csv").write_text("\n".join(lines) + "\n")
    row = {"config": name, "seed": seed, "n_agents": 4, "arrival_distance": 1.0, "episodes": 10, "success_rate": 0.9,
           "collision_rate": 0.0, "timeout_rate": 0.1, "avg_steps": 100.0, "min_separation": 0.5,
           "intervention_rate": 0.1, "width": 6.0, "height": 6.0, "scenario": "suite"}
    write_csv(run / "eval.csv", [row], EVAL_COLUMNS)
    return run


def test_efficiency_over_seeds_with_intervals_and_the_probability_of_a_larger_area(tmp_path):
    runs = [fake_run(tmp_path, "ours", s, 50_000 + 10_000 * s) for s in range(3)]
    runs += [fake_run(tmp_path, "mlp", s, 200_000 + 10_000 * s) for s in range(3)]
    columns, (ours, mlp) = efficiency_rows(runs, "ours", reps=200)
    assert "steps_to_90_lo" in columns and "p_auc_improvement" in columns
    # 90% over the last 100 episodes: 90 successes after learning, at learn_at + 90,000 agent-steps
    assert ours["steps_to_90"] == pytest.approx(150_000) and ours["reached_90"] == 3
    assert ours["steps_to_90_lo"] <= 150_000 <= ours["steps_to_90_hi"]
    assert mlp["steps_to_90"] == pytest.approx(300_000) and ours["success_auc"] > mlp["success_auc"]
    assert mlp["p_auc_improvement"] == 1.0 and np.isnan(ours["p_auc_improvement"])
    paths = build_tables(runs, tmp_path / "out", reps=200)
    assert read_csv(paths["efficiency"])[1]["config"] == "mlp"
    text = paths["markdown"].read_text()
    assert "## Sample efficiency" in text and "| ours | 3 | 150k [" in text and "| 3 / 3 |" in text
