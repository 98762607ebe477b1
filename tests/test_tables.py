"""Table I / Table II from fake evaluated run dirs: columns, hand-computed means, Markdown, errors."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
import yaml

from gbsrl_sb3.report.tables import build_tables, output_paths
from gbsrl_sb3.run.rundir import read_eval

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
    assert list(rows[0]) == ["config", "n_agents", "n_seeds",
                             "success@1.0", "collisions@1.0", "steps@1.0",
                             "success@0.8", "collisions@0.8", "steps@0.8",
                             "success@0.3", "collisions@0.3", "steps@0.3"]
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
    assert list(rows[0]) == ["config", "n_agents", "arrival_distance", "n_seeds", "success", "collisions", "timeouts"]
    assert [(r["config"], r["n_agents"]) for r in rows] == [("ours", "4"), ("ours", "5"), ("ours", "6"), ("mappo", "4")]
    six = rows[2]
    assert float(six["arrival_distance"]) == 1.0 and six["n_seeds"] == "2"
    assert float(six["success"]) == pytest.approx(0.84)
    assert float(six["collisions"]) == pytest.approx(0.0)
    assert float(six["timeouts"]) == pytest.approx(0.16)


def test_markdown(runs, tmp_path):
    md = build_tables(runs, tmp_path)["markdown"]
    assert md == tmp_path / "tables.md"
    text = md.read_text()
    assert "| ours | 4 | 2 | 98% | 1% | 125 | 97% | 0% | 140 | 95% | 0% | 162 |" in text
    assert "| mappo | 4 | 1 | 50% | 25% | 200 | - | - | - | 0% | 50% | - |" in text
    assert "| ours | 6 | 1 m | 2 | 84% | 0% | 16% |" in text
    assert "Success ↑ @ 1.0 m" in text and "Timeouts ↓" in text
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == ["table1.csv", "table2.csv", "tables.md"]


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
