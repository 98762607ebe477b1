"""Read worlds written in ir-sim's YAML format (ir-sim 2.12, the simulator of the paper).

A world file is translated once, at load time, into this env's ``fixed`` layout
(:class:`envs.scenario.FixedLayout`); ``docs/irsim.md`` has the full table of keys. This module
reads the groups, robots, obstacles and the world; :mod:`envs.irsim_values` reads the values
(numbers, flags, vertices) and :mod:`envs.irsim_shapes` the shapes. In short:

- **Groups** expand as ir-sim's ``ObjectFactory`` does: ``number`` objects per entry, placed by
  ``distribution`` ``manual`` (``state`` / ``goal`` lists, padded with their last entry or
  cut), ``circle`` (``center``, ``radius``; each object faces the centre, its goal opposite) or
  ``random`` (``range_low``, ``range_high``, ``min_distance``). Any other key of a group is one
  value for all, or a list with one entry per object (``shape``, ``color``, ``name``, ...).
- **Randomness** (``random`` distributions, ``random_shape`` circles and polygons) is drawn
  once here, with ir-sim's algorithms in ir-sim's order, from ``numpy.random.default_rng(seed)``
  where ``seed`` is ``custom.seed`` of the file or 0. The layout is ``fixed``: a random group
  becomes fixed positions, the same in every episode. ``irsim.make(path, seed=seed)`` draws the
  very same world.
- **Honoured**: ``world`` ``width`` / ``height`` / ``step_time`` / ``offset`` (this env's
  (x, y) is ir-sim's (x, y) minus ``offset``, so its world is [0, width] x [0, height]);
  diff-drive disk robots with ``vel_min`` / ``vel_max``, ``goal_threshold`` and one ``lidar2d``
  (``number``, ``range_min``, ``range_max``, ``angle_range``, ``offset``, ``noise`` with ``std``
  and ``angle_std``); static circle (with ``center``), rectangle, polygon, linestring and
  compound obstacles, placed by their ``state``. ``unobstructed`` obstacles neither collide nor
  return a LiDAR hit in ir-sim, so they are left out of the world.
- **Ignored**, listed in one ``UserWarning`` per file: drawing keys (``color``, ``plot``,
  ``alpha``, ``gui``, ...), ir-sim's own controllers (``behavior`` of a learning robot,
  ``control_mode``, ...), contact physics (``mass``, ``friction``, ...) and values a
  distribution overrides.
- **Robots without a LiDAR** (no ``sensors``, as in most of ir-sim's own example worlds, or
  only ``contact2d``) get this env's LiDAR: the scenario's ``lidar`` (:class:`envs.spec.LidarSpec`'s
  defaults, or the ``lidar=`` override), named in the same one warning.
  :func:`irsim_with_lidar` writes that LiDAR into the world for ir-sim itself.
- **Refused** with an error naming file, key and why: anything that would change what a
  learning robot does or sees (other kinematics than diff, motion noise, acceleration limits,
  a non-disk robot, moving obstacles, obstacle maps, ``collision_mode: contact``, several
  goals, ...). Unknown keys are errors too (ir-sim only warns), so typos do not pass unnoticed.

ir-sim does not treat the world's border as an obstacle, so neither does a world read from it:
walls are linestrings. All robots must share one footprint, velocity limits, LiDAR and goal
threshold, since the policies share parameters. Robot k of the env is the k-th robot of the
file once groups are expanded (``fixed.robots[k]`` in messages, ir-sim's ``robot_list[k]``).
"""

from __future__ import annotations

import copy
import re
import warnings
from typing import Any

import numpy as np

from envs.irsim_shapes import _Local, _shape
from envs.irsim_values import _count, _flag, _is_numbers, _num, _nums, _Object, _Reader
from envs.spec import LidarSpec
from gbsrl_sb3.dataclass_io import check_keys

DEFAULT_SEED = 0
"""Seed of the random draws when the file gives no ``custom.seed``."""

TOP_KEYS = ("world", "robot", "obstacle", "gui", "custom")
WORLD_KEYS = ("width", "height", "step_time", "offset", "collision_mode", "obstacle_map")
WORLD_IGNORED = ("sample_time", "step_mode", "control_mode", "gravity", "friction", "restitution", "drive_tau",
                 "mdownsample", "fog_map", "fog_map_resolution", "plot", "status")
COLLISION_MODES = {"stop": True, "unobstructed_obstacles": True, "reactive": False, "unobstructed": False}
"""Accepted collision modes: True where ir-sim does what this env does (the robot stops), False
where it lets the robot go on, which differs only after the first collision (it ends an episode here)."""
GROUP_KEYS = ("number", "distribution", "state", "goal")
OBJECT_KEYS = ("shape", "kinematics", "velocity", "color", "static", "mass", "friction", "inertia", "restitution",
               "vel_min", "vel_max", "acce", "angle_range", "behavior", "group_behavior", "goal_threshold", "sensors",
               "arrive_mode", "description", "group", "group_name", "state_dim", "vel_dim", "unobstructed", "fov",
               "fov_radius", "name", "plot")
"""ir-sim's ``ObjectBase`` parameters (``role`` is set by ir-sim itself)."""
ROBOT_IGNORED = ("color", "plot", "description", "behavior", "group_behavior", "group", "group_name", "fov",
                 "fov_radius", "angle_range", "mass", "friction", "inertia", "restitution", "state_dim", "vel_dim")
OBSTACLE_IGNORED = (*ROBOT_IGNORED, "kinematics", "velocity", "vel_min", "vel_max", "acce", "goal_threshold",
                    "arrive_mode", "sensors")
DISTRIBUTION_KEYS = {"manual": ("name", "3d"), "random": ("name", "3d", "range_low", "range_high", "min_distance"),
                     "circle": ("name", "3d", "center", "radius")}
KINEMATICS = ("diff", "omni", "omni_angular", "acker", "static")
LIDAR_KEYS = ("name", "type", "range_min", "range_max", "angle_range", "number", "noise", "std", "angle_std", "offset",
              "scan_time", "alpha", "has_velocity", "color", "plot")
LIDAR_IGNORED = ("scan_time", "alpha", "has_velocity", "color", "plot")


# --- groups -------------------------------------------------------------------------------------
def _per_object(value: Any, number: int, path: str) -> list[tuple[Any, str]]:
    """ir-sim's ``convert_list_length``: one value per object of a group, with its path.

    A scalar, a mapping or a list of numbers is shared; any other list holds one entry per
    object, padded with its last entry or cut.
    """
    if number == 0:
        return []
    if not isinstance(value, list) or not value or _is_numbers(value):
        return [(value, path)] * number
    items = [(v, f"{path}[{i}]") for i, v in enumerate(value[:number])]
    return items + [items[-1]] * (number - len(items))


def _per_object_sensors(value: Any, number: int, path: str) -> list[tuple[Any, str]]:
    """ir-sim's ``convert_list_length_dict``: a list of sensor mappings is shared by the group,
    a list of such lists holds one per object."""
    if not isinstance(value, list) or all(isinstance(v, dict) for v in value):
        return [(value, path)] * number
    return _per_object(value, number, path)


def _uniform_points(low: list[float], high: list[float], number: int, min_distance: float,
                    rng: np.random.Generator) -> list[list[float]]:
    """ir-sim's ``random_uniform``: ``number`` poses drawn one after the other, each redrawn (up
    to 1000 times, then kept anyway) until it is ``min_distance`` from the earlier ones."""
    lo, hi = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    points = np.zeros((3, number))
    for i in range(number):
        for _ in range(1000):
            candidate = rng.uniform(lo, hi)
            if i == 0:
                break
            if np.min(np.linalg.norm(points[:2, :i] - candidate[:2, None], axis=0)) >= min_distance:
                break
        points[:, i] = candidate
    return points.T.tolist()


def _random_poses(dist: dict, number: int, path: str, ctx: _Reader) -> tuple[list, list]:
    """States, then goals, of a ``random`` distribution (ir-sim's defaults: the world inset by 0.5 m)."""
    ox, oy = ctx.offset
    low = _nums(dist.get("range_low", [ox + 0.5, oy + 0.5, -np.pi]), ctx.at(f"{path}.range_low"), 3)
    high = _nums(dist.get("range_high", [ox + ctx.width - 0.5, oy + ctx.height - 0.5, np.pi]),
                 ctx.at(f"{path}.range_high"), 3)
    gap = _num(dist.get("min_distance", 1.0), ctx.at(f"{path}.min_distance"))
    states = _uniform_points(low, high, number, gap, ctx.rng)
    goals = _uniform_points(low, high, number, gap, ctx.rng)
    return [(s, path) for s in states], [(g, path) for g in goals]


def _circle_poses(dist: dict, number: int, path: str, ctx: _Reader) -> tuple[list, list]:
    """A ``circle`` distribution: object i at angle 2 pi i / number facing the centre, its goal opposite."""
    ox, oy = ctx.offset
    radius = _num(dist.get("radius", min(ctx.width, ctx.height) / 2 - 0.5), ctx.at(f"{path}.radius"))
    center = _nums(dist.get("center", [ox + ctx.width / 2, oy + ctx.height / 2, 0]), ctx.at(f"{path}.center"))
    if len(center) < 2:
        raise ctx.error(f"{path}.center", f"expected [x, y], got {center}")
    states, goals = [], []
    for i in range(number):
        theta = 2 * np.pi * i / number
        c, s = radius * np.cos(theta), radius * np.sin(theta)
        states.append(([center[0] + c, center[1] + s, theta - np.pi], path))
        goals.append(([center[0] - c, center[1] - s, theta - np.pi], path))
    return states, goals


def _distribute(entry: dict, number: int, path: str, ctx: _Reader) -> tuple[list, list]:
    """Every object's state and goal, with their paths, as ir-sim's ``generate_state_list``."""
    dist = entry.get("distribution")
    dist = {"name": "manual"} if dist is None else dist
    dpath = f"{path}.distribution"
    if not isinstance(dist, dict) or dist.get("name") not in DISTRIBUTION_KEYS:
        raise ctx.error(dpath, f"expected a mapping with name manual, random or circle, got {dist!r}")
    check_keys(dist, DISTRIBUTION_KEYS[dist["name"]], ctx.at(dpath))
    if _flag(dist.get("3d"), ctx.at(f"{dpath}.3d")):
        raise ctx.error(f"{dpath}.3d", "3-D distributions are not supported (nor by ir-sim 2.12)")
    if dist["name"] == "manual":
        state = [1, 1, 0] if entry.get("state") is None else entry["state"]
        goal = [1, 9, 0] if entry.get("goal") is None else entry["goal"]
        return _per_object(state, number, f"{path}.state"), _per_object(goal, number, f"{path}.goal")
    for key in ("state", "goal"):
        if key in entry:
            ctx.ignored.add(f"{path}.{key}")  # ir-sim draws them
    make = _random_poses if dist["name"] == "random" else _circle_poses
    return make(dist, number, dpath, ctx)


def _expand(entry: Any, path: str, ctx: _Reader) -> list[_Object]:
    """The objects of one group entry of ``robot`` / ``obstacle``, their states drawn."""
    if not isinstance(entry, dict):
        raise ctx.error(path, f"expected a mapping, got {entry!r}")
    check_keys(entry, GROUP_KEYS + OBJECT_KEYS, ctx.at(path))
    number = _count(entry.get("number", 1), ctx.at(f"{path}.number"), low=0)
    states, goals = _distribute(entry, number, path, ctx)
    columns = {key: (_per_object_sensors if key == "sensors" else _per_object)(value, number, f"{path}.{key}")
               for key, value in entry.items() if key not in GROUP_KEYS}
    given = frozenset(entry)
    return [_Object(path, {**{k: v[i] for k, v in columns.items()}, "state": states[i], "goal": goals[i]}, given)
            for i in range(number)]


def _entries(value: Any, key: str, ctx: _Reader) -> list[tuple[str, dict]]:
    """The group entries under ``robot`` / ``obstacle`` (a list, one mapping or nothing), with paths."""
    if value is None:
        return []
    if isinstance(value, dict):
        return [(f"{key}[0]", value)]
    if not isinstance(value, list):
        raise ctx.error(key, f"expected a list of objects, got {value!r}")
    return [(f"{key}[{i}]", entry) for i, entry in enumerate(value)]

# --- objects ------------------------------------------------------------------------------------
def _pose(obj: _Object, ctx: _Reader) -> list[float]:
    """An object's ``state`` as [x, y, theta]: truncated or zero-padded as ir-sim's ``fit_length``."""
    state = _nums(obj.get("state"), ctx.at(obj.path_of("state")))
    return [*state, 0.0, 0.0, 0.0][:3]


def _goal(obj: _Object, ctx: _Reader) -> list[float]:
    """A robot's one goal [x, y] (its heading is never checked: ``arrive_mode`` is ``position``)."""
    goal, path = obj.get("goal"), obj.path_of("goal")
    if isinstance(goal, list) and goal and isinstance(goal[0], (list, tuple)):
        if len(goal) > 1:
            raise ctx.error(path, f"several goals (waypoints) cannot be honoured: this env gives each robot one "
                                  f"goal, got {goal!r}")
        goal, path = goal[0], f"{path}[0]"
    values = _nums(goal, ctx.at(path))
    if len(values) < 2:
        raise ctx.error(path, f"expected [x, y] or [x, y, theta], got {goal!r}")
    return values[:2]


def _ignore(obj: _Object, keys: tuple[str, ...], ctx: _Reader) -> None:
    """Record the keys among ``keys`` that the object's group sets, as accepted without effect."""
    for key in keys:
        if key in obj.given:
            ctx.ignored.add(obj.path_of(key))


def _diff_drive(obj: _Object, ctx: _Reader) -> None:
    """A learning robot is a noiseless differential drive (ir-sim's kinematics ``diff``)."""
    kin, path = obj.get("kinematics"), obj.path_of("kinematics")
    if kin is None:
        raise ctx.error(path, "missing: ir-sim makes a robot without kinematics a passive body that never drives "
                              "itself; a learning robot needs kinematics: {name: diff}")
    name = (kin.get("name") or "diff") if isinstance(kin, dict) else None
    if not isinstance(name, str) or name.lower() != "diff":
        raise ctx.error(path, f"{kin!r} cannot be honoured: this env's robots are differential drives ({{name: diff}}); "
                              f"other kinematics ({', '.join(k for k in KINEMATICS if k != 'diff')}) are not supported")
    check_keys(kin, ("name", "noise", "alpha", "tau"), ctx.at(path))
    if _flag(kin.get("noise"), ctx.at(f"{path}.noise")):
        raise ctx.error(f"{path}.noise", "motion noise cannot be honoured: this env's robots move exactly as commanded")
    if "tau" in kin:
        ctx.ignored.add(f"{path}.tau")  # a drive lag of collision_mode contact only


def _robot_flags(obj: _Object, ctx: _Reader) -> None:
    """Refuse what would make a learning robot behave otherwise than this env's robots."""
    if _flag(obj.get("static"), ctx.at(obj.path_of("static"))):
        raise ctx.error(obj.path_of("static"), "a static robot cannot learn: remove it or make it an obstacle")
    if _flag(obj.get("unobstructed"), ctx.at(obj.path_of("unobstructed"))):
        raise ctx.error(obj.path_of("unobstructed"), "an unobstructed robot (one that passes through everything) "
                                                     "cannot be honoured: every collision ends an episode here")
    mode = obj.get("arrive_mode", "position")
    if mode != "position":
        raise ctx.error(obj.path_of("arrive_mode"), f"{mode!r} cannot be honoured: a robot arrives when its position "
                                                    "is within goal_threshold of its goal ('position')")
    acce = obj.get("acce")
    if acce is not None and (not isinstance(acce, list) or any(a != float("inf") for a in acce)):
        raise ctx.error(obj.path_of("acce"), f"acceleration limits cannot be honoured: this env's robots reach any "
                                             f"velocity within one step; remove acce or use [.inf, .inf], got {acce!r}")
    velocity = obj.get("velocity")
    if velocity is not None and any(_nums(velocity, ctx.at(obj.path_of("velocity")))):
        raise ctx.error(obj.path_of("velocity"), f"an initial velocity cannot be honoured: every robot starts at rest, "
                                                 f"got {velocity!r}")


def _radius(obj: _Object, ctx: _Reader) -> float:
    """A learning robot's footprint: a disk centred on the robot."""
    path = obj.path_of("shape")
    parts = _shape(obj.get("shape"), path, ctx)
    if len(parts) != 1 or parts[0].kind != "circle":
        raise ctx.error(path, "this env's robots are disks: use shape {name: circle, radius: ...}")
    if np.any(parts[0].points != 0):
        raise ctx.error(path, "an off-centre disk (center or wheelbase) cannot be honoured: robots turn about their "
                              "centre here")
    return parts[0].radius


def _limits(obj: _Object, ctx: _Reader) -> dict:
    """``vel_min`` / ``vel_max`` [v, w] (ir-sim's diff defaults [-1, -1] / [1, 1])."""
    vmin = _nums(obj.get("vel_min", [-1.0, -1.0]), ctx.at(obj.path_of("vel_min")), 2)
    vmax = _nums(obj.get("vel_max", [1.0, 1.0]), ctx.at(obj.path_of("vel_max")), 2)
    if not (vmin[0] < vmax[0] and vmin[1] < vmax[1]):
        raise ctx.error(obj.path_of("vel_max"), f"need vel_min < vel_max in both entries, got {vmin}, {vmax}")
    return {"v_min": vmin[0], "v_max": vmax[0], "w_min": vmin[1], "w_max": vmax[1]}


def _lidar(sensor: dict, path: str, ctx: _Reader) -> dict:
    """One ``lidar2d`` as this env's :class:`envs.spec.LidarSpec` (ir-sim's defaults: 100 beams over
    pi, 0-10 m, noise std 0.2 m once ``noise`` is on)."""
    check_keys(sensor, LIDAR_KEYS, ctx.at(path))
    ctx.ignored.update(f"{path}.{key}" for key in LIDAR_IGNORED if key in sensor)
    n_beams = _count(sensor.get("number", 100), ctx.at(f"{path}.number"))
    r_max = _num(sensor.get("range_max", 10.0), ctx.at(f"{path}.range_max"))
    r_min = _num(sensor.get("range_min", 0.0), ctx.at(f"{path}.range_min"))
    if not 0 <= r_min < r_max:
        raise ctx.error(path, f"need 0 <= range_min < range_max, got {r_min}, {r_max}")
    fov = min(_num(sensor.get("angle_range", np.pi), ctx.at(f"{path}.angle_range")), 2 * np.pi)  # ir-sim's ClipTo2Pi
    if fov <= 0:
        raise ctx.error(f"{path}.angle_range", f"must be > 0, got {fov}")
    offset = _nums(sensor.get("offset", [0.0, 0.0, 0.0]), ctx.at(f"{path}.offset"), 3)
    noise = _flag(sensor.get("noise"), ctx.at(f"{path}.noise"))
    std = _num(sensor.get("std", 0.2), ctx.at(f"{path}.std"))
    angle_std = _num(sensor.get("angle_std", 0.0), ctx.at(f"{path}.angle_std"))
    if std < 0 or angle_std < 0:
        raise ctx.error(path, f"std and angle_std must be >= 0, got {std}, {angle_std}")
    return {"n_beams": n_beams, "fov": fov, "r_max": r_max, "r_min": r_min, "offset": offset,
            "range_std": std if noise else 0.0, "angle_std": angle_std if noise else 0.0}


def _sensor_kind(sensor: Any) -> str | None:
    """A sensor entry's kind as ir-sim reads it (``name``, else ``type``, else ``lidar2d``); None for a non-mapping."""
    return sensor.get("name", sensor.get("type", "lidar2d")) if isinstance(sensor, dict) else None


def _robot_lidar(obj: _Object, ctx: _Reader) -> dict | None:
    """The robot's one LiDAR (``contact2d`` sensors are accepted and ignored), or None for a
    robot without a ``lidar2d``: it gets this env's LiDAR (recorded for the warning)."""
    sensors, path = obj.get("sensors"), obj.path_of("sensors")
    if sensors is None:
        sensors = []
    if not isinstance(sensors, list):
        raise ctx.error(path, f"expected a list of sensors, got {sensors!r}")
    lidars = []
    for j, sensor in enumerate(sensors):
        at = f"{path}[{j}]"
        kind = _sensor_kind(sensor)
        if kind == "contact2d":
            ctx.ignored.add(f"{at} (contact2d)")
        elif kind == "lidar2d":
            lidars.append(_lidar(sensor, at, ctx))
        else:
            raise ctx.error(at, f"{sensor!r} cannot be honoured: only lidar2d sensors are supported (contact2d is ignored)")
    if len(lidars) > 1:
        raise ctx.error(path, f"this env's robots carry exactly one lidar2d, got {len(lidars)}")
    if not lidars:
        ctx.no_lidar.add(path)
        return None
    return lidars[0]


def _robot(obj: _Object, k: int, ctx: _Reader) -> tuple[dict, dict[str, tuple[Any, str]]]:
    """One learning robot: its fixed-layout entry, and what all robots must share (value, path)."""
    _diff_drive(obj, ctx)
    radius = _radius(obj, ctx)  # may draw a random shape: before anything else that draws, as in ir-sim
    _robot_flags(obj, ctx)
    _ignore(obj, ROBOT_IGNORED, ctx)
    name = obj.get("name")
    if name is not None and name != f"robot_{k}":
        ctx.ignored.add(obj.path_of("name"))  # agents are robot_0, robot_1, ... here
    threshold = _num(obj.get("goal_threshold", 0.1), ctx.at(obj.path_of("goal_threshold")))
    if threshold <= 0:
        raise ctx.error(obj.path_of("goal_threshold"), f"must be > 0, got {threshold}")
    ox, oy = ctx.offset
    x, y, theta = _pose(obj, ctx)
    gx, gy = _goal(obj, ctx)
    shared = {"shape": (radius, obj.path_of("shape")), "vel_min/vel_max": (_limits(obj, ctx), obj.path_of("vel_max")),
              "sensors": (_robot_lidar(obj, ctx), obj.path_of("sensors")),
              "goal_threshold": (threshold, obj.path_of("goal_threshold"))}
    return {"start": [x - ox, y - oy, theta], "goal": [gx - ox, gy - oy]}, shared


def _check_shared(shared: list[dict[str, tuple[Any, str]]], ctx: _Reader) -> None:
    """All robots share footprint, velocity limits, LiDAR and goal threshold (parameter sharing)."""
    for k, robot in enumerate(shared[1:], 1):
        for key, (value, path) in robot.items():
            first = shared[0][key][0]
            if key == "sensors" and (value is None) != (first is None):
                which, other = (k, 0) if value is None else (0, k)
                raise ctx.error(path, f"robot {which} has no lidar2d (it would get this env's LiDAR), robot {other} "
                                      "has one: give every robot the same lidar2d, or none (then all get this env's "
                                      "LiDAR, or the lidar= override)")
            if value != first:
                raise ctx.error(path, f"robot {k} has {key} {value}, robot 0 has {first}: all robots must share one "
                                      "footprint, velocity limits, LiDAR and goal threshold (the policies share parameters)")


def _static(obj: _Object, ctx: _Reader) -> None:
    """Refuse an obstacle that would move in ir-sim: this env's obstacles are static."""
    kin, path = obj.get("kinematics"), obj.path_of("kinematics")
    name = (kin.get("name") or "diff") if isinstance(kin, dict) else ""
    if kin is not None and (not isinstance(name, str) or name.lower() not in KINEMATICS):
        raise ctx.error(path, f"expected a mapping with name in {list(KINEMATICS)}, got {kin!r}")
    mass = obj.get("mass")
    passive_static = kin is None and (mass is None or mass == float("inf"))
    if _flag(obj.get("static"), ctx.at(obj.path_of("static"))) or passive_static or name.lower() == "static":
        return
    if kin is None:  # a pushable body: it moves when pushed (contact mode, refused) or coasts
        velocity = obj.get("velocity")
        if velocity is not None and any(_nums(velocity, ctx.at(obj.path_of("velocity")))):
            raise ctx.error(obj.path_of("velocity"), "a pushable body with an initial velocity slides: moving obstacles "
                                                     "cannot be honoured (this env's obstacles are static)")
        return
    for key in ("behavior", "group_behavior"):
        if obj.get(key):
            raise ctx.error(obj.path_of(key), f"a moving obstacle ({obj.get(key)!r}) cannot be honoured: this env's "
                                              "obstacles are static; remove the behavior or set static: true")


def _obstacle(obj: _Object, ctx: _Reader) -> list[dict]:
    """One obstacle as fixed-layout obstacles (several for a compound, none when unobstructed)."""
    name = obj.get("name") or f"obstacle_{ctx.next_id}"  # ir-sim's default name
    ctx.next_id += 1
    parts = _shape(obj.get("shape"), obj.path_of("shape"), ctx)
    _static(obj, ctx)
    kin = obj.get("kinematics")
    honoured = ("kinematics",) if isinstance(kin, dict) and str(kin.get("name")).lower() == "static" else ()
    _ignore(obj, tuple(k for k in OBSTACLE_IGNORED if k not in honoured), ctx)
    if "goal" in obj.given:
        ctx.ignored.add(obj.path_of("goal"))
    x, y, theta = _pose(obj, ctx)
    if _flag(obj.get("unobstructed"), ctx.at(obj.path_of("unobstructed"))):
        ctx.dropped.add(f"{obj.path} ({name})")
        return []
    return [_fixed_obstacle(part.moved(x, y, theta), str(name), ctx.offset) for part in parts]


def _fixed_obstacle(part: _Local, name: str, offset: tuple[float, float]) -> dict:
    """A placed primitive as a :class:`envs.scenario.FixedObstacle` mapping, moved by ``-offset``."""
    points = part.points - np.asarray(offset)
    if part.kind == "circle":
        return {"shape": "circle", "name": name, "center": points[0].tolist(), "radius": part.radius}
    return {"shape": part.kind, "name": name, "vertices": points.tolist()}


# --- the world ----------------------------------------------------------------------------------
def _world(world: Any, ctx: _Reader) -> dict:
    """The ``world`` block: size, step and offset (stored in ``ctx`` for the distributions)."""
    world = {} if world is None else world
    if not isinstance(world, dict):
        raise ctx.error("world", f"expected a mapping, got {world!r}")
    check_keys(world, WORLD_KEYS + WORLD_IGNORED, ctx.at("world"))
    ctx.ignored.update(f"world.{key}" for key in WORLD_IGNORED if key in world)
    if world.get("obstacle_map") is not None:
        raise ctx.error("world.obstacle_map", "an obstacle map (image, grid or generator) is not supported: draw the "
                                              "walls as linestrings or polygons")
    mode = world.get("collision_mode", "stop")
    if mode not in COLLISION_MODES:
        why = " (rigid-body pushing and traction-limited drives)" if mode == "contact" else ""
        raise ctx.error("world.collision_mode", f"{mode!r}{why} cannot be honoured: robots move freely until their first "
                                                f"collision, which ends the episode; use one of {list(COLLISION_MODES)}")
    if not COLLISION_MODES[mode]:
        ctx.ignored.add("world.collision_mode")
    out = {key: _num(world.get(name, default), ctx.at(f"world.{name}"))
           for key, name, default in (("width", "width", 10.0), ("height", "height", 10.0), ("dt", "step_time", 0.1))}
    for key, value in out.items():
        if value <= 0:
            raise ctx.error(f"world.{'step_time' if key == 'dt' else key}", f"must be > 0, got {value}")
    offset = _nums(world.get("offset", [0.0, 0.0]), ctx.at("world.offset"), 2)
    ctx.width, ctx.height, ctx.offset = out["width"], out["height"], (offset[0], offset[1])
    return out


def _seed(custom: Any, seed: int | None, where: str) -> int:
    """The seed of the random draws: the argument, else ``custom.seed``, else :data:`DEFAULT_SEED`.

    :param custom: the file's ``custom`` block (ir-sim hands it to the user's code untouched)
    :param seed: the caller's seed, or None
    :param where: file name for messages
    """
    if seed is not None:
        return seed
    if isinstance(custom, dict) and "seed" in custom:
        return _count(custom["seed"], f"{where}: custom.seed", low=0)
    return DEFAULT_SEED


def _compress(paths: set[str]) -> list[str]:
    """Key paths with every index written ``[*]``, once each, sorted."""
    return sorted({re.sub(r"\[\d+\]", "[*]", p) for p in paths})


def _warn(ctx: _Reader) -> None:
    """One warning for the whole file: the keys without effect and the obstacles left out."""
    parts = []
    if ctx.ignored:
        parts.append("accepted without effect in this env (drawing, ir-sim's own controllers and physics, values a "
                     f"distribution draws; see docs/irsim.md): {', '.join(_compress(ctx.ignored))}")
    if ctx.dropped:
        parts.append("left out, as nothing collides with or sees unobstructed obstacles (only their drawing is lost): "
                     f"{', '.join(_compress(ctx.dropped))}")
    if ctx.no_lidar:
        parts.append(f"robots without a lidar2d get this env's LiDAR ({_describe(LidarSpec())}, or the lidar= "
                     f"override; a learning robot observes with a LiDAR): {', '.join(_compress(ctx.no_lidar))}")
    if parts:
        warnings.warn(f"{ctx.where}: " + "; ".join(parts), UserWarning, stacklevel=3)


def _describe(lidar: LidarSpec) -> str:
    """``36 beams over 180 degrees, 0-3.5 m``: a LiDAR in a few words, for messages."""
    return f"{lidar.n_beams} beams over {np.degrees(lidar.fov):g} degrees, {lidar.r_min:g}-{lidar.r_max:g} m"


def _unwrap(data: dict) -> dict:
    """The ir-sim blocks, which a file shared with another simulator nests under ``irsim``."""
    return data["irsim"] if isinstance(data.get("irsim"), dict) else data


def is_irsim_world(data: dict) -> bool:
    """Whether a YAML mapping is an ir-sim world: it has ``world``, an ``irsim`` block, or a
    ``robot`` that is a list of objects or one object (not this env's ``robot`` spec).

    :param data: the parsed YAML
    """
    robot = data.get("robot")
    objects = isinstance(robot, list) or (isinstance(robot, dict) and bool(set(robot) & {*GROUP_KEYS, *OBJECT_KEYS}))
    return "world" in data or isinstance(data.get("irsim"), dict) or objects


def irsim_to_scenario(data: dict, where: str = "world.yaml", seed: int | None = None) -> dict:
    """Translate an ir-sim world mapping into this package's scenario mapping.

    Pure: ir-sim is not needed. Warns once (``UserWarning``) about the keys accepted without
    effect and the unobstructed obstacles left out; raises ``ValueError`` naming the file and
    the key for what cannot be honoured.

    :param data: the parsed YAML
    :param where: file name for messages
    :param seed: seed of the random draws (``distribution: random``, ``random_shape``); None:
        the file's ``custom.seed``, else :data:`DEFAULT_SEED`
    :return: a mapping for :class:`envs.scenario.ScenarioConfig` with ``layout: fixed``
    """
    data = _unwrap(data)
    check_keys(data, TOP_KEYS, where)
    ctx = _Reader(where, np.random.default_rng(_seed(data.get("custom"), seed, where)))
    if "gui" in data:
        ctx.ignored.add("gui")
    world = _world(data.get("world"), ctx)
    robots, shared = [], []
    for path, entry in _entries(data.get("robot"), "robot", ctx):
        for obj in _expand(entry, path, ctx):  # expanded and read group by group: ir-sim's order of draws
            robot, common = _robot(obj, len(robots), ctx)
            robots.append(robot)
            shared.append(common)
    if not robots:
        raise ctx.error("robot", "at least one robot is needed")
    _check_shared(shared, ctx)
    ctx.next_id = len(robots)
    obstacles = [ob for path, entry in _entries(data.get("obstacle"), "obstacle", ctx)
                 for obj in _expand(entry, path, ctx) for ob in _obstacle(obj, ctx)]
    _warn(ctx)
    first = shared[0]
    lidar = {} if first["sensors"][0] is None else {"lidar": first["sensors"][0]}  # None: the scenario's own LiDAR
    return {"name": "irsim", "layout": "fixed", "n_agents": len(robots), "n_max": max(8, len(robots)), **world,
            "boundary_walls": False, "robot": {"radius": first["shape"][0], **first["vel_min/vel_max"][0]},
            **lidar, "arrival_distance": first["goal_threshold"][0],
            "fixed": {"robots": robots, "obstacles": obstacles}}


# --- a world for ir-sim itself ------------------------------------------------------------------
def irsim_lidar(lidar: LidarSpec) -> dict:
    """A :class:`envs.spec.LidarSpec` as ir-sim's ``lidar2d`` sensor entry (the inverse of the translation).

    :param lidar: the LiDAR
    :return: the sensor mapping (``noise`` on when either standard deviation is positive)
    """
    return {"name": "lidar2d", "number": int(lidar.n_beams), "range_min": float(lidar.r_min),
            "range_max": float(lidar.r_max), "angle_range": float(lidar.fov), "offset": [float(v) for v in lidar.offset],
            "noise": bool(lidar.noisy), "std": float(lidar.range_std), "angle_std": float(lidar.angle_std)}


def _with_lidar2d(sensors: Any, sensor: dict) -> Any:
    """One robot's (or a group's shared) ``sensors`` with ``sensor`` added when it holds no lidar2d."""
    if sensors is None or sensors == []:
        return [copy.deepcopy(sensor)]
    if isinstance(sensors, list) and all(isinstance(s, dict) for s in sensors):
        return sensors if any(_sensor_kind(s) == "lidar2d" for s in sensors) else [*sensors, copy.deepcopy(sensor)]
    return sensors  # not a list of sensors: left to the translation's message


def lacks_lidar(data: dict) -> bool:
    """Whether a robot group of an ir-sim world gives its robots no ``lidar2d`` (see :func:`irsim_with_lidar`).

    :param data: the parsed YAML of an ir-sim world
    """
    return irsim_with_lidar(data, {"name": "lidar2d"}) != data  # a copy that differs: some robot got the sensor


def irsim_with_lidar(data: dict, lidar: LidarSpec | dict) -> dict:
    """The world with every robot that has no ``lidar2d`` given ``lidar``, for ir-sim to run it.

    The translation (:func:`irsim_to_scenario`) gives such robots this env's LiDAR; ir-sim
    itself needs the sensor in the file. A group's shared ``sensors`` list, or each entry of a
    per-robot list, gets the sensor appended when it holds no ``lidar2d``; everything else is
    left as it is (a copy: ``data`` is not changed).

    :param data: the parsed YAML of an ir-sim world (an ``irsim:`` block too)
    :param lidar: the LiDAR to give (the scenario's: ``load_scenario(path).lidar``), or a sensor mapping
    :return: the world, ready for ``yaml.safe_dump``
    """
    sensor = irsim_lidar(lidar) if isinstance(lidar, LidarSpec) else dict(lidar)
    out = copy.deepcopy(data)
    world = _unwrap(out)
    robots = world.get("robot")
    entries = [robots] if isinstance(robots, dict) else robots if isinstance(robots, list) else []
    for entry in entries:
        if not isinstance(entry, dict):
            continue
        sensors = entry.get("sensors")
        per_robot = isinstance(sensors, list) and bool(sensors) and not all(isinstance(s, dict) for s in sensors)
        if per_robot:
            entry["sensors"] = [_with_lidar2d(s, sensor) for s in sensors]
        else:
            entry["sensors"] = _with_lidar2d(sensors, sensor)
    return out


__all__ = ["DEFAULT_SEED", "irsim_lidar", "irsim_to_scenario", "irsim_with_lidar", "is_irsim_world", "lacks_lidar"]
