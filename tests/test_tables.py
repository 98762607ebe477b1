"""Table I / Table II from fake evaluated run dirs: columns, hand-computed means, Markdown, errors;
the statistics over seeds in the tables (intervals, IQM, probability of improvement; the
estimates themselves: tests/test_stats.py)."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import gbsrl_sb3.store.rundir as rundir
from gbsrl_sb3.report.tables import (
    IMPROVEMENT_COLUMNS,
    TABLE1_METRICS,
    build_tables,
    interval_column_names,
    output_paths,
)
from gbsrl_sb3.store import records
from gbsrl_sb3.store.rundir import read_eval

COLUMNS = ("config", "seed", "n_agents", "arrival_distance", "episodes", "success_rate", "collision_rate", "timeout_rate",
           "avg_steps", "min_separation", "intervention_rate")


def write_run(root: Path, dirname: str, name: str, seed: int, rows, train_n: int = 4) -> Path:
    """A run dir with config.yml and eval.csv; ``rows`` are (N, d, success, collision, steps)."""
    run = root / dirname
    run.mkdir(parents=True)
    (run / "config.yml").write_text(yaml.safe_dump({"name": name, "seed": seed, "env": {"n_agents": train_n}}))
    lines = [",".join(COLUMNS)]
    for n, d, success, collision, steps in rows:
        timeout = round(1 - success - collision, 6) if isinstance(success, float) else 0.0
        lines.append(f"{name},{seed},{n},{d},100,{success},{collision},{timeout},{steps},0.4,0.05")
    (run / "eval.csv").write_text("\n".join(lines) + "\n")
    return run


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture
def runs(tmp_path):
    """`ours` (2 seeds, N=4 at three distances and N=5, 6 at 1.0) and `mappo` (1 seed, two distances)."""
    ours1 = write_run(tmp_path, "ours_s1", "ours", 1, [
        (4, 1.0, 0.99, 0.0, 120.0), (4, 0.8, 0.98, 0.0, 140.0), (4, 0.3, 0.94, 0.0, 160.0),
        (5, 1.0, 0.90, 0.0, 150.0), (6, 1.0, 0.80, 0.0, 170.0),
    ])
    ours2 = write_run(tmp_path, "ours_s2", "ours", 2, [
        (4, 1.0, 0.97, 0.02, 130.0), (4, 0.8, 0.96, 0.0, "nan"), (4, 0.3, 0.96, 0.0, 164.0),
        (5, 1.0, 0.86, 0.0, 152.0), (6, 1.0, 0.88, 0.0, 172.0),
    ])
    mappo = write_run(tmp_path, "mappo_s1", "mappo", 1, [(4, 1.0, 0.5, 0.25, 200.0), (4, 0.3, 0.0, 0.5, "")])
    return [ours1, ours2, mappo]


def test_table1_columns_and_means(runs, tmp_path):
    paths = build_tables(runs, tmp_path / "results")
    assert paths == output_paths(tmp_path / "results")
    rows = read_csv(paths["table1"])
    assert list(rows[0])[:12] == ["config", "n_agents", "n_seeds",
                                  "success@1.0", "collisions@1.0", "steps@1.0",
                                  "success@0.8", "collisions@0.8", "steps@0.8",
                                  "success@0.3", "collisions@0.3", "steps@0.3"]
    assert list(rows[0])[12:21] == ["success_lo@1.0", "success_hi@1.0", "success_iqm@1.0", "success_iqm_lo@1.0",
                                    "success_iqm_hi@1.0", "collisions_lo@1.0", "collisions_hi@1.0", "steps_lo@1.0",
                                    "steps_hi@1.0"]
    assert list(rows[0])[21:] == [c.replace("1.0", d) for d in ("0.8", "0.3") for c in list(rows[0])[12:21]]
    ours, mappo = rows
    assert (ours["config"], ours["n_agents"], ours["n_seeds"]) == ("ours", "4", "2")
    assert float(ours["success@1.0"]) == pytest.approx(0.98)
    assert float(ours["collisions@1.0"]) == pytest.approx(0.01)
    assert float(ours["steps@1.0"]) == pytest.approx(125.0)
    assert float(ours["success@0.8"]) == pytest.approx(0.97)
    assert float(ours["steps@0.8"]) == pytest.approx(140.0)  # the seed without successes is ignored
    assert float(ours["steps@0.3"]) == pytest.approx(162.0)
    assert (mappo["config"], mappo["n_seeds"]) == ("mappo", "1")
    assert float(mappo["success@1.0"]) == pytest.approx(0.5)
    assert math.isnan(float(mappo["success@0.8"])) and math.isnan(float(mappo["steps@0.3"]))


def test_table2_rows(runs, tmp_path):
    paths = build_tables(runs, tmp_path)
    assert paths["table2"] == tmp_path / "table2.csv"
    rows = read_csv(paths["table2"])
    assert list(rows[0]) == ["config", "n_agents", "arrival_distance", "n_seeds", "success", "collisions", "timeouts",
                             "success_lo", "success_hi", "success_iqm", "success_iqm_lo", "success_iqm_hi",
                             "collisions_lo", "collisions_hi", "timeouts_lo", "timeouts_hi"]
    assert [(r["config"], r["n_agents"]) for r in rows] == [("ours", "4"), ("ours", "5"), ("ours", "6"), ("mappo", "4")]
    six = rows[2]
    assert float(six["arrival_distance"]) == 1.0 and six["n_seeds"] == "2"
    assert float(six["success"]) == pytest.approx(0.84)
    assert float(six["collisions"]) == pytest.approx(0.0)
    assert float(six["timeouts"]) == pytest.approx(0.16)
    assert (float(six["success_lo"]), float(six["success_hi"])) == pytest.approx((0.80, 0.88))  # two seeds: their range
    assert (float(six["collisions_lo"]), float(six["collisions_hi"])) == (0.0, 0.0)


def test_markdown(runs, tmp_path):
    md = build_tables(runs, tmp_path)["markdown"]
    assert md == tmp_path / "tables.md"
    text = md.read_text()
    assert ("| ours | 4 | 2 | 98% [97%, 99%] | 1% [0%, 2%] | 125 [120, 130] | 97% [96%, 98%] | 0% [0%, 0%] "
            "| 140 (1 seed) | 95% [94%, 96%] | 0% [0%, 0%] | 162 [160, 164] |") in text
    assert "| mappo | 4 | 1 | 50% | 25% | 200 | - | - | - | 0% | 50% | - |" in text  # one seed: no interval
    assert "| ours | 6 | 1 m | 2 | 84% [80%, 88%] | 0% [0%, 0%] | 16% [12%, 20%] |" in text
    assert "Success ↑ @ 1.0 m" in text and "Timeouts ↓" in text
    assert text.count("1 seed, so no interval: mappo.") == 2  # under Table I and Table II
    assert "| mappo | 4 | 1 m | 2 / 1 | 1.00 (1 seed) |" in text
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == ["efficiency.csv", "improvement.csv",
                                                                          "table1.csv", "table2.csv", "tables.md"]


def test_scalability_falls_back_to_largest_distance(tmp_path):
    run = write_run(tmp_path, "r", "ours", 0, [(4, 0.8, 1.0, 0.0, 100.0), (4, 0.3, 0.5, 0.0, 90.0), (8, 0.8, 0.7, 0.1, 99.0)])
    rows = read_csv(build_tables([run], tmp_path / "t")["table2"])
    got = [(r["n_agents"], float(r["arrival_distance"]), float(r["success"])) for r in rows]
    assert got == [("4", 0.8, 1.0), ("8", 0.8, 0.7)]


def test_run_without_training_n_rows_is_left_out_of_table1(tmp_path):
    a = write_run(tmp_path, "a", "ours", 0, [(4, 1.0, 1.0, 0.0, 100.0)])
    b = write_run(tmp_path, "b", "mappo", 0, [(8, 1.0, 0.5, 0.0, 100.0)])
    with pytest.warns(UserWarning, match="no rows at the training N=4"):
        paths = build_tables([a, b], tmp_path / "t")
    assert [r["config"] for r in read_csv(paths["table1"])] == ["ours"]
    assert [r["config"] for r in read_csv(paths["table2"])] == ["ours", "mappo"]


def test_read_eval_rounds_distances(tmp_path):
    run = write_run(tmp_path, "a", "ours", 0, [(4, 0.30000000000000004, 1.0, 0.0, 100.0)])
    assert read_eval(run)[0].arrival_distance == 0.3


@pytest.mark.parametrize(
    ("edit", "error", "match"),
    [
        (lambda run: (run / "eval.csv").unlink(), FileNotFoundError, r"run_x: no eval\.csv"),
        (lambda run: (run / "config.yml").unlink(), FileNotFoundError, r"run_x: no config\.yml"),
        (lambda run: (run / "eval.csv").write_text(",".join(COLUMNS) + "\n"), ValueError, "no rows"),
        (lambda run: (run / "eval.csv").write_text("config,n_agents\nours,4\n"), ValueError,
         r"run_x/eval\.csv: missing column.*'arrival_distance'"),
        (lambda run: (run / "config.yml").write_text("name: ours\nseed: 0\n"), ValueError, r"env\.n_agents"),
        (lambda run: (run / "config.yml").write_text("seed: 0\n"), ValueError, "'name'"),
    ],
)
def test_missing_files_and_columns(tmp_path, edit, error, match):
    run = write_run(tmp_path, "run_x", "ours", 0, [(4, 1.0, 1.0, 0.0, 100.0)])
    edit(run)
    with pytest.raises(error, match=match):
        build_tables([run], tmp_path / "out")
    assert not (tmp_path / "out").exists()  # nothing half-written


@pytest.mark.parametrize(
    ("rows", "match"),
    [
        ([(4, 1.0, 1.5, 0.0, 100.0)], "'success_rate' must be a fraction"),
        ([(4, 1.0, "many", 0.0, 100.0)], "line 2.*'success_rate'.*expected a number"),
        ([(4, 1.0, 1.0, 0.0, 100.0), (4, 1.0, 1.0, 0.0, 90.0)], "two rows for n_agents=4"),
        ([(0, 1.0, 1.0, 0.0, 100.0)], "'n_agents' must be a positive integer"),
    ],
)
def test_bad_values(tmp_path, rows, match):
    run = write_run(tmp_path, "run_x", "ours", 0, rows)
    with pytest.raises(ValueError, match=match):
        build_tables([run], tmp_path / "t")


def test_bad_output_and_no_runs(tmp_path, runs):
    (tmp_path / "t.md").write_text("a file")
    with pytest.raises(ValueError, match="expected a folder"):
        build_tables(runs, tmp_path / "t.md")
    with pytest.raises(ValueError, match="no run dirs"):
        build_tables([], tmp_path / "t")


# --- statistics over seeds ---------------------------------------------------------------------
REPS = 300  # enough for stable percentiles of these tiny samples, fast


def seed_runs(root: Path, name: str, success: list[float], train_n: int = 4, **more) -> list[Path]:
    """One run dir per seed of ``name`` with these success rates at (N=4, 1 m); ``more`` adds cells:
    ``d0_3=[...]`` is the success rate per seed at 0.3 m. Collisions are 0, steps 100 + seed."""
    runs = []
    for seed, rate in enumerate(success):
        rows = [(train_n, 1.0, rate, 0.0, 100.0 + seed)]
        rows += [(train_n, float(key[1:].replace("_", ".")), values[seed], 0.0, 100.0) for key, values in more.items()]
        runs.append(write_run(root, f"{name}_s{seed}", name, seed, rows, train_n=train_n))
    return runs


def row_of(path: Path, config: str, **match) -> dict[str, str]:
    (row,) = [r for r in read_csv(path) if r["config"] == config and all(r[k] == v for k, v in match.items())]
    return row


def interval(row: dict[str, str], prefix: str, suffix: str = "@1.0") -> tuple[float, float]:
    return float(row[f"{prefix}_lo{suffix}"]), float(row[f"{prefix}_hi{suffix}"])


def test_mean_and_interval_over_seeds_shrink_with_agreeing_seeds(tmp_path):
    runs = seed_runs(tmp_path, "ours", [0.8, 0.9, 1.0]) + seed_runs(tmp_path, "more", [0.8, 0.9, 1.0, 0.9, 0.9, 0.9])
    paths = build_tables(runs, tmp_path / "t", reps=REPS)
    ours, more = row_of(paths["table1"], "ours"), row_of(paths["table1"], "more")
    assert float(ours["success@1.0"]) == pytest.approx(0.9) and float(more["success@1.0"]) == pytest.approx(0.9)
    lo, hi = interval(ours, "success")
    assert 0.8 <= lo < 0.9 < hi <= 1.0  # contains the mean, inside the seeds' range
    more_lo, more_hi = interval(more, "success")
    assert more_lo < 0.9 < more_hi
    assert more_hi - more_lo < hi - lo  # more seeds that agree: a narrower interval
    assert interval(ours, "steps") == pytest.approx((100.0, 102.0), abs=0.5)  # steps 100, 101, 102
    assert "| ours | 4 | 3 | 90% [" in paths["markdown"].read_text()


def test_identical_seeds_give_a_zero_width_interval_per_cell(tmp_path):
    runs = seed_runs(tmp_path, "ours", [0.7, 0.7, 0.7, 0.7], d0_3=[0.2, 0.4, 0.6, 0.8])
    row = row_of(build_tables(runs, tmp_path / "t", reps=REPS)["table1"], "ours")
    assert interval(row, "success") == (0.7, 0.7)
    assert interval(row, "success_iqm") == (0.7, 0.7)
    assert interval(row, "collisions") == (0.0, 0.0)
    lo, hi = interval(row, "success", "@0.3")  # the other cell varies: not pooled with the first
    assert lo < 0.5 < hi and hi - lo > 0.1


def test_iqm_trims_the_outer_quarters(tmp_path):
    runs = seed_runs(tmp_path, "ours", [0.0, 0.8, 0.9, 1.0])  # IQM: mean of 0.8 and 0.9
    row = row_of(build_tables(runs, tmp_path / "t", reps=REPS)["table1"], "ours")
    assert float(row["success@1.0"]) == pytest.approx(0.675)
    assert float(row["success_iqm@1.0"]) == pytest.approx(0.85)
    lo, hi = interval(row, "success_iqm")
    assert lo <= 0.85 <= hi


def test_one_seed_has_no_interval_and_says_so(tmp_path):
    runs = seed_runs(tmp_path, "ours", [0.9, 0.8]) + seed_runs(tmp_path, "solo", [0.6])
    paths = build_tables(runs, tmp_path / "t", reps=REPS)
    solo = row_of(paths["table1"], "solo")
    assert float(solo["success@1.0"]) == 0.6 and float(solo["success_iqm@1.0"]) == 0.6
    assert all(math.isnan(v) for v in (*interval(solo, "success"), *interval(solo, "success_iqm"),
                                        *interval(solo, "steps")))
    assert all(math.isnan(v) for v in interval(row_of(paths["table2"], "solo"), "success", ""))
    text = paths["markdown"].read_text()
    assert "| solo | 4 | 1 | 60% | 0% | 100 |" in text
    assert "1 seed, so no interval: solo." in text
    assert "| ours | 4 | 2 | 85% [80%, 90%] |" in text


def test_probability_of_improvement_dominating_and_identical(tmp_path):
    runs = (seed_runs(tmp_path, "ours", [0.9, 0.95, 1.0], d0_3=[0.5, 0.6, 0.7])
            + seed_runs(tmp_path, "mappo", [0.5, 0.6, 0.7], d0_3=[0.1, 0.2, 0.3])
            + seed_runs(tmp_path, "twin", [0.9, 0.95, 1.0], d0_3=[0.5, 0.6, 0.7]))
    paths = build_tables(runs, tmp_path / "t", reps=REPS)
    rows = read_csv(paths["improvement"])
    assert list(rows[0]) == IMPROVEMENT_COLUMNS
    got = {(r["config"], float(r["arrival_distance"])): r for r in rows}
    assert list(got) == [("mappo", 1.0), ("mappo", 0.3), ("twin", 1.0), ("twin", 0.3)]
    for d in (1.0, 0.3):
        mappo, twin = got[("mappo", d)], got[("twin", d)]
        assert (mappo["reference"], mappo["n_seeds_reference"], mappo["n_seeds"]) == ("ours", "3", "3")
        assert [float(mappo[c]) for c in IMPROVEMENT_COLUMNS[-3:]] == [1.0, 1.0, 1.0]  # better on every seed
        p, lo, hi = (float(twin[c]) for c in IMPROVEMENT_COLUMNS[-3:])
        assert p == 0.5 and lo < 0.5 < hi  # identical configs
    text = paths["markdown"].read_text()
    assert "## Probability of improvement of `ours` (success rate)" in text
    assert "| mappo | 4 | 1 m | 3 / 3 | 1.00 [1.00, 1.00] |" in text
    assert "| twin | 4 | 1 m | 3 / 3 | 0.50 [" in text


def test_reference_is_a_parameter_and_a_missing_one_is_warned(tmp_path):
    runs = seed_runs(tmp_path, "ours", [0.9, 1.0]) + seed_runs(tmp_path, "mappo", [0.5, 0.6])
    rows = read_csv(build_tables(runs, tmp_path / "a", reference="mappo", reps=REPS)["improvement"])
    assert [(r["reference"], r["config"], float(r["probability_of_improvement"])) for r in rows] == [("mappo", "ours", 0.0)]
    with pytest.warns(UserWarning, match="reference config 'nobody': no run of that name"):
        paths = build_tables(runs, tmp_path / "b", reference="nobody", reps=REPS)
    assert paths["improvement"].read_text() == ",".join(IMPROVEMENT_COLUMNS) + "\n"
    assert "No run of config `nobody`" in paths["markdown"].read_text()


def test_tables_are_reproducible_and_leave_the_global_rng_alone(tmp_path):
    runs = seed_runs(tmp_path, "ours", [0.5, 0.7, 0.8, 0.95]) + seed_runs(tmp_path, "mappo", [0.4, 0.6, 0.9])
    np.random.seed(123)
    state = np.random.get_state()[1].copy()
    first = build_tables(runs, tmp_path / "a", reps=REPS)
    assert np.array_equal(np.random.get_state()[1], state)
    second = build_tables(runs, tmp_path / "b", reps=REPS)
    for key in ("table1", "table2", "improvement"):
        assert first[key].read_text() == second[key].read_text()
    other = build_tables(runs, tmp_path / "c", reps=REPS, seed=1)
    assert other["table1"].read_text() != first["table1"].read_text()  # the seed does drive the bootstrap


@pytest.mark.parametrize("reps", [0, -3, 2.5, True])
def test_bad_reps(runs, tmp_path, reps):
    with pytest.raises(ValueError, match="reps: must be an integer >= 1"):
        build_tables(runs, tmp_path / "t", reps=reps)
    assert not (tmp_path / "t").exists()


def test_interval_column_names():
    assert interval_column_names(TABLE1_METRICS[1:2], "@1.0") == ["collisions_lo@1.0", "collisions_hi@1.0"]


def test_the_declared_metrics_are_the_run_dirs_columns():
    """One declaration (gbsrl_sb3/store/records.py): the CSV columns, the tables' names and headers."""
    assert not hasattr(rundir, "EVAL_COLUMNS") and not hasattr(rundir, "EPISODE_COLUMNS")  # no second copy to drift
    assert set(rundir.EVAL_METRICS) == {m.column for m in records.METRICS} | {records.EPISODES}
    tabled = ("config", "n_agents", "arrival_distance", *(m.column for m in records.TABLED))
    assert tabled == rundir.EVAL_REQUIRED
    assert [(m.name, m.title) for m in TABLE1_METRICS] == [("success", "Success ↑"), ("collisions", "Collisions ↓"),
                                                            ("steps", "Steps ↓")]


def test_tables_load_neither_torch_nor_sb3(runs, tmp_path):
    code = (f"import sys; from gbsrl_sb3.report.tables import build_tables; "
            f"build_tables({[str(r) for r in runs]!r}, {str(tmp_path / 't')!r}, reps=20); "
            "print(sorted(m for m in ('torch', 'stable_baselines3', 'matplotlib.pyplot') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# --- learned safety: the policy without its screen ------------------------------------------------
def _noscreen(run: Path, collisions: dict[tuple[int, float], float]) -> None:
    """An eval_noscreen.csv beside the run's eval.csv: its cells with other collision rates."""
    rows = read_csv(run / "eval.csv")
    for row in rows:
        key = (int(row["n_agents"]), float(row["arrival_distance"]))
        if key in collisions:
            row["collision_rate"], row["success_rate"] = str(collisions[key]), str(1 - collisions[key])
            row["timeout_rate"], row["intervention_rate"] = "0.0", "nan"
    rundir.write_csv(run / rundir.EVAL_NOSCREEN_FILE, [r for r in rows if (int(r["n_agents"]), float(r["arrival_distance"]))
                                                       in collisions], list(rows[0]))


def test_table1_adds_interventions_and_collisions_without_the_screen(runs, tmp_path):
    before = build_tables(runs, tmp_path / "before")
    _noscreen(runs[0], {(4, 1.0): 0.30, (4, 0.8): 0.40})
    _noscreen(runs[1], {(4, 1.0): 0.10, (4, 0.8): 0.20})
    paths = build_tables(runs, tmp_path / "after")
    ours, mappo = row_of(paths["table1"], "ours"), row_of(paths["table1"], "mappo")
    assert float(ours["collisions_unscreened@1.0"]) == pytest.approx(0.20)  # mean of the two seeds alone
    assert float(ours["interventions@1.0"]) == pytest.approx(0.05)  # the screened evaluation's rate
    assert float(ours["collisions_unscreened@0.8"]) == pytest.approx(0.30)
    assert math.isnan(float(ours["collisions_unscreened@0.3"]))  # not evaluated without the screen there
    assert math.isnan(float(mappo["collisions_unscreened@1.0"]))  # no --no-screen evaluation
    lo, hi = interval(ours, "collisions_unscreened")
    assert lo <= 0.20 <= hi and lo < hi
    for key in ("success@1.0", "collisions@1.0", "steps@0.8", "success_lo@1.0"):  # the other cells: unchanged
        assert ours[key] == row_of(before["table1"], "ours")[key]
    assert "Collisions without screen ↓ @ 1.0 m" in paths["markdown"].read_text()
    assert "without screen" not in before["markdown"].read_text()
    assert paths["table2"].read_text() == before["table2"].read_text()


def test_unscreened_evaluations_stay_out_of_the_generalisation_matrix(runs):
    _noscreen(runs[0], {(4, 1.0): 0.30})
    assert rundir.read_scenario_evals(runs[0]) == []


def test_a_run_trained_on_varying_n_is_in_table1_at_its_smallest_evaluated_n(tmp_path):
    """With n_agents_choices a run has no one training N (env.n_agents is the most an episode held):
    Table I reports it at the N the protocol evaluated it at."""
    a = write_run(tmp_path, "a", "ours_varn", 0, [(4, 1.0, 0.9, 0.0, 100.0), (8, 1.0, 0.7, 0.0, 120.0)], train_n=8)
    b = write_run(tmp_path, "b", "ours", 0, [(4, 1.0, 0.8, 0.0, 100.0)])
    paths = build_tables([a, b], tmp_path / "t", varying=[a])
    rows = {r["config"]: r for r in read_csv(paths["table1"])}
    assert rows["ours_varn"]["n_agents"] == "4" and float(rows["ours_varn"]["success@1.0"]) == 0.9
    assert [r["n_agents"] for r in read_csv(build_tables([a], tmp_path / "u")["table1"])] == ["8"]  # not told: N = 8
