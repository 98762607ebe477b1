"""A trained controller driving ir-sim 2.12's robots (gbsrl_sb3/run/irsim_eval.py, ``gbsrl evaluate
--sim irsim``): the observations built from ir-sim's state equal the built-in env's, trials repeat,
ir-sim's collisions end them, records and CSVs have the built-in columns, and wrong arguments are
clear errors. The evaluation world tests/data/irsim/eval_random4.yaml is feasible for every
evaluation seed."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from envs import coop_nav_v0
from envs.engine import WorldBatch
from envs.worlds import make_world
from gbsrl_sb3 import cli
from gbsrl_sb3.run.build import load_trained
from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE, default_out, evaluate_run, run_trials
from gbsrl_sb3.run.irsim_eval import (
    check_same_world,
    irsim_rows,
    make_irsim_env,
    run_irsim_trials,
    seeded_env_fn,
    seeded_scenario,
)
from gbsrl_sb3.store.records import EPISODE_COLUMNS, EVAL_COLUMNS
from gbsrl_sb3.store.rundir import read_csv

irsim = pytest.importorskip("irsim")

ROOT = Path(__file__).resolve().parents[1]
OURS = ROOT / "results" / "runs" / "ours" / "seed0"
NO_SCREEN = ROOT / "results" / "runs" / "ours_no_cblf" / "seed0"
EVAL_WORLD = ROOT / "tests" / "data" / "irsim" / "eval_random4.yaml"
LIDAR_TOL = 5e-3
"""Metres: ir-sim's circles are 64-gons (tests/test_irsim.py measures up to 2.4 mm)."""
SEEDS = [EVAL_SEED_BASE + k for k in range(100)]

pytestmark = pytest.mark.skipif(not (OURS / "model.zip").is_file(), reason="the shipped runs are not in this checkout")

ROBOT = {"kinematics": {"name": "diff"}, "shape": {"name": "circle", "radius": 0.105},
         "vel_min": [0, -2.84], "vel_max": [0.22, 2.84], "goal_threshold": 0.3,
         "sensors": [{"name": "lidar2d", "range_max": 3.5, "angle_range": math.pi, "number": 36}]}


def walls(size: float) -> dict:
    return {"name": "walls", "shape": {"name": "linestring", "vertices": [[0, 0], [size, 0], [size, size], [0, size],
                                                                          [0, 0]]}, "state": [0, 0, 0]}


def write(tmp_path: Path, name: str, data: dict) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope="module")
def ours():
    return load_trained(OURS)


@pytest.fixture()
def small_world(tmp_path) -> Path:
    """Two robots drawn at random in a 3 m room: short trials."""
    robot = {**copy.deepcopy(ROBOT), "number": 2,
             "distribution": {"name": "random", "range_low": [0.7, 0.7, -3.14], "range_high": [2.3, 2.3, 3.14],
                              "min_distance": 1.0}}
    return write(tmp_path, "small", {"world": {"width": 3, "height": 3, "step_time": 0.1}, "robot": [robot],
                                     "obstacle": [walls(3)]})


class Forward:
    """A stand-in policy: every robot drives straight ahead at full speed."""

    def predict(self, rows: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return np.tile(np.array([1.0, 0.0], dtype=np.float32), (len(rows), 1)), None


# --- the bridge reads ir-sim as the built-in env sees the same world ------------------------------
def test_observations_from_irsims_state_equal_the_builtin_envs(tmp_path):
    """Rows built from ir-sim's states and scans equal the built-in env's, at the start and while
    the robots drive straight or turn on the spot (where ir-sim's Euler step is exact)."""
    robots = [{**copy.deepcopy(ROBOT), "state": state, "goal": goal}
              for state, goal in (([1.0, 1.2, 0.3], [5, 5, 0]), ([3.0, 3.2, 2.0], [1, 5, 0]), ([4.6, 1.0, -2.5], [1, 1, 0]))]
    obstacles = [{"name": "pillar", "shape": {"name": "circle", "radius": 0.4}, "state": [2.5, 1.5, 0]},
                 {"name": "box", "shape": {"name": "rectangle", "length": 0.8, "width": 0.5}, "state": [4.3, 3.6, 0.4]},
                 {"name": "ramp", "shape": {"name": "polygon", "vertices": [[0, 0], [1, 0], [0.3, 0.8]]},
                  "state": [1.0, 4.0, 0.2]}, walls(6)]
    path = write(tmp_path, "three", {"world": {"width": 6, "height": 6, "step_time": 0.1}, "robot": robots,
                                     "obstacle": obstacles})
    scenario = seeded_scenario(path, 0)
    env, ir = coop_nav_v0.parallel_env(scenario), make_irsim_env(path, 0)
    obs, _ = env.reset(seed=0)
    batch, lay = WorldBatch(scenario, 1), env.layout
    actions = np.array([[1.0, 0.0], [-1.0, 0.6], [0.0, 0.0]], dtype=np.float32)  # straight, spin on the spot, straight
    for step in range(6):
        ours, theirs = np.stack([obs[a] for a in env.possible_agents]), irsim_rows(ir, batch)
        lidar = np.zeros(lay.size, dtype=bool)
        lidar[lay.split(np.arange(lay.size)).nodes[:, lay.lidar_slice].ravel()] = True
        assert np.abs(ours[:, lidar] - theirs[:, lidar]).max() * scenario.lidar.r_max <= LIDAR_TOL, f"step {step}"
        np.testing.assert_allclose(theirs[:, ~lidar], ours[:, ~lidar], atol=1e-6, err_msg=f"step {step}")
        assert (batch.ranges[0] < scenario.lidar.r_max).mean() > 0.3  # the robots see the scene
        obs, *_ = env.step(dict(zip(env.possible_agents, actions)))
        ir.step([u.reshape(2, 1) for u in scenario.robot.saturate(actions)], action_id=[r.id for r in ir.robot_list])
    ir.end(ending_time=0.0)


def test_irsim_draws_the_evaluation_world_of_each_seed():
    for seed in SEEDS[:3]:
        ir = make_irsim_env(EVAL_WORLD, seed)
        check_same_world(ir, seeded_scenario(EVAL_WORLD, seed), f"seed {seed}")
        ir.end(ending_time=0.0)


def test_every_evaluation_seed_draws_a_feasible_world():
    """Starts 1 m apart, every start and goal at least robot radius + 0.25 m from any obstacle."""
    for seed in SEEDS:
        scenario = seeded_scenario(EVAL_WORLD, seed)
        world = make_world(scenario, np.random.default_rng(0))
        assert world.clearance(np.concatenate([world.starts[:, :2], world.goals])).min() >= 0.36 - 1e-9, seed
        d = np.linalg.norm(world.starts[:, None, :2] - world.starts[None, :, :2], axis=-1) + 9 * np.eye(4)
        assert d.min() >= 1.0, seed
        coop_nav_v0.parallel_env(scenario)  # the env's own check of fixed worlds


# --- trials -------------------------------------------------------------------------------------
def test_irsim_trials_have_the_builtin_keys_and_repeat(ours, small_world):
    cfg, model = ours
    seeds = SEEDS[:3]
    first = run_irsim_trials(model, cfg, small_world, seeds, arrival_distance=1.0)
    again = run_irsim_trials(model, cfg, small_world, seeds, arrival_distance=1.0)
    serial = run_irsim_trials(model, cfg, small_world, seeds, arrival_distance=1.0, n_parallel=1)
    builtin = run_trials(model, cfg, seeds, env_of=seeded_env_fn(small_world, arrival_distance=1.0))
    assert [list(r) for r in first] == [list(r) for r in builtin]
    assert [r["env_seed"] for r in first] == seeds and [r["trial"] for r in first] == [0, 1, 2]
    for a, b in zip(first, again):
        assert math.isnan(a["team_return"]) and math.isnan(b["team_return"])  # ir-sim has no reward
        assert {k: v for k, v in a.items() if k != "team_return"} == {k: v for k, v in b.items() if k != "team_return"}
    assert [(r["outcome"], r["length"]) for r in serial] == [(r["outcome"], r["length"]) for r in first]
    assert all(r["outcome"] in ("success", "collision", "timeout") and r["length"] >= 1 for r in first)
    assert all(r["moving_steps"] >= r["interventions"] >= 0 for r in first)


def test_a_collision_reported_by_irsim_ends_the_trial(tmp_path):
    """A robot driving into the wall: collision, at the same step as in the built-in env."""
    robot = {**copy.deepcopy(ROBOT), "state": [0.5, 2.0, math.pi], "goal": [3.5, 2.0, 0]}
    path = write(tmp_path, "wall", {"world": {"width": 4, "height": 4, "step_time": 0.1}, "robot": [robot],
                                    "obstacle": [walls(4)]})
    cfg, _ = load_trained(NO_SCREEN)
    assert cfg.screen is None
    [ir] = run_irsim_trials(Forward(), cfg, path, [EVAL_SEED_BASE])
    [builtin] = run_trials(Forward(), cfg, [EVAL_SEED_BASE], env_of=seeded_env_fn(path))
    assert ir["outcome"] == builtin["outcome"] == "collision"
    assert ir["length"] == builtin["length"] == 18  # 0.5 m to the wall less the radius, 0.022 m a step
    assert math.isnan(ir["min_separation"]) and ir["moving_steps"] == 0  # one robot; no screen, nothing counted


def test_arrival_distance_sets_irsims_goal_threshold(tmp_path):
    robot = {**copy.deepcopy(ROBOT), "state": [1.0, 2.0, 0.0], "goal": [2.0, 2.0, 0]}
    path = write(tmp_path, "near", {"world": {"width": 4, "height": 4, "step_time": 0.1}, "robot": [robot],
                                    "obstacle": [walls(4)]})
    cfg, _ = load_trained(NO_SCREEN)
    for arrival, steps in ((0.3, 32), (0.8, 10)):  # first within (1 - arrival) / 0.022 m
        [ir] = run_irsim_trials(Forward(), cfg, path, [EVAL_SEED_BASE], arrival_distance=arrival)
        [builtin] = run_trials(Forward(), cfg, [EVAL_SEED_BASE], env_of=seeded_env_fn(path, arrival_distance=arrival))
        assert (ir["outcome"], ir["length"]) == (builtin["outcome"], builtin["length"]) == ("success", steps)


# --- evaluate_run and the CLI -------------------------------------------------------------------
def test_evaluate_in_irsim_and_builtin_on_a_scenario_write_the_same_columns(small_world, tmp_path, capsys):
    for sim in ("irsim", "builtin"):
        out = tmp_path / f"{sim}.csv"
        cli.main(["evaluate", str(OURS), "--sim", sim, "--scenario", str(small_world), "--episodes", "2",
                  "--arrival", "1.0", "--out", str(out)])
        assert out.read_text().splitlines()[0].split(",") == list(EVAL_COLUMNS)
        [row] = read_csv(out)
        assert (int(row["n_agents"]), float(row["width"]), float(row["episodes"])) == (2, 3.0, 2)  # the world's N, size
        episodes = out.with_name(f"{sim}_episodes.csv")
        assert episodes.read_text().splitlines()[0].split(",") == list(EPISODE_COLUMNS)
        returns = [float(e["team_return"]) for e in read_csv(episodes)]
        assert all(math.isnan(r) for r in returns) == (sim == "irsim")
    printed = capsys.readouterr().out
    assert f"in ir-sim on {small_world}" in printed and f"trials on {small_world}" in printed


def test_a_scenario_keeps_the_runs_n_unless_it_places_its_robots(tmp_path):
    rows = evaluate_run(OURS, episodes=1, arrivals=[5.0], scenario="swap", out=tmp_path / "swap.csv")  # arrive at once
    assert (rows[0]["n_agents"], rows[0]["success_rate"], rows[0]["avg_steps"]) == (4, 1.0, 1.0)  # the run's N


@pytest.mark.parametrize("kwargs, error, match", [
    ({"sim": "irsim"}, ValueError, r"--sim irsim: needs --scenario WORLD\.yaml"),
    ({"sim": "irsim", "scenario": "random"}, ValueError, r"--scenario random: .*not a scenario name"),
    ({"sim": "irsim", "scenario": str(ROOT / "envs" / "scenarios" / "swap.yaml")}, ValueError,
     r"swap\.yaml: not a world in ir-sim's format"),
    ({"sim": "irsim", "scenario": "nowhere.yaml"}, FileNotFoundError, r"--scenario nowhere\.yaml: no such file"),
    ({"sim": "gazebo"}, ValueError, r"--sim: 'gazebo' is not one of \['builtin', 'irsim'\]"),
    ({"sim": "irsim", "scenario": str(EVAL_WORLD), "n_agents": [3]}, ValueError,
     r"--n-agents: .*eval_random4\.yaml places 4 robots \(a fixed layout\), got 3"),
])
def test_wrong_arguments_are_clear_errors(kwargs, error, match, tmp_path):
    with pytest.raises(error, match=match):
        evaluate_run(OURS, episodes=1, arrivals=[1.0], out=tmp_path / "e.csv", **kwargs)


def test_default_out_never_overwrites_the_runs_own_eval():
    run = Path("run")
    assert default_out(run, None, "builtin", None) == run / "eval.csv"
    assert default_out(run, None, "irsim", EVAL_WORLD) == run / "eval_irsim_eval_random4.csv"
    assert default_out(run, Path("checkpoints/model_128.zip"), "builtin", "swap") == run / "eval_model_128_swap.csv"


def test_cli_reports_a_missing_scenario():
    with pytest.raises(SystemExit, match=r"gbsrl evaluate: --sim irsim: needs --scenario"):
        cli.main(["evaluate", str(OURS), "--sim", "irsim"])
