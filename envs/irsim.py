"""Read worlds written in ir-sim's YAML format (the simulator of the paper, ir-sim 2.x).

Only the subset that describes a static cooperative-navigation world is read; any other
key is an error that names it. ``tests/data/irsim_world.yaml`` is an example:

- ``world``: ``width``, ``height``, ``step_time``, ``offset``, ``collision_mode``
  (accepted; in this env the first collision always ends the episode)
- ``robot``: a list of robots with ``kinematics: {name: diff}``, ``shape: {name: circle,
  radius}``, ``state``, ``goal``, ``vel_min`` / ``vel_max``, ``goal_threshold`` and one
  ``lidar2d`` sensor (``range_max``, ``angle_range``, ``number``; ``range_min`` 0, no noise)
- ``obstacle``: circles, rectangles (``length`` along the body x axis, ``width`` along y,
  placed by ``state``), polygons and linestrings (vertices in the body frame, placed by
  ``state``)

ir-sim does not treat the world's border as an obstacle, so neither does a world read from
it: walls are linestrings. All robots must share one footprint, velocity limits, LiDAR and
goal threshold, since the policies share parameters.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.geometry import rectangle_vertices, transform_points
from gbsrl_sb3.dataclass_io import check_keys

WORLD_KEYS = ("width", "height", "step_time", "offset", "collision_mode", "sample_time", "control_mode")
ROBOT_KEYS = ("name", "kinematics", "shape", "state", "goal", "vel_min", "vel_max", "goal_threshold", "sensors", "color")
LIDAR_KEYS = ("name", "range_min", "range_max", "angle_range", "number", "noise")
OBSTACLE_KEYS = ("name", "shape", "state", "color")
SHAPE_KEYS = {
    "circle": ("name", "radius"),
    "rectangle": ("name", "length", "width"),
    "polygon": ("name", "vertices"),
    "linestring": ("name", "vertices"),
}


def is_irsim_world(data: dict) -> bool:
    """Whether a YAML mapping is an ir-sim world (it has ``world`` or ``robot`` at the top)."""
    return "world" in data or "robot" in data


def _num(value: Any, where: str) -> float:
    """A finite number from the file, or a ValueError naming the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _nums(values: Any, where: str) -> list[float]:
    """A list of finite numbers from the file."""
    if not isinstance(values, (list, tuple)):
        raise ValueError(f"{where}: expected a list of numbers, got {values!r}")
    return [_num(v, f"{where}[{i}]") for i, v in enumerate(values)]


def _count(value: Any, where: str) -> int:
    """A positive integer from the file (36.7 beams is an error, not 36)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{where}: expected a positive integer, got {value!r}")
    return value


def _lidar(sensors: Any, where: str) -> dict:
    if not isinstance(sensors, list) or len(sensors) != 1 or not isinstance(sensors[0], dict):
        raise ValueError(f"{where}.sensors: expected exactly one lidar2d sensor")
    lidar = sensors[0]
    check_keys(lidar, LIDAR_KEYS, f"{where}.sensors[0]")
    if lidar.get("name") != "lidar2d":
        raise ValueError(f"{where}.sensors[0].name: only 'lidar2d' is supported, got {lidar.get('name')!r}")
    if lidar.get("noise", False):
        raise ValueError(f"{where}.sensors[0].noise: noisy LiDAR is not supported, use False")
    at = f"{where}.sensors[0]"
    if _num(lidar.get("range_min", 0.0), f"{at}.range_min") != 0.0:
        raise ValueError(f"{at}.range_min: only 0 is supported")
    return {"n_beams": _count(lidar.get("number", 36), f"{at}.number"),
            "fov": _num(lidar.get("angle_range", np.pi), f"{at}.angle_range"),
            "r_max": _num(lidar.get("range_max", 3.5), f"{at}.range_max")}


def _robot(entry: dict, where: str) -> tuple[dict, dict, dict, float | None]:
    check_keys(entry, ROBOT_KEYS, where)
    kin = entry.get("kinematics", {"name": "diff"})
    if not isinstance(kin, dict) or kin.get("name") != "diff":
        raise ValueError(f"{where}.kinematics: only {{name: diff}} is supported, got {kin!r}")
    shape = entry.get("shape", {"name": "circle", "radius": 0.105})
    check_keys(shape, ("name", "radius"), f"{where}.shape")
    if shape.get("name") != "circle":
        raise ValueError(f"{where}.shape.name: only 'circle' robots are supported, got {shape.get('name')!r}")
    for key in ("state", "goal"):
        if key not in entry:
            raise ValueError(f"{where}: missing key {key!r}")
    state = _nums(entry["state"], f"{where}.state")
    state += [0.0] * (3 - len(state))
    robot = {"start": state[:3], "goal": _nums(entry["goal"], f"{where}.goal")[:2]}
    vmin = _nums(entry.get("vel_min", [0.0, -2.84]), f"{where}.vel_min")
    vmax = _nums(entry.get("vel_max", [0.22, 2.84]), f"{where}.vel_max")
    spec = {"radius": _num(shape.get("radius", 0.105), f"{where}.shape.radius"), "v_min": vmin[0], "v_max": vmax[0],
            "w_min": vmin[1], "w_max": vmax[1]}
    lidar = _lidar(entry.get("sensors", [{"name": "lidar2d"}]), where)
    threshold = entry.get("goal_threshold")
    return robot, spec, lidar, None if threshold is None else _num(threshold, f"{where}.goal_threshold")


def _obstacle(entry: dict, where: str) -> dict:
    check_keys(entry, OBSTACLE_KEYS, where)
    shape = entry.get("shape")
    if not isinstance(shape, dict) or shape.get("name") not in SHAPE_KEYS:
        raise ValueError(f"{where}.shape: expected a mapping with name in {sorted(SHAPE_KEYS)}, got {shape!r}")
    kind = shape["name"]
    check_keys(shape, SHAPE_KEYS[kind], f"{where}.shape")
    x, y, theta = [*_nums(entry.get("state", [0.0, 0.0, 0.0]), f"{where}.state"), 0.0, 0.0, 0.0][:3]
    name = str(entry.get("name", ""))
    if kind == "circle":
        radius = _num(shape.get("radius", 0.0), f"{where}.shape.radius")
        return {"shape": "circle", "name": name, "center": [x, y], "radius": radius}
    if kind == "rectangle":
        # stored as a polygon so the heading is applied once, here
        length = _num(shape.get("length", 0.0), f"{where}.shape.length")
        width = _num(shape.get("width", 0.0), f"{where}.shape.width")
        if length <= 0 or width <= 0:
            raise ValueError(f"{where}.shape: a rectangle needs length > 0 and width > 0, got {length}, {width}")
        vertices = rectangle_vertices(x, y, theta, length, width)
        return {"shape": "polygon", "name": name, "vertices": vertices.tolist()}
    points = [_nums(p, f"{where}.shape.vertices[{i}]") for i, p in enumerate(shape.get("vertices", []))]
    if any(len(p) != 2 for p in points):
        raise ValueError(f"{where}.shape.vertices: expected [x, y] pairs, got {shape.get('vertices')!r}")
    vertices = transform_points(np.asarray(points, dtype=np.float64).reshape(-1, 2), x, y, theta)
    return {"shape": kind, "name": name, "vertices": vertices.tolist()}


def irsim_to_scenario(data: dict, where: str = "world.yaml") -> dict:
    """Translate an ir-sim world mapping into this package's scenario mapping.

    :param data: the parsed YAML
    :param where: file name for error messages
    :return: a mapping for :class:`envs.scenario.ScenarioConfig` with ``layout: fixed``
    """
    check_keys(data, ("world", "robot", "obstacle"), where)
    world = data.get("world", {})
    check_keys(world, WORLD_KEYS, f"{where}: world")
    offset = _nums(world.get("offset", [0.0, 0.0]), f"{where}: world.offset")
    if offset != [0.0, 0.0]:
        raise ValueError(f"{where}: world.offset: only [0, 0] is supported, got {offset}")
    robots_in = data.get("robot", [])
    robots_in = [robots_in] if isinstance(robots_in, dict) else robots_in
    if not robots_in:
        raise ValueError(f"{where}: robot: at least one robot is needed")
    robots, specs, lidars, thresholds = [], [], [], []
    for i, entry in enumerate(robots_in):
        robot, spec, lidar, threshold = _robot(entry, f"{where}: robot[{i}]")
        robots.append(robot)
        specs.append(spec)
        lidars.append(lidar)
        thresholds.append(threshold)
    for key, values in (("shape/vel_min/vel_max", specs), ("sensors", lidars), ("goal_threshold", thresholds)):
        if any(v != values[0] for v in values):
            raise ValueError(f"{where}: robot[*].{key}: all robots must share it (parameter sharing)")
    obstacles = [_obstacle(e, f"{where}: obstacle[{i}]") for i, e in enumerate(data.get("obstacle") or [])]
    out = {
        "name": "irsim",
        "layout": "fixed",
        "n_agents": len(robots),
        "n_max": max(8, len(robots)),
        "width": _num(world.get("width", 10.0), f"{where}: world.width"),
        "height": _num(world.get("height", 10.0), f"{where}: world.height"),
        "dt": _num(world.get("step_time", 0.1), f"{where}: world.step_time"),
        "boundary_walls": False,
        "robot": specs[0],
        "lidar": lidars[0],
        "fixed": {"robots": robots, "obstacles": obstacles},
    }
    if thresholds[0] is not None:
        out["arrival_distance"] = thresholds[0]
    return out
