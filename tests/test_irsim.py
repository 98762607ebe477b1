"""Worlds in ir-sim's own YAML format (envs/irsim.py, irsim_values.py, irsim_shapes.py): groups,
distributions, shapes, LiDAR, what is honoured, ignored and refused, and a cross-check of the
LiDAR against ir-sim itself.

The ir-sim tests (``pytest.importorskip("irsim")``) build the same file in ir-sim 2.12 and compare
its first scan and its random draws with this env's. ir-sim polygonises circles (64 chords), so a
beam that hits a circle reads up to a few millimetres long there; beams that hit a polygon or a
line agree to float32 precision.
"""

from __future__ import annotations

import copy
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from envs import coop_nav_v0
from envs.geometry import cast_rays
from envs.irsim import irsim_lidar, irsim_to_scenario, irsim_with_lidar, is_irsim_world, lacks_lidar
from envs.scenario import load_scenario
from envs.spec import LidarSpec

DATA = Path(__file__).resolve().parent / "data" / "irsim"
SAMPLE = DATA.parent / "irsim_world.yaml"
CIRCLE_TOL = 5e-3
"""Largest difference allowed to ir-sim's range, metres: its circles are 64-gons (measured: 2.4 mm
on lidar_shapes.yaml, below 1.4 mm on the others)."""
EXACT_TOL = 1e-4
"""Largest difference allowed on beams whose first hit is a polygon or a line (float32 ranges)."""

BASE = {
    "world": {"width": 6, "height": 6, "step_time": 0.1},
    "robot": [{"kinematics": {"name": "diff"}, "shape": {"name": "circle", "radius": 0.2},
               "state": [1, 1, 0], "goal": [5, 5, 0],
               "sensors": [{"name": "lidar2d", "number": 8, "range_max": 3}]}],
    "obstacle": [{"shape": {"name": "circle", "radius": 0.3}, "state": [3, 3, 0]}],
}


def world(**edits) -> dict:
    """A fresh copy of the small valid world BASE, top-level blocks replaced by ``edits``."""
    data = copy.deepcopy(BASE)
    data.update(edits)
    return data


def robot(**keys) -> dict:
    """BASE's robot with some keys changed (a value None removes the key)."""
    entry = {**copy.deepcopy(BASE["robot"][0]), **keys}
    return {k: v for k, v in entry.items() if v is not None}


def convert(data: dict, **kw) -> dict:
    """irsim_to_scenario without warnings (they are tested on their own)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return irsim_to_scenario(data, "w.yaml", **kw)


def write(tmp_path: Path, data: dict) -> str:
    path = tmp_path / "w.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def ranges_from_obs(env, obs) -> np.ndarray:
    """``[N, B]`` the LiDAR block of every robot's observation row, in metres (ir-sim's beam order)."""
    rows = np.stack([obs[a] for a in env.possible_agents])
    return env.layout.split(rows).nodes[:, 0, env.layout.lidar_slice] * env.config.lidar.r_max


def segment_ranges(env) -> np.ndarray:
    """``[N, B]`` ranges of the same beams against the world's polygons and lines only (float64)."""
    lidar, pose = env.config.lidar, env.pose
    ox, oy, oth = lidar.offset
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    origins = np.stack([pose[:, 0] + c * ox - s * oy, pose[:, 1] + s * ox + c * oy], axis=-1)
    angles = pose[:, 2:3] + oth + lidar.angles
    return cast_rays(origins, angles, env.world.segments, np.zeros((0, 3)), lidar.r_max)


# --- groups and distributions --------------------------------------------------------------------
def test_manual_group_broadcasts_as_irsim():
    """Lists of numbers are shared; other lists hold one entry per object, padded with the last, cut."""
    group = robot(number=3, state=[[1, 1, 0], [2, 1, 0.5]], goal=[5, 5, 0],
                  shape=[{"name": "circle", "radius": 0.2}], color=["red", "green", "blue", "pink"])
    out = convert(world(robot=[group]))
    starts = [r["start"] for r in out["fixed"]["robots"]]
    assert starts == [[1, 1, 0], [2, 1, 0.5], [2, 1, 0.5]]  # padded with the last state
    assert [r["goal"] for r in out["fixed"]["robots"]] == [[5, 5]] * 3  # one goal shared
    assert out["n_agents"] == 3 and out["robot"]["radius"] == 0.2
    obstacles = [{"number": 2, "state": [[4, 8], [3, 2], [1, 1]], "shape": [{"name": "circle", "radius": 0.4},
                                                                            {"name": "circle", "radius": 0.1}]}]
    fixed = convert(world(obstacle=obstacles))["fixed"]["obstacles"]
    assert [(o["center"], o["radius"]) for o in fixed] == [([4, 8], 0.4), ([3, 2], 0.1)]  # the third state cut


def test_group_of_zero_and_a_single_mapping():
    out = convert(world(robot=robot(), obstacle=[{"number": 0, "shape": {"name": "circle"}}]))
    assert out["n_agents"] == 1 and out["fixed"]["obstacles"] == []


def test_circle_distribution_faces_the_centre_goals_opposite():
    group = robot(number=4, distribution={"name": "circle", "radius": 2, "center": [3, 3]}, state=[9, 9, 0])
    with pytest.warns(UserWarning, match=r"robot\[\*\]\.state"):  # ir-sim ignores it too
        out = irsim_to_scenario(world(robot=[group], obstacle=[]), "w.yaml")
    for i, r in enumerate(out["fixed"]["robots"]):
        phi = 2 * np.pi * i / 4
        np.testing.assert_allclose(r["start"], [3 + 2 * np.cos(phi), 3 + 2 * np.sin(phi), phi - np.pi], atol=1e-12)
        np.testing.assert_allclose(r["goal"], [3 - 2 * np.cos(phi), 3 - 2 * np.sin(phi)], atol=1e-12)


def test_circle_distribution_defaults_use_the_world_and_its_offset():
    data = world(world={"width": 8, "height": 6, "offset": [10, 20]}, obstacle=[],
                 robot=[robot(number=2, distribution={"name": "circle"})])
    starts = [r["start"] for r in convert(data)["fixed"]["robots"]]
    # centre [10 + 4, 20 + 3] and radius min(8, 6) / 2 - 0.5 in ir-sim's frame; [4, 3] here
    np.testing.assert_allclose(starts, [[6.5, 3, -np.pi], [1.5, 3, 0]], atol=1e-12)


def test_random_distribution_is_drawn_once_and_seeded():
    group = robot(number=4, distribution={"name": "random", "range_low": [1, 1, -3], "range_high": [5, 5, 3],
                                          "min_distance": 0.8})
    data = world(robot=[group], obstacle=[])
    a, b = convert(data), convert(data)
    assert a == b  # a fixed layout: the same positions every time
    starts = np.array([r["start"] for r in a["fixed"]["robots"]])
    assert np.all((starts >= [1, 1, -3]) & (starts <= [5, 5, 3]))
    gaps = np.linalg.norm(starts[:, None, :2] - starts[None, :, :2], axis=-1)[np.triu_indices(4, 1)]
    assert gaps.min() >= 0.8
    assert convert(data, seed=1) != a
    assert convert({**data, "custom": {"seed": 1}}) == convert(data, seed=1)
    assert convert({**data, "custom": {"seed": 1}}, seed=0) == a  # the argument wins


def test_random_shapes_are_seeded_and_within_their_ranges():
    shapes = [{"number": 3, "state": [[1, 4], [2, 4], [3, 4]],
               "shape": [{"name": "circle", "random_shape": True, "radius_range": [0.1, 0.3]},
                         {"name": "polygon", "random_shape": True, "avg_radius_range": [0.2, 0.4],
                          "num_vertices_range": [4, 6], "is_convex": True}]}]
    out = convert(world(obstacle=shapes))["fixed"]["obstacles"]
    assert 0.1 <= out[0]["radius"] <= 0.3
    for ob in out[1:]:
        v = np.asarray(ob["vertices"])
        assert 4 <= len(v) < 6 and np.linalg.norm(v - v.mean(axis=0), axis=1).max() < 0.9
    assert convert(world(obstacle=shapes)) == convert(world(obstacle=shapes))


# --- shapes, offset, LiDAR, robots ---------------------------------------------------------------
def test_shapes_are_placed_by_state_with_centre_wheelbase_and_compound():
    obstacles = [
        {"shape": {"name": "circle", "radius": 0.3, "center": [1, 0]}, "state": [2, 2, np.pi / 2]},
        {"shape": {"name": "rectangle", "length": 2, "width": 1, "wheelbase": 1}, "state": [4, 1, 0]},
        {"name": "crane", "state": [2, 4, np.pi / 2], "shape": {"name": "compound", "parts": [
            {"name": "rectangle", "length": 1, "width": 0.2},
            {"name": "circle", "radius": 0.25, "pose": [0.5, 0, 0]}]}},
    ]
    fixed = convert(world(obstacle=obstacles))["fixed"]["obstacles"]
    np.testing.assert_allclose(fixed[0]["center"], [2, 3], atol=1e-12)  # body-frame centre, rotated
    np.testing.assert_allclose(fixed[1]["vertices"], [[3.5, 0.5], [5.5, 0.5], [5.5, 1.5], [3.5, 1.5]])
    assert [o["name"] for o in fixed[2:]] == ["crane", "crane"]
    np.testing.assert_allclose(fixed[3]["center"], [2, 4.5], atol=1e-12)
    np.testing.assert_allclose(np.mean(fixed[2]["vertices"], axis=0), [2, 4], atol=1e-12)
    assert fixed[0]["name"] == "obstacle_1"  # ir-sim's default name: role and id (robots first)


def test_world_offset_shifts_everything():
    data = world(world={"width": 6, "height": 6, "offset": [-2, 5]},
                 robot=[robot(state=[-1, 6, 0], goal=[3, 10])],
                 obstacle=[{"shape": {"name": "linestring", "vertices": [[-2, 5], [4, 5]]}, "state": [0, 0, 0]}])
    out = convert(data)
    assert out["fixed"]["robots"] == [{"start": [1, 1, 0], "goal": [5, 5]}]
    assert out["fixed"]["obstacles"][0]["vertices"] == [[0, 0], [6, 0]]
    assert (out["width"], out["height"], out["boundary_walls"]) == (6, 6, False)


def test_defaults_are_irsims():
    out = convert(world(robot=[{"kinematics": {"name": "diff"}, "sensors": [{"type": "lidar2d"}]}], obstacle=[]))
    assert out["fixed"]["robots"] == [{"start": [1, 1, 0], "goal": [1, 9]}]
    assert out["robot"] == {"radius": 1.0, "v_min": -1, "v_max": 1, "w_min": -1, "w_max": 1}
    assert out["lidar"] == {"n_beams": 100, "fov": np.pi, "r_max": 10, "r_min": 0, "offset": [0, 0, 0],
                            "range_std": 0, "angle_std": 0}
    assert out["arrival_distance"] == 0.1 and out["dt"] == 0.1


def test_lidar_keys_map_onto_the_lidar_spec(tmp_path):
    lidar = {"name": "lidar2d", "range_min": 0.1, "range_max": 4, "angle_range": 9.0, "number": 20,
             "noise": True, "angle_std": 0.01, "offset": [0.05, 0, 0.1], "alpha": 0.3}
    with pytest.warns(UserWarning, match=r"robot\[\*\]\.sensors\[\*\]\.alpha"):
        env = coop_nav_v0.parallel_env(write(tmp_path, world(robot=[robot(sensors=[lidar], goal_threshold=0.25)])))
    spec = env.config.lidar
    assert (spec.n_beams, spec.fov, spec.r_max, spec.r_min) == (20, 2 * np.pi, 4, 0.1)  # angle_range clipped to 2 pi
    assert (spec.offset, spec.range_std, spec.angle_std) == ((0.05, 0, 0.1), 0.2, 0.01)  # ir-sim's std: 0.2
    assert env.config.arrival_distance == 0.25
    quiet = convert(world(robot=[robot(sensors=[{**lidar, "noise": False, "std": 0.5}])]))["lidar"]
    assert quiet["range_std"] == 0 and quiet["angle_std"] == 0  # std and angle_std act only with noise


def test_contact_sensor_and_irsim_block_and_sharing(tmp_path):
    sensors = [{"type": "contact2d"}, {"name": "lidar2d", "number": 8}]
    data = {"irsim": world(robot=[robot(number=2, state=[[1, 1, 0], [2, 1, 0]], sensors=sensors)]),
            "other_simulator": {"anything": 1}}
    assert is_irsim_world(data)
    with pytest.warns(UserWarning, match=r"robot\[\*\]\.sensors\[\*\] \(contact2d\)"):
        out = irsim_to_scenario(data, "w.yaml")
    assert out["lidar"]["n_beams"] == 8 and out["n_agents"] == 2


def test_a_plain_scenario_with_a_robot_spec_is_not_an_irsim_world(tmp_path):
    assert not is_irsim_world({"layout": "swap", "robot": {"radius": 0.2}})
    path = tmp_path / "mine.yaml"
    path.write_text("layout: swap\nn_agents: 2\nrobot: {radius: 0.12}\n")
    assert load_scenario(path).robot.radius == 0.12


def test_unobstructed_obstacles_neither_collide_nor_are_seen(tmp_path):
    ghost = {"name": "ghost", "shape": {"name": "circle", "radius": 0.3}, "state": [1.8, 1, 0], "unobstructed": True}
    data = world(robot=[robot(state=[1, 1, 0], goal=[5, 1], vel_min=[0, -1], vel_max=[0.5, 1])], obstacle=[ghost])
    with pytest.warns(UserWarning, match=r"obstacle\[\*\] \(ghost\)"):
        env = coop_nav_v0.parallel_env(write(tmp_path, data))
    obs, _ = env.reset(seed=0)
    assert np.all(ranges_from_obs(env, obs) == pytest.approx(3.0))  # nothing seen
    for _ in range(20):  # 1 m straight through it
        obs, _, term, _, infos = env.step({"robot_0": np.array([1.0, 0.0], dtype=np.float32)})
        assert not infos["robot_0"]["collided"] and not term["robot_0"]
    assert env.pose[0, 0] == pytest.approx(2.0)


def test_static_obstacles_with_controller_keys_are_accepted():
    parked = {"kinematics": {"name": "diff"}, "behavior": {"name": "dash"}, "static": True, "goal": [5, 5, 0],
              "shape": {"name": "circle", "radius": 0.2}, "state": [3, 1, 0]}
    still = {"kinematics": {"name": "omni"}, "shape": {"name": "circle", "radius": 0.2}, "state": [1, 3, 0]}
    frozen = {"kinematics": {"name": "static"}, "behavior": {"name": "rvo"}, "state": [4, 4, 0]}
    assert len(convert(world(obstacle=[parked, still, frozen]))["fixed"]["obstacles"]) == 3


# --- the warning ---------------------------------------------------------------------------------
def test_one_warning_lists_ignored_keys_sorted_and_compressed():
    lidar = {"name": "lidar2d", "number": 8, "alpha": 0.3, "plot": {"color": "r"}}
    group = robot(number=2, state=[[1, 1, 0], [2, 1, 0]], color=["red", "blue"], behavior={"name": "dash"},
                  plot={"show_text": True}, sensors=[lidar], name=["robot_0", "scout"])
    data = world(world={"width": 6, "height": 6, "sample_time": 0.2, "control_mode": "auto"}, robot=[group],
                 gui={"keyboard": {"backend": "mpl"}},
                 obstacle=[{"shape": {"name": "circle", "radius": 0.3}, "state": [3, 3], "color": "k"}])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        irsim_to_scenario(data, "w.yaml")
    assert len(caught) == 1 and caught[0].category is UserWarning
    listed = str(caught[0].message).split(": ", 2)[2].split(", ")
    assert listed == ["gui", "obstacle[*].color", "robot[*].behavior", "robot[*].color[*]", "robot[*].name[*]",
                      "robot[*].plot", "robot[*].sensors[*].alpha", "robot[*].sensors[*].plot", "world.control_mode",
                      "world.sample_time"]


def test_sample_world_and_fully_honoured_worlds_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        coop_nav_v0.parallel_env(str(SAMPLE))
        coop_nav_v0.parallel_env(str(DATA / "lidar_shapes.yaml"))


# --- robots without a LiDAR (most of ir-sim's own example worlds) --------------------------------
NO_SENSOR = [DATA / "no_sensor_groups.yaml", DATA / "no_sensor_circle10.yaml"]


def one_warning(path, **overrides):
    """The scenario of a file and the one warning its translation gives."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scenario = load_scenario(path, **overrides)
    assert len(caught) == 1 and caught[0].category is UserWarning, [str(w.message) for w in caught]
    return scenario, str(caught[0].message)


@pytest.mark.parametrize("path", NO_SENSOR, ids=[p.stem for p in NO_SENSOR])
def test_robots_without_sensors_get_the_envs_lidar_with_one_warning(path):
    scenario, message = one_warning(path)
    assert scenario.lidar == LidarSpec()  # the env's LiDAR
    assert "robots without a lidar2d get this env's LiDAR (36 beams over 180 degrees, 0-3.5 m, or the lidar= " \
           "override" in message and message.endswith(": robot[*].sensors")
    assert "robot[*].behavior" in message  # the file's other ignored keys, in the same warning
    wide, _ = one_warning(path, lidar={"n_beams": 24, "fov": 2 * np.pi})
    assert (wide.lidar.n_beams, wide.lidar.fov, wide.lidar.r_max) == (24, 2 * np.pi, 3.5)  # the override wins
    env = coop_nav_v0.parallel_env(scenario)
    obs, _ = env.reset(seed=0)
    assert ranges_from_obs(env, obs).shape == (scenario.n_agents, 36)


def test_groups_circle_and_every_obstacle_shape_of_the_sensorless_worlds():
    groups, _ = one_warning(NO_SENSOR[0])
    assert groups.n_agents == 8 and groups.n_max == 8  # 2 manual + 3 random + 3 on a circle
    starts = np.array([r.start for r in groups.fixed.robots])
    np.testing.assert_allclose(starts[:2], [[1, 1, 0], [1, 9, 0]])
    assert np.all((starts[2:5, :2] >= [1, 3]) & (starts[2:5, :2] <= [3, 7]))
    np.testing.assert_allclose(np.linalg.norm(starts[5:, :2] - [7, 5], axis=1), 1.5)
    placed = sorted((o.name, o.shape) for o in groups.fixed.obstacles)  # rectangles are polygons here
    assert placed == [("crane", "circle"), ("crane", "polygon"), ("crate", "polygon"), ("pillar", "circle"),
                      ("walls", "linestring"), ("wedge", "polygon")]  # the compound crane: its two parts
    circle, _ = one_warning(NO_SENSOR[1])
    assert circle.n_agents == 10 and circle.n_max == 10  # more than the training n_max of 8
    starts = np.array([r.start for r in circle.fixed.robots])
    np.testing.assert_allclose(np.linalg.norm(starts[:, :2] - [3, 3], axis=1), 1.6)


def test_a_contact_sensor_alone_is_no_lidar():
    out = convert(world(robot=[robot(sensors=[{"type": "contact2d"}])]))
    assert "lidar" not in out  # the scenario's own LiDAR
    assert load_scenario_data(out).lidar == LidarSpec()


def load_scenario_data(data: dict):
    """A scenario mapping as the env validates it."""
    from envs.scenario import ScenarioConfig
    from gbsrl_sb3.dataclass_io import from_dict

    return from_dict(ScenarioConfig, data, where="w.yaml")


def test_irsim_with_lidar_gives_the_sensor_where_none_is_and_changes_nothing_else():
    lidar = LidarSpec(n_beams=24, fov=2 * np.pi, r_max=4.0, range_std=0.01)
    data = world(robot=[robot(sensors=None), robot(number=2, state=[[2, 1, 0], [3, 1, 0]],
                                                    sensors=[[{"type": "contact2d"}], [{"name": "lidar2d"}]])])
    before = copy.deepcopy(data)
    out = irsim_with_lidar(data, lidar)
    assert data == before  # a copy
    assert lacks_lidar(data) and not lacks_lidar(out)
    sensor = irsim_lidar(lidar)
    assert out["robot"][0]["sensors"] == [sensor]
    assert out["robot"][1]["sensors"] == [[{"type": "contact2d"}, sensor], [{"name": "lidar2d"}]]
    assert irsim_with_lidar(world(), lidar) == world()  # every robot has a lidar2d already
    alone = convert(irsim_with_lidar(world(robot=[robot(sensors=None)]), lidar))["lidar"]
    assert load_scenario_data({**convert(world()), "lidar": alone}).lidar == lidar  # the round trip
    nested = irsim_with_lidar({"irsim": world(robot=[robot(sensors=None)])}, lidar)
    assert nested["irsim"]["robot"][0]["sensors"] == [sensor]


@pytest.mark.parametrize("path", NO_SENSOR, ids=[p.stem for p in NO_SENSOR])
def test_a_sensorless_world_given_the_lidar_scans_in_irsim_as_here(path, tmp_path):
    """ir-sim itself, on the world irsim_with_lidar writes: every robot's first scan is this env's."""
    scenario, _ = one_warning(path)
    copy_path = tmp_path / path.name
    copy_path.write_text(yaml.safe_dump(irsim_with_lidar(yaml.safe_load(path.read_text()), scenario.lidar)))
    ir = irsim_env(copy_path, seed=0)
    env = coop_nav_v0.parallel_env(scenario)
    obs, _ = env.reset(seed=0)
    for k, rob in enumerate(ir.robot_list):
        np.testing.assert_allclose(env.pose[k], rob.state[:3, 0], atol=1e-12)
    theirs = np.stack([np.asarray(ir.get_lidar_scan(k)["ranges"]) for k in range(len(ir.robot_list))])
    assert np.abs(ranges_from_obs(env, obs) - theirs).max() <= CIRCLE_TOL
    assert (theirs < scenario.lidar.r_max).mean() > 0.2  # walls and neighbours are seen


# --- refused -------------------------------------------------------------------------------------
def _obstacle(**keys) -> dict:
    return {"obstacle": [{"shape": {"name": "circle", "radius": 0.3}, "state": [3, 3, 0], **keys}]}


REFUSED = [
    ({"robot": [robot(kinematics={"name": "omni"})]}, r"w\.yaml: robot\[0\]\.kinematics: .*differential drives"),
    ({"robot": [robot(kinematics={"name": "acker"})]}, r"robot\[0\]\.kinematics: .*cannot be honoured"),
    ({"robot": [robot(kinematics=None)]}, r"robot\[0\]\.kinematics: missing: .*passive body"),
    ({"robot": [robot(kinematics={"name": "diff", "noise": True})]}, r"kinematics\.noise: motion noise"),
    ({"robot": [robot(acce=[3, float("inf")])]}, r"robot\[0\]\.acce: acceleration limits"),
    ({"robot": [robot(static=True)]}, r"robot\[0\]\.static: a static robot"),
    ({"robot": [robot(unobstructed=True)]}, r"robot\[0\]\.unobstructed: an unobstructed robot"),
    ({"robot": [robot(arrive_mode="state")]}, r"robot\[0\]\.arrive_mode: 'state' cannot be honoured"),
    ({"robot": [robot(velocity=[0.2, 0])]}, r"robot\[0\]\.velocity: an initial velocity"),
    ({"robot": [robot(shape={"name": "rectangle", "length": 0.4, "width": 0.2})]}, r"robot\[0\]\.shape: .*disks"),
    ({"robot": [robot(shape={"name": "circle", "radius": 0.2, "center": [0.1, 0]})]}, r"robot\[0\]\.shape: an off-centre"),
    ({"robot": [robot(), robot(state=[2, 1, 0], sensors=None)]},
     r"robot\[1\]\.sensors: robot 1 has no lidar2d \(it would get this env's LiDAR\), robot 0 has one"),
    ({"robot": [robot(sensors=None), robot(state=[2, 1, 0])]}, r"robot\[1\]\.sensors: robot 0 has no lidar2d"),
    ({"robot": [robot(sensors={"name": "lidar2d"})]}, r"robot\[0\]\.sensors: expected a list of sensors"),
    ({"robot": [robot(sensors=[{"name": "fmcw_lidar2d"}])]}, r"robot\[0\]\.sensors\[0\]: .*only lidar2d"),
    ({"robot": [robot(sensors=[{"name": "lidar2d"}] * 2)]}, r"robot\[0\]\.sensors: .*exactly one lidar2d, got 2"),
    ({"robot": [robot(sensors=[{"name": "lidar2d", "range_min": 4, "range_max": 3}])]}, r"sensors\[0\]: need 0 <= range_min"),
    ({"robot": [robot(sensors=[{"name": "lidar2d", "offset": [0.1, 0]}])]}, r"sensors\[0\]\.offset: expected 3 numbers"),
    ({"robot": [robot(goal=[[[5, 5, 0], [1, 5, 0]]])]}, r"robot\[0\]\.goal\[0\]: several goals"),
    ({"robot": [robot(colour="red")]}, r"robot\[0\]: unknown key 'colour'; did you mean 'color'"),
    ({"robot": [robot(number=2, state=[[1, 1, 0], [2, 1, 0]], vel_max=[[1, 1], [0.5, 1]])]},
     r"robot\[0\]\.vel_max\[1\]: robot 1 has vel_min/vel_max .* all robots must share"),
    ({"robot": [robot(), robot(state=[2, 1, 0], shape={"name": "circle", "radius": 0.3})]},
     r"robot\[1\]\.shape: robot 1 has shape 0\.3, robot 0 has 0\.2"),
    ({"robot": [robot(number=2, distribution={"name": "uniform"})]}, r"robot\[0\]\.distribution: expected .*manual"),
    ({"robot": [robot(distribution={"name": "random", "3d": True})]}, r"distribution\.3d: 3-D"),
    ({"robot": [robot(number=1.5)]}, r"robot\[0\]\.number: expected an integer >= 0"),
    ({"robot": []}, r"w\.yaml: robot: at least one robot"),
    ({"world": {"width": 6, "height": 6, "obstacle_map": "map.png"}}, r"world\.obstacle_map: an obstacle map"),
    ({"world": {"width": 6, "height": 6, "collision_mode": "contact"}},
     r"world\.collision_mode: 'contact' \(rigid-body pushing.*cannot be honoured"),
    ({"world": {"name": "room"}}, r"w\.yaml: world: unknown key 'name'"),
    ({"world": {"width": 0}}, r"world\.width: must be > 0"),
    (_obstacle(kinematics={"name": "diff"}, behavior={"name": "dash"}), r"obstacle\[0\]\.behavior: a moving obstacle"),
    (_obstacle(kinematics={"name": "omni"}, group_behavior={"name": "orca"}), r"obstacle\[0\]\.group_behavior: a moving"),
    (_obstacle(mass=2.0, velocity=[0.5, 0]), r"obstacle\[0\]\.velocity: a pushable body"),
    (_obstacle(kinematics={"name": "hover"}), r"obstacle\[0\]\.kinematics: expected a mapping with name in"),
    ({"obstacle": [{"shape": {"name": "map"}}]}, r"obstacle\[0\]\.shape: .*an obstacle map is not supported"),
    ({"obstacle": [{"shape": {"name": "polygon", "vertices": [[0, 0], [2, 2], [2, 0], [0, 1]]}}]},
     r"obstacle\[0\]\.shape\.vertices: edges 0 and 2 of the polygon cross"),
    ({"obstacle": [{"shape": {"name": "polygon", "vertices": [[0, 0], [1, 1], [2, 2]]}}]}, r"enclosing an area"),
    ({"obstacle": [{"shape": {"name": "compound", "parts": [{"name": "circle", "color": "r"}]}}]},
     r"obstacle\[0\]\.shape\.parts\[0\]: unknown key 'color'"),
    ({"obstacle": [{"shape": {"name": "compound", "parts": [{"name": "linestring", "vertices": [[0, 0], [1, 0]]}]}}]},
     r"obstacle\[0\]\.shape\.parts\[0\]: expected a mapping with name in"),
    ({"obstacle": [{"shape": [{"name": "circle", "radius": 0.2}, {"name": "circle", "radius": -1}], "number": 2,
                    "state": [[3, 3], [4, 4]]}]}, r"obstacle\[0\]\.shape\[1\]\.radius: a circle needs radius > 0"),
    ({"custom": {"seed": -1}}, r"custom\.seed: expected an integer >= 0"),
    ({"robots": []}, r"w\.yaml: unknown key 'robots'; did you mean 'robot'"),
]


@pytest.mark.parametrize("edits, match", REFUSED, ids=[m[:40] for _, m in REFUSED])
def test_what_cannot_be_honoured_is_an_error_naming_file_and_key(edits, match):
    with pytest.raises(ValueError, match=match):
        convert(world(**edits))


# --- cross-checks against ir-sim ------------------------------------------------------------------
def irsim_env(path: Path, seed: int | None = None):
    irsim = pytest.importorskip("irsim")
    return irsim.make(str(path), display=False, headless=True, log_level="ERROR", seed=seed)


@pytest.mark.parametrize("name", ["lidar_shapes", "lidar_offset", "groups"])
def test_lidar_matches_irsim(name):
    """The first scan of every robot, as ir-sim's: the same world, poses, beam order and offset."""
    path = DATA / f"{name}.yaml"
    ir = irsim_env(path, seed=7)  # groups.yaml draws with custom.seed 7
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = coop_nav_v0.parallel_env(str(path))
    obs, _ = env.reset(seed=0)
    offset = np.array([*ir._world.offset, 0.0])
    assert len(ir.robot_list) == env.config.n_agents
    for k, rob in enumerate(ir.robot_list):
        np.testing.assert_allclose(env.pose[k], rob.state[:3, 0] - offset, atol=1e-12)
    ours, exact = ranges_from_obs(env, obs), segment_ranges(env)
    theirs = np.stack([np.asarray(ir.get_lidar_scan(k)["ranges"]) for k in range(len(ir.robot_list))])
    diff = np.abs(ours - theirs)
    assert diff.max() <= CIRCLE_TOL, f"{name}: max |ours - ir-sim| = {diff.max():.2e} m"
    on_lines = np.abs(ours - exact) < 1e-6  # beams whose first hit is a polygon edge or a line
    assert on_lines.mean() > 0.3 and diff[on_lines].max() <= EXACT_TOL
    assert (theirs < env.config.lidar.r_max).mean() > 0.5  # the scene is seen, not empty


def test_groups_world_builds_irsims_objects():
    """Positions of every robot and goal, and the random group's polygons, equal ir-sim's draws."""
    path = DATA / "groups.yaml"
    ir = irsim_env(path, seed=7)
    with pytest.warns(UserWarning, match=r"robot\[\*\]\.behavior\[\*\].*left out.*obstacle\[\*\] \(ghost\)"):
        env = coop_nav_v0.parallel_env(str(path))
    env.reset(seed=0)
    offset = np.asarray(ir._world.offset, dtype=float)
    goals = np.array([rob.goal[:2, 0] for rob in ir.robot_list]) - offset
    np.testing.assert_allclose(env.world.goals, goals, atol=1e-12)
    built = [ob for ob in ir.obstacle_list if not ob.unobstructed]
    names = env.world.circle_names + env.world.shape_names
    assert sorted({ob.name for ob in built}) == sorted(set(names))
    for ob in built:
        if ob.shape == "polygon":
            ours = env.world.polygons[env.world.shape_names.index(ob.name)]
            np.testing.assert_allclose(ours, ob.vertices.T - offset, atol=1e-9)
        elif ob.shape == "circle":
            ours = env.world.circles[env.world.circle_names.index(ob.name)]
            np.testing.assert_allclose(ours[:2], np.asarray(ob.geometry.centroid.coords[0]) - offset, atol=1e-9)
            assert ours[2] == pytest.approx(ob.radius)


def test_random_world_draws_equal_irsims(tmp_path):
    """ir-sim's usage style (08random_obstacle): random robots, random circles and polygons."""
    data = {"world": {"width": 20, "height": 20, "offset": [5, -5]},
            "robot": [{"number": 5, "distribution": {"name": "random", "min_distance": 2.0},
                       "kinematics": {"name": "diff"}, "shape": {"name": "circle", "radius": 0.3},
                       "sensors": [{"type": "lidar2d"}]}],
            "obstacle": [{"number": 4, "distribution": {"name": "manual"}, "state": [[8, 0], [12, 4], [16, 8], [20, 12]],
                          "shape": [{"name": "polygon", "random_shape": True, "center_range": [-1, -1, 1, 1],
                                     "avg_radius_range": [0.5, 2], "irregularity_range": [0, 1],
                                     "spikeyness_range": [0, 1], "num_vertices_range": [4, 5]}]},
                         {"number": 3, "distribution": {"name": "random", "range_low": [10, 0, -3.14],
                                                        "range_high": [20, 10, 3.14]},
                          "shape": {"name": "circle", "random_shape": True, "radius_range": [0.2, 0.8]}}]}
    ir = irsim_env(write(tmp_path, data), seed=11)
    out = convert(data, seed=11)
    offset = np.array([5.0, -5.0])
    for mine, rob in zip(out["fixed"]["robots"], ir.robot_list, strict=True):
        np.testing.assert_allclose(mine["start"], rob.state[:3, 0] - [*offset, 0], atol=1e-12)
        np.testing.assert_allclose(mine["goal"], rob.goal[:2, 0] - offset, atol=1e-12)
    for mine, ob in zip(out["fixed"]["obstacles"], ir.obstacle_list, strict=True):
        if mine["shape"] == "circle":
            assert mine["radius"] == pytest.approx(ob.radius, abs=1e-12)
            np.testing.assert_allclose(mine["center"], ob.state[:2, 0] - offset, atol=1e-12)
        else:
            np.testing.assert_allclose(mine["vertices"], ob.vertices.T - offset, atol=1e-9)
    assert math.isclose(out["lidar"]["r_max"], ir.get_lidar_scan(0)["range_max"])


# --- a trained controller on a sensorless world, beyond n_max, in ir-sim and here ---------------------
SHIPPED = Path(__file__).resolve().parents[1] / "results" / "runs" / "ours" / "seed0"


@pytest.mark.skipif(not (SHIPPED / "model.zip").is_file(), reason="the shipped runs are not in this checkout")
@pytest.mark.parametrize("sim", ["irsim", "builtin"])
def test_zero_shot_beyond_n_max_on_a_sensorless_world(sim, tmp_path, capsys):
    """`gbsrl evaluate --sim irsim` hands ir-sim a copy of the world whose robots carry the env's LiDAR;
    10 robots are beyond the shipped policy's n_max (8): it is rebuilt for 10 slots."""
    if sim == "irsim":
        pytest.importorskip("irsim")
    from gbsrl_sb3 import cli
    from gbsrl_sb3.store.rundir import read_csv

    out = tmp_path / "mine" / "eval_circle10.csv"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cli.main(["evaluate", str(SHIPPED), "--sim", sim, "--scenario", str(NO_SENSOR[1]), "--episodes", "1",
                  "--arrival", "1.0", "-o", str(out)])
    (row,) = read_csv(out)
    assert (row["n_agents"], row["episodes"], row["scenario"]) == ("10", "1", "no_sensor_circle10")
    assert float(row["success_rate"]) + float(row["collision_rate"]) + float(row["timeout_rate"]) == 1.0
    (trial,) = read_csv(out.with_name("eval_circle10_episodes.csv"))
    assert trial["env_seed"] == "1000000"
    told = [str(w.message) for w in caught if "robots without a lidar2d" in str(w.message)]
    assert told and all(m.startswith(f"{NO_SENSOR[1]}: ") for m in told)  # the user's file, never the copy
    assert (out.parent / "config.yml").read_bytes() == (SHIPPED / "config.yml").read_bytes()  # gbsrl table reads it
    assert "10   6.0x6.0     1.00" in capsys.readouterr().out
