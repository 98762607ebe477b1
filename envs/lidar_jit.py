"""The LiDAR cast as one compiled loop (numba): the engine's ray caster whenever numba imports.

:func:`cast_rays_jit` returns bit for bit what :func:`envs.geometry.cast_rays`, its numpy
reference, returns (a property test checks it): every (ray, shape) test it makes is the same
float32 arithmetic in the same order (numba without fast-math: no reassociation, no fused
multiply-add), and the tests it skips are misses there: the shapes farther than ``r_max`` (plus
1 mm) from the robot, and the circles a ray ignores. numpy spends its time on temporaries and
calls, the loop on arithmetic, which makes the loop the faster by an order of magnitude
(``results/speed.md``).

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


def _cast(origins, dx, dy, segments, circles, r_max, mask):  # pragma: no cover - runs compiled
    """The loop behind :func:`cast_rays_jit`: one robot at a time, every shape within reach
    against every beam, in :func:`envs.geometry.cast_rays`' float32 arithmetic."""
    n_w, n_r, n_b = dx.shape
    n_s, n_c = segments.shape[1], circles.shape[1]
    out = np.empty((n_w, n_r, n_b), dtype=np.float32)
    reach = float(r_max) + 1e-3  # metres: a shape farther away never returns a range below r_max
    one_mask = mask.shape[0] == 1
    for w in range(n_w):
        mw = 0 if one_mask else w
        for r in range(n_r):
            ox, oy = origins[w, r, 0], origins[w, r, 1]
            best = out[w, r]
            for b in range(n_b):
                best[b] = r_max
            for s in range(n_s):
                ax, ay = segments[w, s, 0, 0], segments[w, s, 0, 1]
                ex, ey = segments[w, s, 1, 0] - ax, segments[w, s, 1, 1] - ay
                wx, wy = ax - ox, ay - oy
                ee = float(ex) * float(ex) + float(ey) * float(ey)  # the distance test runs in float64
                u = min(max(-(float(wx) * float(ex) + float(wy) * float(ey)) / max(ee, 1e-12), 0.0), 1.0)
                qx, qy = float(wx) + u * float(ex), float(wy) + u * float(ey)
                if qx * qx + qy * qy > reach * reach:
                    continue
                for b in range(n_b):  # ray p + t d meets a + s e: t = (w x e) / (d x e), s = (w x d) / (d x e)
                    ddx, ddy = dx[w, r, b], dy[w, r, b]
                    inv = _ONE / (ddx * ey - ddy * ex)
                    t = (wx * ey - wy * ex) * inv
                    sp = (wx * ddy - wy * ddx) * inv
                    if t >= _ZERO and abs(sp - _HALF) <= _HALF and t < best[b]:
                        best[b] = t
            for c in range(n_c):
                if not mask[mw, r, c]:
                    continue  # an ignored circle (the robot's own footprint) is never hit
                rx, ry = circles[w, c, 0] - ox, circles[w, c, 1] - oy
                r2 = circles[w, c, 2] * circles[w, c, 2]  # numpy's ** 2 is this product
                if math.sqrt(float(rx) * float(rx) + float(ry) * float(ry)) - math.sqrt(float(r2)) > reach:
                    continue
                base = r2 - rx * rx - ry * ry
                for b in range(n_b):  # t = d.(c - p) - sqrt(r^2 - |c - p|^2 + (d.(c - p))^2)
                    proj = dx[w, r, b] * rx + dy[w, r, b] * ry
                    disc = base + proj * proj
                    root = np.sqrt(max(disc, _ZERO))
                    t = max(proj - root, _ZERO)
                    if not (disc < _ZERO or proj + root < _ZERO) and t < best[b]:
                        best[b] = t
            for b in range(n_b):
                best[b] += _ZERO  # -0.0 (a ray from a segment's end) reads +0.0, as cast_rays
    return out


if AVAILABLE:
    _cast = numba.njit(cache=True, error_model="numpy")(_cast)  # x / 0 -> inf, as numpy


def cast_rays_jit(origins: np.ndarray, angles: np.ndarray, segments: np.ndarray, circles: np.ndarray, r_max: float,
                  circle_mask: np.ndarray | None = None) -> np.ndarray:
    """:func:`envs.geometry.cast_rays` for float32 worlds-first arrays, as one compiled loop: the same bits.

    :param origins: ``[W, R, 2]`` ray origins
    :param angles: ``[W, R, B]`` absolute beam directions in radians
    :param segments: ``[W, S, 2, 2]`` segments (endpoints a, b)
    :param circles: ``[W, C, 3]`` circles (x, y, radius)
    :param r_max: maximum range
    :param circle_mask: optional ``[R, C]`` or ``[W, R, C]`` boolean, False for circles a ray ignores
    :return: ``[W, R, B]`` float32 ranges in [0, r_max]
    """
    if not AVAILABLE:
        raise RuntimeError("cast_rays_jit needs numba (pip install numba); envs.geometry.cast_rays gives the same ranges")
    angles = np.asarray(angles, dtype=np.float32)
    r = angles.shape[1]
    if circle_mask is None:
        mask = np.ones((1, r, circles.shape[1]), dtype=np.bool_)
    else:
        mask = np.asarray(circle_mask, dtype=np.bool_)
        mask = mask[None] if mask.ndim == 2 else mask
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    return _cast(f32(origins), np.cos(angles), np.sin(angles), f32(segments), f32(circles), np.float32(r_max),
                 np.ascontiguousarray(mask))


__all__ = ["AVAILABLE", "cast_rays_jit"]
