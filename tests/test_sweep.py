"""Sweeps on a local Ray (2 CPUs): train, evaluate and table every (config, seed); resume, retry, fail alone."""

from __future__ import annotations

import csv
import json
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import pytest
import ray
import yaml
from ray import cloudpickle
from stable_baselines3.common.callbacks import BaseCallback

from gbsrl_sb3.report.tables import build_tables
from gbsrl_sb3.run.ray_cluster import CONNECT_TIMEOUT_S, wait_for_address
from gbsrl_sb3.run.sweep import (
    EVAL_OFF,
    EVAL_UP_TO_DATE,
    EVALUATED,
    FAILED,
    RESUMED,
    SKIPPED,
    TRAINED,
    EvalSpec,
    SweepSpec,
    eval_is_current,
    load_tasks,
    parse_seeds,
    sweep,
)
from gbsrl_sb3.store.models import checkpoints, model_timesteps
from gbsrl_sb3.store.rundir import read_csv, read_eval

ROOT = Path(__file__).resolve().parents[1]
OURS, MAPPO = ROOT / "zoo" / "ours.yml", ROOT / "zoo" / "mappo.yml"
TINY = ["hyperparams.n_steps=16", "hyperparams.batch_size=64", "hyperparams.n_epochs=1", "n_worlds=1",
        "checkpoint_freq=128", "env.t_max=30", "policy_kwargs.d_model=16"]
EVAL = EvalSpec(episodes=3, arrivals=(1.0,))

cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test module


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One quiet local Ray for the module; the sweeps use it and leave it running."""
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False,
             logging_level=logging.ERROR)
    yield
    ray.shutdown()


def run_dir_of(result, config: Path, seed: int) -> Path:
    (task,) = [t for t in result.tasks if t.config == str(config) and t.seed == seed]
    return task.run_dir


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    """ours and mappo x seeds 0, 1 (384 agent-steps each), plus a config with a bad key."""
    base = tmp_path_factory.mktemp("sweep")
    bad = base / "bad.yml"
    bad.write_text(MAPPO.read_text().replace("  gamma: 0.99\n", "  gamma: 0.99\n  no_such_key: 1\n"))
    spec = SweepSpec([OURS, MAPPO, bad], [0, 1], runs_root=base / "runs", sets=TINY, timesteps=384, evaluate=EVAL,
                     tables_out=base / "tables")
    seen = []
    result = sweep(spec, make_tables=build_tables, progress=seen.append)
    return spec, result, seen


# --- one sweep: every run trained, evaluated, tabled; a bad config fails alone -----------------------
def test_a_sweep_trains_evaluates_and_tables_every_run(first):
    spec, result, seen = first
    good = [t for t in result.tasks if t.status != FAILED]
    assert sorted((Path(t.config).stem, t.seed, t.status, t.evaluation) for t in good) == [
        ("mappo", 0, TRAINED, EVALUATED), ("mappo", 1, TRAINED, EVALUATED),
        ("ours", 0, TRAINED, EVALUATED), ("ours", 1, TRAINED, EVALUATED)]
    for task in good:
        assert task.run_dir == spec.runs_root.resolve() / task.name / f"seed{task.seed}"
        assert task.timesteps == model_timesteps(task.run_dir / "model.zip") >= 384
        assert yaml.safe_load((task.run_dir / "config.yml").read_text())["seed"] == task.seed
        rows = read_eval(task.run_dir)
        assert [(r.n_agents, r.arrival_distance, r.metrics["episodes"]) for r in rows] == [(4, 1.0, 3)]
        assert task.steps_per_s > 0 and task.wall_s > 0
    table1 = list(csv.DictReader(result.tables["table1"].open()))
    assert sorted((r["config"].split("+")[0], r["n_seeds"]) for r in table1) == [("mappo", "2"), ("ours", "2")]
    assert result.tables["markdown"].is_file()
    summary = list(csv.DictReader(result.summary.open()))
    assert result.summary == spec.tables_out / "sweep.csv" and len(summary) == 6
    assert [t.seed for t in seen] and len(seen) == 6  # every task reported once, as it ended


def test_a_config_that_does_not_load_fails_alone_with_its_error(first):
    _, result, seen = first
    failed = result.failed
    assert sorted(t.seed for t in failed) == [0, 1] and not result.ok
    for task in failed:
        assert task.config.endswith("bad.yml") and task.run_dir is None
        assert "no_such_key" in task.error and "bad.yml" in task.error
    assert [t.status for t in seen[:2]] == [FAILED, FAILED]  # reported before any training ended


def test_a_second_sweep_skips_finished_runs_and_retrains_nothing(first):
    spec, result, _ = first
    spec = SweepSpec(spec.configs[:2], spec.seeds, runs_root=spec.runs_root, sets=spec.sets, timesteps=384,
                     evaluate=EVAL, tables_out=spec.tables_out)
    runs = [t.run_dir for t in result.tasks if t.status != FAILED]
    before = {p: p.stat().st_mtime_ns for run in runs for p in (run / "model.zip", run / "eval.csv", run / "meta.json")}
    again = sweep(spec, make_tables=build_tables)
    assert again.ok and sorted((t.status, t.evaluation) for t in again.tasks) == [(SKIPPED, EVAL_UP_TO_DATE)] * 4
    assert {p: p.stat().st_mtime_ns for p in before} == before
    assert all(t.steps_per_s is None and t.train_s == 0 for t in again.tasks)


def test_another_protocol_is_evaluated_again_without_retraining(first, tmp_path):
    spec, result, _ = first
    run = run_dir_of(result, MAPPO, 0)
    model = (run / "model.zip").stat().st_mtime_ns
    more = SweepSpec([MAPPO], [0], runs_root=spec.runs_root, sets=TINY, timesteps=384,
                     evaluate=EvalSpec(episodes=2, arrivals=(1.0, 0.5)))
    (task,) = sweep(more).tasks
    assert (task.status, task.evaluation) == (SKIPPED, EVALUATED)
    assert [(r.arrival_distance, r.metrics["episodes"]) for r in read_eval(run)] == [(1.0, 2), (0.5, 2)]
    assert (run / "model.zip").stat().st_mtime_ns == model


def test_runs_are_evaluated_on_other_scenarios_for_the_generalisation_matrix(first, tmp_path):
    from gbsrl_sb3.report.tables import build_generalisation

    spec, result, _ = first
    run = run_dir_of(result, MAPPO, 1)
    protocol = EvalSpec(episodes=EVAL.episodes, arrivals=EVAL.arrivals, scenarios=("swap",))
    more = SweepSpec([MAPPO], [1], runs_root=spec.runs_root, sets=TINY, timesteps=384, evaluate=protocol)
    (task,) = sweep(more).tasks
    assert (task.status, task.evaluation) == (SKIPPED, EVALUATED)
    rows = read_csv(run / "eval_swap.csv")
    assert {r["scenario"] for r in rows} == {"swap"} and {float(r["arrival_distance"]) for r in rows} == set(EVAL.arrivals)
    (again,) = sweep(more).tasks
    assert again.evaluation == EVAL_UP_TO_DATE  # its own eval.csv and eval_swap.csv are both current
    assert "swap" in build_generalisation([run], tmp_path / "matrix", reps=100)["markdown"].read_text()


def test_a_run_dir_of_another_configuration_is_refused_and_left_alone(first, tmp_path):
    spec, result, _ = first
    run = run_dir_of(result, MAPPO, 1)
    changed = tmp_path / "mappo.yml"  # same name (mappo), same run dir, another gamma
    changed.write_text(MAPPO.read_text().replace("gamma: 0.99", "gamma: 0.98"))
    files = {p: p.read_bytes() for p in run.rglob("*") if p.is_file() and p.name != ".lock"}
    out = sweep(SweepSpec([changed], [1], runs_root=spec.runs_root, sets=TINY, timesteps=384, evaluate=EVAL))
    (task,) = out.tasks
    assert task.status == FAILED and task.run_dir == run
    assert "another configuration" in task.error and "hyperparams.gamma (0.99 there, 0.98 asked)" in task.error
    assert "attempts" not in task.error  # refused at once, not retried
    assert {p: p.read_bytes() for p in files} == files


# --- resume: a killed worker, an exception on the first attempt, a task that always fails ----------------
def test_a_killed_task_is_retried_and_continues_from_its_checkpoint(tmp_path):
    spec = SweepSpec([MAPPO], [0, 1], runs_root=tmp_path / "runs", sets=TINY, timesteps=4096, max_retries=1,
                     evaluate=EvalSpec(episodes=2, arrivals=(1.0,)))
    (victim, _), _ = load_tasks(spec)
    killed = {}

    def kill_after_first_checkpoint() -> None:
        end = time.time() + 120
        while not checkpoints(victim.run_dir) and time.time() < end:
            time.sleep(0.02)
        pid = int((victim.run_dir / ".lock").read_text())  # the worker that owns the run dir
        if pid != os.getpid() and not (victim.run_dir / "model.zip").exists():
            os.kill(pid, signal.SIGKILL)
            killed.update(pid=pid, at=checkpoints(victim.run_dir)[-1][0])

    killer = threading.Thread(target=kill_after_first_checkpoint, daemon=True)
    killer.start()
    result = sweep(spec)
    killer.join(timeout=10)
    assert killed, "the worker was not killed mid-training"
    by_seed = {t.seed: t for t in result.tasks}
    assert result.ok and by_seed[1].status == TRAINED
    task = by_seed[0]
    assert task.status == RESUMED and task.evaluation == EVALUATED and task.resumed_from >= killed["at"] >= 128
    assert model_timesteps(victim.run_dir / "model.zip") >= 4096
    segments = json.loads((victim.run_dir / "meta.json").read_text())["segments"]
    assert len(segments) == 2 and "finished" not in segments[0]  # the killed attempt never finished
    assert segments[1]["resumed_from"] == task.resumed_from
    steps = [t for t, _ in checkpoints(victim.run_dir)]
    assert steps == list(range(128, 4096 + 1, 128))  # continued, not restarted: one checkpoint per 128 steps
    assert (victim.run_dir / "progress.1.csv").is_file()  # the first attempt's log, kept


class FailOn(BaseCallback):
    """Raises in training: once after the first checkpoint (``once``), or at the first step of every attempt."""

    def __init__(self, run_dir: Path, marks: Path, once: bool) -> None:
        super().__init__()
        self.run_dir, self.marks, self.once = run_dir, marks, once

    def _on_training_start(self) -> None:
        with self.marks.open("a") as f:
            f.write(f"{self.run_dir.name}\n")

    def _on_step(self) -> bool:
        attempts = self.marks.read_text().splitlines().count(self.run_dir.name)
        if not self.once or (attempts == 1 and checkpoints(self.run_dir)):
            raise RuntimeError(f"injected failure in {self.run_dir.name}")
        return True


def test_an_exception_is_retried_and_a_task_failing_every_attempt_is_reported(tmp_path):
    marks = tmp_path / "attempts.txt"
    marks.touch()

    def hooks(cfg, run_dir):  # seed 0 fails once, seed 1 always, seed 2 never
        return None if cfg.seed == 2 else FailOn(run_dir, marks, once=cfg.seed == 0)

    spec = SweepSpec([MAPPO], [0, 1, 2], runs_root=tmp_path / "runs", sets=TINY, timesteps=512, max_retries=2,
                     evaluate=None, tables_out=tmp_path / "tables")
    result = sweep(spec, callback=hooks)
    by_seed = {t.seed: t for t in result.tasks}
    assert marks.read_text().splitlines().count("seed0") == 2 and marks.read_text().splitlines().count("seed1") == 3
    assert by_seed[0].status == RESUMED and by_seed[0].resumed_from >= 128 and by_seed[0].timesteps >= 512
    assert (by_seed[2].status, by_seed[2].evaluation) == (TRAINED, EVAL_OFF)
    assert [t.seed for t in result.failed] == [1] and not result.ok
    assert "RuntimeError: injected failure in seed1" in by_seed[1].error and "all 3 attempts" in by_seed[1].error
    assert not (by_seed[1].run_dir / "model.zip").exists()
    row = [r for r in csv.DictReader(result.summary.open()) if r["seed"] == "1"]
    assert row[0]["status"] == FAILED and "injected failure" in row[0]["error"]


# --- arguments -----------------------------------------------------------------------------------
@pytest.mark.parametrize("text, seeds", [("3", [3]), ("0-4", [0, 1, 2, 3, 4]), ("0,2,5", [0, 2, 5]),
                                         (" 0-1, 7 ", [0, 1, 7])])
def test_seeds_are_parsed(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text, match", [("4-0", "ends before it starts"), ("a", "not a seed"), ("-1", "not a seed"),
                                         ("0-2,1", r"seed\(s\) \[1\] given twice"), ("", "not a seed")])
def test_bad_seeds_are_refused(text, match):
    with pytest.raises(ValueError, match=f"--seeds.*{match}"):
        parse_seeds(text)


def test_bad_sweep_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="--threads-per-task: must be >= 1"):
        SweepSpec([MAPPO], [0], threads_per_task=0)
    with pytest.raises(ValueError, match="--episodes"):
        EvalSpec(episodes=0)
    with pytest.raises(ValueError, match="--arrival"):
        EvalSpec(arrivals=(1.0, -0.3))
    with pytest.raises(ValueError, match="both train"):  # one file twice: two tasks, one run dir
        load_tasks(SweepSpec([MAPPO, MAPPO], [0], runs_root=tmp_path, sets=TINY))
    with pytest.raises(ValueError, match="tables need evaluated runs"):
        sweep(SweepSpec([MAPPO], [0], runs_root=tmp_path, evaluate=None), make_tables=build_tables)
    assert SweepSpec([MAPPO], [0], threads_per_task=2).cpus == 2 and SweepSpec([MAPPO], [0], cpus_per_task=0.5).cpus == 0.5


def test_the_command_reports_failed_tasks_and_exits_with_an_error(tmp_path, capsys):
    from gbsrl_sb3.cli import main as gbsrl_main

    missing = tmp_path / "missing.yml"
    with pytest.raises(SystemExit, match="1 of 1 task"):
        gbsrl_main(["sweep", str(missing), "--seeds", "0", "--no-evaluate", "--runs-root", str(tmp_path / "runs")])
    out = capsys.readouterr().out
    assert "sweep: 1 task(s)" in out and "failed" in out and "missing.yml" in out


def test_an_address_where_no_ray_answers_fails_within_the_bound_in_one_line(tmp_path, monkeypatch):
    from gbsrl_sb3.cli import main as gbsrl_main

    monkeypatch.setattr(ray, "is_initialized", lambda: False)  # as in a fresh `gbsrl sweep` (this module's Ray aside)

    def init(**kwargs):
        raise AssertionError(f"ray.init{kwargs} called for an address where nothing listens: it retries for minutes")

    monkeypatch.setattr(ray, "init", init)
    t0 = time.monotonic()
    with pytest.raises(SystemExit) as exit_:
        gbsrl_main(["sweep", str(MAPPO), "--no-evaluate", "--address", "127.0.0.1:1", "--runs-root", str(tmp_path)])
    took, message = time.monotonic() - t0, str(exit_.value)
    one_line = (r"gbsrl sweep: --address 127\.0\.0\.1:1( \(Ray connects to \S+:1\))?: nothing answered within "
                rf"{CONNECT_TIMEOUT_S:g} s \(.+\); check that the Ray head node is up .*ray://HOST:10001.*")
    assert re.fullmatch(one_line, message), message
    assert CONNECT_TIMEOUT_S - 5 < took < CONNECT_TIMEOUT_S + 10  # patient with a head that is starting, not more
    assert not list(tmp_path.iterdir())


def test_an_address_that_answers_is_left_to_ray_at_once():
    with socket.create_server(("", 0)) as server:  # every interface: Ray reads 127.0.0.1 as this node's address
        port = server.getsockname()[1]
        t0 = time.monotonic()
        wait_for_address(f"127.0.0.1:{port}")
        wait_for_address(f"ray://127.0.0.1:{port}")
        assert time.monotonic() - t0 < 5
    with pytest.raises(ConnectionError, match=r"--address nosuchhost\.invalid:6379: unknown host"):
        wait_for_address("nosuchhost.invalid:6379")


def test_an_eval_csv_is_current_at_the_n_of_the_scenario_the_run_is_evaluated_on(tmp_path):
    from gbsrl_sb3.run.config import TrainConfig
    from gbsrl_sb3.store.records import EVAL_COLUMNS
    from gbsrl_sb3.store.rundir import write_csv

    mixture = tmp_path / "three.yaml"  # trained with 3 robots, evaluated on the suite's 4
    mixture.write_text("layout: mixture\nn_agents: 3\nmixture: [{scenario: random}]\nevaluate_on: suite\n")
    cfg = TrainConfig(name="x", env={"scenario": str(mixture)})
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.zip").write_bytes(b"")
    spec = EvalSpec(episodes=2, arrivals=(1.0,))
    row = {"config": "x", "seed": 0, "n_agents": 4, "arrival_distance": 1.0, "episodes": 2, "success_rate": 1.0,
           "collision_rate": 0.0, "timeout_rate": 0.0, "avg_steps": 100.0, "min_separation": 0.5,
           "intervention_rate": 0.1, "width": 6.0, "height": 6.0, "scenario": "suite"}
    write_csv(run / "eval.csv", [row], EVAL_COLUMNS)
    assert eval_is_current(run, spec, cfg)  # the suite's N, as gbsrl evaluate wrote it
    write_csv(run / "eval.csv", [{**row, "n_agents": 3}], EVAL_COLUMNS)
    assert not eval_is_current(run, spec, cfg)
