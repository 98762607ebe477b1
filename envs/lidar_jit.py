"""The LiDAR cast as one compiled loop (numba): the engine's ray caster whenever numba imports.

:func:`cast_rays_jit` returns bit for bit what :func:`envs.geometry.cast_rays`, its numpy
reference, returns (a property test checks it): every (ray, shape) test it makes is the same
float32 arithmetic in the same order (numba without fast-math: no reassociation, no fused
multiply-add), and the tests it skips are misses there: the shapes farther than ``r_max`` (plus
1 mm) from the robot, and the circles a ray ignores. numpy spends its time on temporaries and
calls, the loop on arithmetic, which makes the loop the faster by an order of magnitude
(``results/speed.md``).

In a large world (many robots at a fixed density) the loop would still test every robot against
every shape, O(N^2) per step. Given the worlds' sizes, it bins the shapes into a uniform grid of
cells of side ``r_max`` (a cell list, rebuilt at every call: the robots move) and tests each
robot against the shapes of the cells within its reach only: O(N) per step. Those cells hold
every shape that the distance test would keep (and some it skips), each is tested once, and the
minimum over hits does not depend on their order, so the ranges keep their bits.

numba is a dependency; where it does not import (a platform without its wheels),
:data:`AVAILABLE` is False and the engine casts with the numpy reference: the same bits, slower.
The first call compiles the loop (cached on disk for later processes).
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - a platform without numba: the numpy reference stands in
    numba = None

AVAILABLE = numba is not None
"""Whether the compiled cast can run (numba imports)."""

_ZERO, _HALF, _ONE = np.float32(0.0), np.float32(0.5), np.float32(1.0)
MAX_CELLS = 1024
"""Grid cells per side at most (a larger world gets larger cells: still a superset, only slower)."""
GRID_MIN_CELLS = 16
"""Worlds of at least this many grid cells (of side ``r_max``) cast through the grid by default:
4 x 4 cells, from about 14 x 14 m with the default 3.5 m LiDAR; smaller worlds test every shape."""


def _segment_into(best, dx, dy, ox, oy, ax, ay, bx, by, reach):  # pragma: no cover - runs compiled
    """Lower ``best [B]`` to the ranges at which the beams ``(dx, dy) [B]`` from ``(ox, oy)`` meet the
    segment a b, unless it lies farther than ``reach`` (metres): the float32 arithmetic of
    :func:`envs.geometry.cast_rays`."""
    ex, ey = bx - ax, by - ay
    wx, wy = ax - ox, ay - oy
    ee = float(ex) * float(ex) + float(ey) * float(ey)  # the distance test runs in float64
    u = min(max(-(float(wx) * float(ex) + float(wy) * float(ey)) / max(ee, 1e-12), 0.0), 1.0)
    qx, qy = float(wx) + u * float(ex), float(wy) + u * float(ey)
    if qx * qx + qy * qy > reach * reach:
        return
    for b in range(best.shape[0]):  # ray p + t d meets a + s e: t = (w x e) / (d x e), s = (w x d) / (d x e)
        ddx, ddy = dx[b], dy[b]
        inv = _ONE / (ddx * ey - ddy * ex)
        t = (wx * ey - wy * ex) * inv
        sp = (wx * ddy - wy * ddx) * inv
        if t >= _ZERO and abs(sp - _HALF) <= _HALF and t < best[b]:
            best[b] = t


def _circle_into(best, dx, dy, ox, oy, cx, cy, cr, reach):  # pragma: no cover - runs compiled
    """Lower ``best [B]`` to the ranges at which the beams meet the circle (c, r), unless it lies
    farther than ``reach``: the float32 arithmetic of :func:`envs.geometry.cast_rays`."""
    rx, ry = cx - ox, cy - oy
    r2 = cr * cr  # numpy's ** 2 is this product
    if math.sqrt(float(rx) * float(rx) + float(ry) * float(ry)) - math.sqrt(float(r2)) > reach:
        return
    base = r2 - rx * rx - ry * ry
    for b in range(best.shape[0]):  # t = d.(c - p) - sqrt(r^2 - |c - p|^2 + (d.(c - p))^2)
        proj = dx[b] * rx + dy[b] * ry
        disc = base + proj * proj
        root = np.sqrt(max(disc, _ZERO))
        t = max(proj - root, _ZERO)
        if not (disc < _ZERO or proj + root < _ZERO) and t < best[b]:
            best[b] = t


def _start(best, r_max):  # pragma: no cover - runs compiled
    for b in range(best.shape[0]):
        best[b] = r_max


def _finish(best):  # pragma: no cover - runs compiled
    for b in range(best.shape[0]):
        best[b] += _ZERO  # -0.0 (a ray from a segment's end) reads +0.0, as cast_rays


def _sees(mask, mw, r, c, own):  # pragma: no cover - runs compiled
    """Whether robot ``r``'s rays may hit circle ``c``: the mask allows it (an empty mask allows all)
    and it is not the robot's own footprint ``own + r`` (``own < 0``: no such rule)."""
    if mask.shape[0] and not mask[mw, r, c]:
        return False
    return own < 0 or c - own != r


def _cast_all(out, w, origins, dx, dy, segments, circles, r_max, mask, mw, own, reach):  # pragma: no cover - runs compiled
    """World ``w``'s rays against every shape (the distance test skips the far ones)."""
    for r in range(dx.shape[1]):
        ox, oy = origins[w, r, 0], origins[w, r, 1]
        best = out[w, r]
        _start(best, r_max)
        for s in range(segments.shape[1]):
            _segment_into(best, dx[w, r], dy[w, r], ox, oy, segments[w, s, 0, 0], segments[w, s, 0, 1],
                          segments[w, s, 1, 0], segments[w, s, 1, 1], reach)
        for c in range(circles.shape[1]):
            if _sees(mask, mw, r, c, own):  # an ignored circle (the robot's own footprint) is never hit
                _circle_into(best, dx[w, r], dy[w, r], ox, oy, circles[w, c, 0], circles[w, c, 1], circles[w, c, 2], reach)
        _finish(best)


def _cell(x, side, n):  # pragma: no cover - runs compiled
    """The grid column (or row) of coordinate ``x``, clamped to ``0 .. n - 1``."""
    return min(max(math.floor(x / side), 0), n - 1)


def _shape_box(k, segments, circles):  # pragma: no cover - runs compiled
    """Bounding box ``(x0, y0, x1, y1)`` of shape ``k`` of a world: segments first, then circles."""
    n_s = segments.shape[0]
    if k < n_s:
        ax, ay, bx, by = float(segments[k, 0, 0]), float(segments[k, 0, 1]), float(segments[k, 1, 0]), float(segments[k, 1, 1])
        return min(ax, bx), min(ay, by), max(ax, bx), max(ay, by)
    c = k - n_s
    x, y, r = float(circles[c, 0]), float(circles[c, 1]), float(circles[c, 2])
    return x - r, y - r, x + r, y + r


def _bin_shapes(segments, circles, side, nx, ny):  # pragma: no cover - runs compiled
    """Every shape of one world in every grid cell its bounding box touches, as a cell list:
    ``(start [nx ny + 1], items)``, the shapes of cell ``c`` being ``items[start[c]:start[c + 1]]``."""
    n_k = segments.shape[0] + circles.shape[0]
    count = np.zeros(nx * ny + 1, dtype=np.int64)
    for k in range(n_k):
        x0, y0, x1, y1 = _shape_box(k, segments, circles)
        for j in range(_cell(y0, side, ny), _cell(y1, side, ny) + 1):
            for i in range(_cell(x0, side, nx), _cell(x1, side, nx) + 1):
                count[j * nx + i + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    items = np.empty(start[-1], dtype=np.int64)
    for k in range(n_k):
        x0, y0, x1, y1 = _shape_box(k, segments, circles)
        for j in range(_cell(y0, side, ny), _cell(y1, side, ny) + 1):
            for i in range(_cell(x0, side, nx), _cell(x1, side, nx) + 1):
                items[fill[j * nx + i]] = k
                fill[j * nx + i] += 1
    return start, items


def _cast_grid(out, w, origins, dx, dy, segments, circles, r_max, mask, mw, own, reach, side, nx, ny):  # pragma: no cover
    """World ``w``'s rays against the shapes of the grid cells within ``reach`` of each robot: a
    superset of the shapes the distance test keeps, each tested once, so the ranges of :func:`_cast_all`."""
    start, items = _bin_shapes(segments[w], circles[w], side, nx, ny)
    n_s = segments.shape[1]
    seen = np.full(n_s + circles.shape[1], -1, dtype=np.int64)
    q = reach + 1e-3  # metres: the query box, a little wider than any kept shape's distance
    for r in range(dx.shape[1]):
        ox, oy = origins[w, r, 0], origins[w, r, 1]
        best = out[w, r]
        _start(best, r_max)
        for j in range(_cell(float(oy) - q, side, ny), _cell(float(oy) + q, side, ny) + 1):
            for i in range(_cell(float(ox) - q, side, nx), _cell(float(ox) + q, side, nx) + 1):
                for e in range(start[j * nx + i], start[j * nx + i + 1]):
                    k = items[e]
                    if seen[k] == r:
                        continue
                    seen[k] = r
                    if k < n_s:
                        _segment_into(best, dx[w, r], dy[w, r], ox, oy, segments[w, k, 0, 0], segments[w, k, 0, 1],
                                      segments[w, k, 1, 0], segments[w, k, 1, 1], reach)
                    elif _sees(mask, mw, r, k - n_s, own):
                        c = k - n_s
                        _circle_into(best, dx[w, r], dy[w, r], ox, oy, circles[w, c, 0], circles[w, c, 1],
                                     circles[w, c, 2], reach)
        _finish(best)


def _cast(origins, dx, dy, segments, circles, r_max, mask, own, sizes, min_cells):  # pragma: no cover - runs compiled
    """The loop behind :func:`cast_rays_jit`: one world at a time, one robot at a time, every shape
    within reach against every beam, in :func:`envs.geometry.cast_rays`' float32 arithmetic. A
    world of at least ``min_cells`` grid cells of side ``reach`` (``sizes [W, 2]``, metres) finds
    the shapes within reach through a uniform grid (:func:`_cast_grid`), the others test them all."""
    n_w, n_r, n_b = dx.shape
    out = np.empty((n_w, n_r, n_b), dtype=np.float32)
    reach = float(r_max) + 1e-3  # metres: a shape farther away never returns a range below r_max
    one_mask = mask.shape[0] == 1
    for w in range(n_w):
        mw = 0 if one_mask else w
        nx = min(max(math.ceil(sizes[w, 0] / reach), 1), MAX_CELLS)
        ny = min(max(math.ceil(sizes[w, 1] / reach), 1), MAX_CELLS)
        if min_cells > 0 and nx * ny >= min_cells:
            _cast_grid(out, w, origins, dx, dy, segments, circles, r_max, mask, mw, own, reach, reach, nx, ny)
        else:
            _cast_all(out, w, origins, dx, dy, segments, circles, r_max, mask, mw, own, reach)
    return out


if AVAILABLE:
    _jit = numba.njit(cache=True, error_model="numpy")  # x / 0 -> inf, as numpy
    _segment_into, _circle_into, _start, _finish = _jit(_segment_into), _jit(_circle_into), _jit(_start), _jit(_finish)
    _cell, _shape_box, _bin_shapes, _sees = _jit(_cell), _jit(_shape_box), _jit(_bin_shapes), _jit(_sees)
    _cast_all, _cast_grid, _cast = _jit(_cast_all), _jit(_cast_grid), _jit(_cast)


def cast_rays_jit(origins: np.ndarray, angles: np.ndarray, segments: np.ndarray, circles: np.ndarray, r_max: float,
                  circle_mask: np.ndarray | None = None, own: int | None = None, sizes: np.ndarray | None = None,
                  min_cells: int = GRID_MIN_CELLS) -> np.ndarray:
    """:func:`envs.geometry.cast_rays` for float32 worlds-first arrays, as one compiled loop: the same bits.

    With ``sizes``, a world of at least ``min_cells`` cells of side ``r_max`` (+ 1 mm) finds the
    shapes within reach of each robot through a uniform grid over ``[0, width] x [0, height]``
    (shapes outside it fall into its border cells): O(robots x shapes nearby) instead of
    O(robots x shapes), with the same ranges, since the shapes it leaves out are the ones the
    distance test skips.

    :param origins: ``[W, R, 2]`` ray origins
    :param angles: ``[W, R, B]`` absolute beam directions in radians
    :param segments: ``[W, S, 2, 2]`` segments (endpoints a, b)
    :param circles: ``[W, C, 3]`` circles (x, y, radius)
    :param r_max: maximum range
    :param circle_mask: optional ``[R, C]`` or ``[W, R, C]`` boolean, False for circles a ray ignores
    :param own: ray ``r`` ignores circle ``own + r`` (the robots' footprints follow ``own`` other
        circles), the same as a mask False there and nowhere else, without its ``R x C`` entries
    :param sizes: ``[W, 2]`` every world's (width, height) in metres, for the grid; None: no grid
    :param min_cells: the fewest grid cells at which a world uses the grid
    :return: ``[W, R, B]`` float32 ranges in [0, r_max]
    """
    if not AVAILABLE:
        raise RuntimeError("cast_rays_jit needs numba (pip install numba); envs.geometry.cast_rays gives the same ranges")
    angles = np.asarray(angles, dtype=np.float32)
    if circle_mask is None:
        mask = np.ones((0, 0, 0), dtype=np.bool_)  # empty: every circle may be hit
    else:
        mask = np.asarray(circle_mask, dtype=np.bool_)
        mask = mask[None] if mask.ndim == 2 else mask
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    grid = np.zeros((len(origins), 2)) if sizes is None else np.ascontiguousarray(sizes, dtype=np.float64)
    return _cast(f32(origins), np.cos(angles), np.sin(angles), f32(segments), f32(circles), np.float32(r_max),
                 np.ascontiguousarray(mask), -1 if own is None else int(own), grid, 0 if sizes is None else int(min_cells))


__all__ = ["AVAILABLE", "GRID_MIN_CELLS", "cast_rays_jit"]
