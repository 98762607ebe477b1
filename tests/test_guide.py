"""The map-based guide (envs.guide, ``guide: map``): path costs and sight lines against hand-computed
grids, waypoints that lie on the way and in sight, an env whose physics and reward the guide leaves
alone, and ``gbsrl evaluate --guide map``."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

from envs import coop_nav_v0
from envs.engine import WorldBatch
from envs.guide import GUIDE_CELL, build_guide, clear_lines, next_cells, path_lengths, waypoints
from envs.scenario import load_scenario
from envs.worlds import World, WorldSampler, make_world
from gbsrl_sb3.store.rundir import read_csv, read_scenario_evals

ROOT = Path(__file__).resolve().parents[1]
OURS = ROOT / "results" / "runs" / "ours" / "seed0"
C = GUIDE_CELL


def corridor_world(name: str = "corridor") -> tuple[World, object]:
    cfg = load_scenario(name, n_agents=4)
    return make_world(cfg, np.random.default_rng(0)), cfg


# --- path costs and sight lines, by hand ------------------------------------------------------
def test_path_lengths_on_an_open_grid_are_octile_distances():
    free = np.ones((5, 7), dtype=bool)
    cost = path_lengths(free, np.array([[0, 0], [4, 6]]))
    assert cost.shape == (2, 5, 7)
    assert cost[0, 3, 5] == pytest.approx(3 * math.sqrt(2) * C + 2 * C)  # 3 diagonal steps, 2 straight
    assert cost[0, 0, 0] == 0.0 and cost[1, 4, 6] == 0.0
    assert cost[1, 0, 0] == pytest.approx(4 * math.sqrt(2) * C + 2 * C)


def test_a_step_costs_its_length_times_the_mean_weight_of_its_two_cells():
    free = np.ones((1, 5), dtype=bool)
    weight = np.array([[1.0, 1.0, 3.0, 1.0, 1.0]])
    cost = path_lengths(free, np.array([[0, 0]]), weight=weight)
    assert cost[0, 0].tolist() == pytest.approx([0.0, C, 3 * C, 5 * C, 6 * C])


def test_a_wall_sends_the_path_through_its_gap_and_a_closed_room_is_unreachable():
    free = np.ones((5, 5), dtype=bool)
    free[:, 2] = False
    free[4, 2] = True  # the gap: the bottom cell of the wall's column
    cost = path_lengths(free, np.array([[0, 0]]))[0]
    # (0, 0) -> (4, 2): 2 straight + 2 diagonal steps; (4, 2) -> (0, 4): the same again
    assert cost[0, 4] == pytest.approx(4 * C + 4 * math.sqrt(2) * C)
    assert cost[4, 2] == pytest.approx(2 * C + 2 * math.sqrt(2) * C)
    assert np.isinf(cost[:4, 2]).all()  # the wall itself
    closed = free.copy()
    closed[4, 2] = False
    assert np.isinf(path_lengths(closed, np.array([[0, 0]]))[0][:, 3:]).all()


def test_the_next_cell_is_the_cheapest_neighbour_and_a_blocked_cell_leads_out():
    cost = np.array([[[0.0, 1.0, 2.0], [np.inf, np.inf, 3.0]]])  # a 2 x 3 grid; two blocked cells below
    assert next_cells(cost)[0].tolist() == [0, 0, 1, 0, 0, 1]  # the target stays; (1, 0) and (1, 1) lead up


def test_a_sight_line_is_clear_only_through_free_cells_inside_the_grid():
    free = np.ones((10, 10), dtype=bool)
    free[5, 5] = False  # the cell [0.5, 0.6] x [0.5, 0.6]
    starts = np.array([[0.15, 0.55], [0.15, 0.25], [0.55, 0.55], [0.15, 0.55], [0.25, 0.25]])
    ends = np.array([[0.95, 0.55], [0.95, 0.25], [0.55, 0.95], [1.5, 0.55], [0.25, 0.25]])
    # through the blocked cell; beside it; from inside it (the first cell is skipped); out of the grid; no length
    assert clear_lines(free, starts, ends).tolist() == [False, True, True, False, True]


# --- waypoints ----------------------------------------------------------------------------------
def guide_for(world: World, cfg, pos: np.ndarray, goals: np.ndarray):
    """The guide of ``world``'s obstacles for robots at ``pos`` going to ``goals``."""
    starts = np.column_stack([pos, np.zeros(len(pos))])
    return build_guide(World(starts, goals, world.circles, world.polygons, world.lines), cfg.width, cfg.height,
                       cfg.robot.radius)


def test_a_robot_that_sees_its_goal_keeps_it_and_one_behind_the_wall_gets_a_waypoint_in_sight_on_its_way():
    world, cfg = corridor_world()
    # 0: behind the wall's lower half; 1: straight through the gap; 2: absent (parked far away); 3: behind, above
    pos = np.array([[2.0, 1.0], [2.0, 2.5], [1.0e6, 1.0e6], [6.0, 4.0]])
    goals = np.array([[7.0, 1.0], [7.0, 2.5], [7.0, 1.0], [1.0, 4.0]])
    g = guide_for(world, cfg, pos, goals)
    assert g.free.shape == (50, 80) and not g.free[10, 40] and g.free[25, 40]  # the wall, its gap
    wp = waypoints(g, pos, goals, min_distance=0.0)  # the path's cells themselves
    assert wp[1].tolist() == goals[1].tolist() and wp[2].tolist() == goals[2].tolist()
    for i in (0, 3):
        assert not np.allclose(wp[i], goals[i])
        assert clear_lines(g.free, pos[i], wp[i])  # in sight
        cell = tuple(np.floor(wp[i][::-1] / C).astype(int))
        start = tuple(np.floor(pos[i][::-1] / C).astype(int))
        assert g.cost[i][cell] < g.cost[i][start]  # nearer the goal along the path
        assert 3.4 < wp[i][0] < 4.6 or 2.1 < wp[i][1] < 2.9  # at or in the gap, not along the wall


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(["corridor", "door"]), st.floats(0.3, 7.7), st.floats(0.3, 4.7), st.floats(0.3, 7.7),
       st.floats(0.3, 4.7))
def test_every_waypoint_is_the_goal_in_sight_or_a_cell_in_sight_nearer_the_goal(name, x, y, gx, gy):
    world, cfg = corridor_world(name)
    if world.clearance(np.array([[x, y], [gx, gy]])).min() <= cfg.robot.radius:
        return  # a robot or goal inside a wall: not a place the env puts one
    pos, goal = np.array([[x, y]]), np.array([[gx, gy]])
    g = guide_for(world, cfg, pos, goal)
    (wp,) = waypoints(g, pos, goal, min_distance=0.0)
    if np.array_equal(wp, goal[0]):
        assert clear_lines(g.free, pos, goal)[0]
    else:
        cell = tuple(np.floor(wp[::-1] / C).astype(int))
        assert g.free[cell] and clear_lines(g.free, pos, wp[None])[0]
        start = tuple(np.floor(np.array([y, x]) / C).astype(int))
        assert g.cost[0][cell] < g.cost[0][start] or not g.free[start]


@settings(max_examples=40, deadline=None)
@given(st.floats(0.3, 3.2), st.floats(0.3, 4.7), st.floats(0.5, 3.0))
def test_a_near_waypoint_is_pushed_out_along_its_ray_and_a_far_one_stays(x, y, reach):
    world, cfg = corridor_world("door")
    if world.clearance(np.array([[x, y]])).min() <= cfg.robot.radius:
        return
    pos, goal = np.array([[x, y]]), np.array([[7.0, 4.5]])  # in the other room, behind the wall
    g = guide_for(world, cfg, pos, goal)
    (cell,), (wp,) = waypoints(g, pos, goal, min_distance=0.0), waypoints(g, pos, goal, min_distance=reach)
    if np.array_equal(cell, goal[0]):
        assert np.array_equal(wp, goal[0])
        return
    ray, pushed = cell - pos[0], wp - pos[0]
    assert np.hypot(*pushed) == pytest.approx(max(np.hypot(*ray), reach))
    assert ray[0] * pushed[1] - ray[1] * pushed[0] == pytest.approx(0.0, abs=1e-9) and ray @ pushed > 0  # the same ray


# --- the env ------------------------------------------------------------------------------------
def batches(name: str, n_worlds: int = 3) -> tuple[WorldBatch, WorldBatch]:
    out = []
    for guide in ("none", "map"):
        cfg = load_scenario(name, n_agents=4, guide=guide)
        batch, sampler = WorldBatch(cfg, n_worlds), WorldSampler(cfg)
        batch.load(list(range(n_worlds)), [sampler.draw(np.random.default_rng(k)) for k in range(n_worlds)])
        out.append(batch)
    return out[0], out[1]


@pytest.mark.parametrize("name", ["corridor", "suite"])
def test_the_guide_changes_the_rows_goal_columns_only_never_the_physics_or_the_reward(name):
    plain, guided = batches(name)
    lay = plain.layout
    rng = np.random.default_rng(0)
    changed = 0
    for _ in range(150):
        act = rng.uniform(-1, 1, (3, 4, 2))
        for a, b in zip(plain.step(act), guided.step(act)):
            assert np.array_equal(a, b)  # reward, collisions, ends
        pa, pb = lay.split(plain.observe()), lay.split(guided.observe())
        for part in ("poses", "comm", "present", "adjacency"):
            assert np.array_equal(getattr(pa, part), getattr(pb, part))
        assert np.array_equal(pa.nodes[..., :-3], pb.nodes[..., :-3])  # LiDAR and own state
        changed += int((pa.nodes[..., -3:] != pb.nodes[..., -3:]).any())  # the goal's dx, dy and bearing
    assert changed > 0


def test_with_no_obstacle_in_the_way_the_guided_rows_are_the_rows():
    plain, guided = batches("swap")  # no pillar: every goal in sight
    assert plain.observe().tobytes() == guided.observe().tobytes()


def test_a_guided_env_passes_pettingzoos_parallel_api_test():
    parallel_api_test(coop_nav_v0.parallel_env("door", guide="map", t_max=40), num_cycles=60)


def test_a_guide_that_does_not_exist_is_named_with_the_choices():
    with pytest.raises(ValueError, match=r"guide: 'maps' is not one of \('none', 'map'\)"):
        load_scenario("corridor", guide="maps")


# --- gbsrl evaluate --guide map ---------------------------------------------------------------
def gbsrl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gbsrl_sb3", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)


def test_evaluate_with_the_guide_writes_its_own_files_and_says_so_in_every_row(tmp_path):
    door = tmp_path / "door.yaml"  # the door, cut short
    door.write_text((ROOT / "envs" / "scenarios" / "door.yaml").read_text().replace("t_max: 600", "t_max: 60"))
    res = gbsrl("evaluate", str(OURS), "--scenario", str(door), "--episodes", "2", "--arrival", "1.0", "--guide", "map",
                "--no-progress", "-o", str(tmp_path))
    assert res.returncode == 0, res.stderr
    rows = read_csv(tmp_path / "eval_door_guide-map.csv")
    trials = read_csv(tmp_path / "eval_door_guide-map_episodes.csv")
    assert [r["guide"] for r in rows] == ["map"] and [r["guide"] for r in trials] == ["map", "map"]
    assert read_scenario_evals(tmp_path) == []  # the tables leave a guided evaluation out
    from gbsrl_sb3.run.evaluate import evaluate_run

    (row,) = evaluate_run(OURS, episodes=1, arrivals=[1.0], scenario=door, out=tmp_path / "plain.csv")
    assert row["guide"] == "none" and read_csv(tmp_path / "plain.csv")[0]["guide"] == "none"


def test_the_guide_is_refused_on_an_irsim_world_before_any_trial(tmp_path):
    from gbsrl_sb3.run.evaluate import evaluate_run

    world = ROOT / "tests" / "data" / "irsim_world.yaml"
    with pytest.raises(ValueError, match="--guide: the map-based guide reads the built-in env's worlds"):
        evaluate_run(OURS, episodes=1, arrivals=[1.0], scenario=world, guide="map", out=tmp_path / "e.csv")
    assert not list(tmp_path.iterdir())


def test_an_episode_with_fewer_robots_than_rows_guides_only_its_robots():
    """n_agents_choices: the guide holds paths for the episode's robots alone; absent rows stay zeros."""
    cfg = load_scenario("door", n_agents=4, guide="map", n_agents_choices=[2])
    batch, sampler = WorldBatch(cfg, 2), WorldSampler(cfg)
    batch.load([0, 1], [sampler.draw(np.random.default_rng(k)) for k in range(2)])
    assert [g.cost.shape[0] for g in batch.guides] == [2, 2] and list(batch.n_present) == [2, 2]
    rng = np.random.default_rng(1)
    hidden = 0
    for _ in range(60):
        batch.step(rng.uniform(-1, 1, (2, 4, 2)))
        assert not batch.observe().reshape(2, 4, -1)[:, 2:].any()  # the absent robots' rows
        hidden += int((batch.row_goals(slice(None))[:, :2] != batch.goals[:, :2]).any())
    assert hidden > 0  # the wall hides some goals: the robots were guided
