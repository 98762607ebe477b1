"""benchmarks/timeout_anatomy.py: what holds the robots of a timed-out trial."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("timeout_anatomy", ROOT / "benchmarks" / "timeout_anatomy.py")
anatomy = importlib.util.module_from_spec(spec)
spec.loader.exec_module(anatomy)


def test_robots_left_are_a_jam_when_another_robot_is_near_and_stuck_when_they_stood():
    positions = np.array([[0.0, 0.0], [0.4, 0.0], [3.0, 0.0], [5.0, 5.0]])
    earlier = np.array([[0.05, 0.0], [0.4, 0.5], [1.0, 0.0], [5.0, 5.0]])
    arrived = np.array([False, False, False, True])
    kinds = anatomy.classify(positions, earlier, arrived, near=0.6, stuck=0.1)
    # robot 0 stood 0.4 m from robot 1; robot 1 came 0.5 m; robot 2 is 2.6 m from everyone, moving; 3 arrived
    assert kinds == {0: "jam_stuck", 1: "jam_moving", 2: "alone_moving"}
    kinds = anatomy.classify(positions, positions, arrived, near=0.3)
    assert kinds == {0: "alone_stuck", 1: "alone_stuck", 2: "alone_stuck"}  # 0.4 m is not near at 0.3
    assert anatomy.classify(positions, positions, np.ones(4, bool)) == {}


@pytest.mark.skipif(not (ROOT / "results/runs/ours/seed0/model.zip").is_file(), reason="the shipped ours run is not here")
def test_a_timed_out_door_trial_is_classified_and_written(tmp_path):
    out = tmp_path / "anatomy.csv"
    door = tmp_path / "door.yaml"  # the door with a short time limit: its first trial times out
    door.write_text((ROOT / "envs/scenarios/door.yaml").read_text().replace("t_max: 600", "t_max: 60"))
    assert anatomy.main(["--runs", str(ROOT / "results/runs/ours/seed0"), "--scenarios", str(door), "--episodes", "1",
                         "--window", "30", "-o", str(out)]) == 0
    (row,) = list(csv.DictReader(out.open()))
    assert (row["scenario"], row["timeouts"], row["robots_left"]) == ("door", "1", "4")
    assert sum(int(row[k]) for k in anatomy.KINDS) == 4
    with pytest.raises(SystemExit):
        anatomy.main(["--runs", str(tmp_path), "--episodes", "1"])  # no model.zip there


def test_n_agents_sets_the_robot_count_of_the_trials(tmp_path):
    out = tmp_path / "anatomy.csv"
    door = tmp_path / "door.yaml"
    door.write_text((ROOT / "envs/scenarios/door.yaml").read_text().replace("t_max: 600", "t_max: 60"))
    run = str(ROOT / "results/runs/ours/seed0")
    assert anatomy.main(["--runs", run, "--scenarios", str(door), "--n-agents", "2", "--episodes", "1", "--window", "30",
                         "-o", str(out)]) == 0
    (row,) = list(csv.DictReader(out.open()))
    assert (row["timeouts"], row["robots_left"]) == ("1", "2")
    with pytest.raises(SystemExit):
        anatomy.main(["--runs", run, "--n-agents", "0"])
