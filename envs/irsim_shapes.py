"""The shapes of an ir-sim world file in their object's frame: circles, rectangles, polygons,
linestrings and compounds, with ir-sim's defaults and its random polygons (the same draws in the
same order); :mod:`envs.irsim` places them by the object's ``state``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.geometry import transform_points
from envs.irsim_values import _flag, _num, _nums, _points, _Reader
from gbsrl_sb3.dataclass_io import check_keys

RANDOM_POLYGON_KEYS = ("random_shape", "is_convex", "center_range", "avg_radius_range", "irregularity_range",
                       "spikeyness_range", "num_vertices_range")
SHAPE_KEYS = {
    "circle": ("name", "radius", "center", "random_shape", "radius_range", "wheelbase"),
    "rectangle": ("name", "length", "width", "wheelbase"),
    "polygon": ("name", "vertices", *RANDOM_POLYGON_KEYS),
    "linestring": ("name", "vertices", *RANDOM_POLYGON_KEYS),
}
COMPOUND_PARTS = ("circle", "polygon", "rectangle")


@dataclass(frozen=True)
class _Local:
    """One primitive shape in its object's frame."""

    kind: str
    """``circle``, ``polygon`` or ``linestring``."""
    points: np.ndarray
    """``[1, 2]`` centre of a circle, ``[K, 2]`` vertices otherwise."""
    radius: float = 0.0

    def moved(self, x: float, y: float, theta: float) -> _Local:
        """The shape carried by a frame at pose (x, y, theta)."""
        return _Local(self.kind, transform_points(self.points, x, y, theta), self.radius)


def _random_polygon(shape: dict, path: str, ctx: _Reader, convex: bool) -> np.ndarray:
    """ir-sim's ``random_generate_polygon`` (one polygon), the same draws in the same order."""
    def ranges(key: str, default: list[float], n: int = 2) -> list[float]:
        return _nums(shape.get(key, default), ctx.at(f"{path}.{key}"), n)

    center_range = ranges("center_range", [0, 0, 0, 0], 4)
    radius_range, irregularity_range = ranges("avg_radius_range", [0.1, 1]), ranges("irregularity_range", [0, 1])
    spikeyness_range = [0.0, 0.0] if convex else ranges("spikeyness_range", [0, 1])
    counts = shape.get("num_vertices_range", [4, 10])
    if not (isinstance(counts, list) and len(counts) == 2 and all(isinstance(c, int) and c >= 3 for c in counts)):
        raise ctx.error(f"{path}.num_vertices_range", f"expected two integers >= 3, got {counts!r}")
    rng = ctx.rng
    center = rng.uniform(low=center_range[0:2], high=center_range[2:], size=(1, 2))[0]
    avg_radius = rng.uniform(low=radius_range[0], high=radius_range[1], size=(1,))[0]
    irregularity = rng.uniform(low=irregularity_range[0], high=irregularity_range[1], size=(1,))[0]
    spikeyness = rng.uniform(low=spikeyness_range[0], high=spikeyness_range[1], size=(1,))[0]
    n = int(rng.integers(low=counts[0], high=counts[1], size=(1,))[0])
    if not (0 <= irregularity <= 1 and 0 <= spikeyness <= 1):
        raise ctx.error(path, "irregularity_range and spikeyness_range must lie within [0, 1]")
    return _star_polygon(center, avg_radius, irregularity * (2 * math.pi / n), spikeyness * avg_radius, n, rng)


def _star_polygon(center: np.ndarray, avg_radius: float, irregularity: float, spikeyness: float, n: int,
                  rng: np.random.Generator) -> np.ndarray:
    """ir-sim's ``generate_polygon``: ``n`` vertices around ``center`` at random angle steps and radii."""
    lower, upper = 2 * math.pi / n - irregularity, 2 * math.pi / n + irregularity
    steps = [rng.uniform(lower, upper) for _ in range(n)]
    total = sum(steps) / (2 * math.pi)
    steps = [s / total for s in steps]
    angle, points = rng.uniform(0, 2 * math.pi), []
    for i in range(n):
        radius = min(2 * avg_radius, max(rng.normal(avg_radius, spikeyness), 0))
        points.append((center[0] + radius * math.cos(angle), center[1] + radius * math.sin(angle)))
        angle += steps[i]
    return np.array(points, dtype=np.float64)


def _circle(shape: dict, path: str, ctx: _Reader) -> _Local:
    """A circle: ``radius`` (0.2), ``center`` in the body frame, or a radius drawn from ``radius_range``."""
    radius = _num(shape.get("radius", 0.2), ctx.at(f"{path}.radius"))
    center = _nums(shape.get("center", [0.0, 0.0]), ctx.at(f"{path}.center"), 2)
    if _flag(shape.get("random_shape"), ctx.at(f"{path}.random_shape")):
        low, high = _nums(shape.get("radius_range", [0.1, 1.0]), ctx.at(f"{path}.radius_range"), 2)
        radius = float(ctx.rng.uniform(low, high))
    if shape.get("wheelbase") is not None:
        center[0] += _num(shape["wheelbase"], ctx.at(f"{path}.wheelbase")) / 2
    if radius <= 0:
        raise ctx.error(f"{path}.radius", f"a circle needs radius > 0, got {radius}")
    return _Local("circle", np.array([center]), radius)


def _rectangle(shape: dict, path: str, ctx: _Reader) -> _Local:
    """A rectangle: ``length`` along the body x axis, ``width`` along y (1 x 1), centred unless a
    ``wheelbase`` moves it forward as ir-sim's car bodies."""
    length = _num(shape.get("length", 1.0), ctx.at(f"{path}.length"))
    width = _num(shape.get("width", 1.0), ctx.at(f"{path}.width"))
    if length <= 0 or width <= 0:
        raise ctx.error(path, f"a rectangle needs length > 0 and width > 0, got {length}, {width}")
    x0 = -length / 2
    if shape.get("wheelbase") is not None:
        x0 = -(length - _num(shape["wheelbase"], ctx.at(f"{path}.wheelbase"))) / 2
    corners = [(x0, -width / 2), (x0 + length, -width / 2), (x0 + length, width / 2), (x0, width / 2)]
    return _Local("polygon", np.array(corners, dtype=np.float64))


def _simple_polygon(points: np.ndarray, path: str, ctx: _Reader) -> np.ndarray:
    """The vertices of a valid polygon, repeated vertices dropped; an error for one ir-sim would
    replace by its bounding box (fewer than 3 vertices, no area, crossing edges)."""
    keep = np.any(points != np.roll(points, 1, axis=0), axis=1) if len(points) > 1 else np.ones(len(points), bool)
    p = points[keep]
    area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]) if len(p) else 0.0
    if len(p) < 3 or abs(area) < 1e-12:
        raise ctx.error(f"{path}.vertices", f"a polygon needs at least 3 vertices enclosing an area, got {p.tolist()}")
    crossing = _crossing_edges(p)
    if crossing is not None:
        raise ctx.error(f"{path}.vertices", f"edges {crossing[0]} and {crossing[1]} of the polygon cross; ir-sim would "
                                            "replace it by its bounding box: give the vertices in order around it")
    return p


def _crossing_edges(p: np.ndarray) -> tuple[int, int] | None:
    """Two non-adjacent edges of the closed polygon ``p`` that touch or cross (None: a simple polygon)."""
    n = len(p)
    a, b = p, np.roll(p, -1, axis=0)
    i, j = np.triu_indices(n, 2)
    keep = ~((i == 0) & (j == n - 1))
    i, j = i[keep], j[keep]

    def orient(o: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[:, 0] - o[:, 0]) * (r[:, 1] - o[:, 1]) - (q[:, 1] - o[:, 1]) * (r[:, 0] - o[:, 0])

    straddle = (orient(a[i], b[i], a[j]) * orient(a[i], b[i], b[j]) <= 0) & \
        (orient(a[j], b[j], a[i]) * orient(a[j], b[j], b[i]) <= 0)
    lo_i, hi_i, lo_j, hi_j = np.minimum(a[i], b[i]), np.maximum(a[i], b[i]), np.minimum(a[j], b[j]), np.maximum(a[j], b[j])
    overlap = np.all((lo_i <= hi_j) & (lo_j <= hi_i), axis=1)
    bad = np.flatnonzero(straddle & overlap)
    return (int(i[bad[0]]), int(j[bad[0]])) if len(bad) else None


def _polygon(shape: dict, path: str, ctx: _Reader) -> _Local:
    """A polygon: ``vertices`` in the body frame, ir-sim's 2 x 2 square without them, or a random one."""
    if _flag(shape.get("random_shape"), ctx.at(f"{path}.random_shape")):
        convex = _flag(shape.get("is_convex"), ctx.at(f"{path}.is_convex"))
        points = _random_polygon(shape, path, ctx, convex and "spikeyness_range" not in shape)
    elif shape.get("vertices") is None:
        points = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    else:
        points = _points(shape["vertices"], ctx.at(f"{path}.vertices"))
    return _Local("polygon", _simple_polygon(points, path, ctx))


def _linestring(shape: dict, path: str, ctx: _Reader) -> _Local:
    """An open polyline: ``vertices`` in the body frame (required by ir-sim even for a random one)."""
    if "vertices" not in shape:
        raise ctx.error(path, "missing key 'vertices' (ir-sim requires it)")
    points = _points(shape["vertices"], ctx.at(f"{path}.vertices"))
    if _flag(shape.get("random_shape"), ctx.at(f"{path}.random_shape")):
        convex = shape.get("is_convex", True)
        points = _random_polygon(shape, path, ctx, _flag(convex, ctx.at(f"{path}.is_convex")))
    if len(points) < 2:
        raise ctx.error(f"{path}.vertices", f"a linestring needs at least 2 vertices, got {points.tolist()}")
    return _Local("linestring", points)


PRIMITIVES = {"circle": _circle, "rectangle": _rectangle, "polygon": _polygon, "linestring": _linestring}


def _compound(shape: dict, path: str, ctx: _Reader) -> list[_Local]:
    """A compound: its ``parts`` (circles, rectangles, polygons), each placed by its ``pose``."""
    check_keys(shape, ("name", "parts"), ctx.at(path))
    parts = shape.get("parts")
    if not isinstance(parts, list) or not parts:
        raise ctx.error(f"{path}.parts", f"a compound shape needs a non-empty list of parts, got {parts!r}")
    out = []
    for i, part in enumerate(parts):
        at = f"{path}.parts[{i}]"
        if not isinstance(part, dict) or part.get("name") not in COMPOUND_PARTS:
            raise ctx.error(at, f"expected a mapping with name in {list(COMPOUND_PARTS)}, got {part!r}")
        part = dict(part)
        pose = _nums(part.pop("pose", [0.0, 0.0, 0.0]), ctx.at(f"{at}.pose"), 3)
        out += [local.moved(*pose) for local in _shape(part, at, ctx, compound=False)]
    return out


def _shape(shape: Any, path: str, ctx: _Reader, compound: bool = True) -> list[_Local]:
    """An object's shape in its own frame: one primitive, or a compound's parts.

    :param shape: the ``shape`` mapping (None: ir-sim's default, a circle of radius 1)
    :param path: its key path
    :param ctx: the translation
    :param compound: whether a compound is allowed (not inside a compound)
    """
    if shape is None:
        return [_Local("circle", np.zeros((1, 2)), 1.0)]
    name = shape.get("name", "circle") if isinstance(shape, dict) else None
    kinds = [*PRIMITIVES, "compound"] if compound else list(COMPOUND_PARTS)
    if not isinstance(name, str) or name.lower() not in kinds:
        hint = "; an obstacle map is not supported" if name == "map" else ""
        raise ctx.error(path, f"expected a mapping with name in {kinds}, got {shape!r}{hint}")
    name = name.lower()
    if name == "compound":
        return _compound(shape, path, ctx)
    check_keys(shape, SHAPE_KEYS[name], ctx.at(path))
    return [PRIMITIVES[name](shape, path, ctx)]
