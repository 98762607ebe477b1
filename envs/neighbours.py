"""Neighbour search in a uniform grid (a cell list): pairs of nearby things in O(N), not O(N^2).

A world of N robots at a fixed density grows as N: testing every robot against every other
robot and every obstacle costs O(N^2) per step, while each robot only meets the few things
within a fixed distance of it. :class:`CellList` bins boxes (a robot's disc of radius R_c, an
obstacle's bounding box grown by the collision distance) into the cells of a uniform grid they
touch; a point then finds, in its own cell, every box that contains it (and a few more). The
candidates are a superset of the true pairs, and the exact test that follows is the engine's
own arithmetic on them, so the results keep their bits (``tests/test_neighbours.py`` checks
them against the all-pairs computation).

Shapes: W worlds, Q boxes, P points; worlds share one grid, of the largest world's size (a
point or box outside the grid falls into its border cells, which keeps the superset).
"""

from __future__ import annotations

import math

import numpy as np

MAX_CELLS = 1024
"""Grid cells per side at most: a larger world gets larger cells (still a superset, only slower)."""
DENSE_BELOW = 32
"""Worlds of fewer robots find their pairs among all of them (a few numpy calls beat the grid's)."""


def grid_shape(size: np.ndarray, cell: float) -> tuple[float, int, int]:
    """The grid over worlds of ``size``: cell side and cells per side.

    :param size: ``[W, 2]`` or ``[2]`` every world's (width, height) in metres
    :param cell: the smallest cell side wanted (metres, > 0)
    :return: ``(side, nx, ny)``, the side grown where ``MAX_CELLS`` would not cover the world
    """
    if not cell > 0:
        raise ValueError(f"cell: a grid cell needs a side > 0, got {cell}")
    width, height = np.max(np.reshape(size, (-1, 2)), axis=0)
    side = max(float(cell), float(width) / MAX_CELLS, float(height) / MAX_CELLS)
    return side, max(1, math.ceil(width / side)), max(1, math.ceil(height / side))


def grid_cells(x: np.ndarray, side: float, n: int) -> np.ndarray:
    """The grid column (or row) of every coordinate, clamped to ``0 .. n - 1``."""
    return np.clip(np.floor(np.asarray(x, dtype=np.float64) / side), 0, n - 1).astype(np.int64)


def expand_ranges(start: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every ``start[k] + m`` for ``m < count[k]``, with its ``k``: the ranges laid end to end.

    :param start: ``[K]`` int
    :param count: ``[K]`` int >= 0
    :return: ``(owner [sum count], value [sum count])``
    """
    owner = np.repeat(np.arange(len(count)), count)
    offset = np.arange(owner.size) - np.repeat(np.cumsum(count) - count, count)
    return owner, np.repeat(start, count) + offset


class CellList:
    """Boxes binned into the cells of a uniform grid that they touch.

    :param boxes: ``[Q, 4]`` boxes ``(x0, y0, x1, y1)`` in metres
    :param world: ``[Q]`` the world of every box
    :param side: cell side (metres)
    :param nx: cells along x
    :param ny: cells along y
    :param ids: ``[Q]`` int, what :meth:`query` names each box by (default its position ``0 .. Q-1``)
    """

    def __init__(self, boxes: np.ndarray, world: np.ndarray, side: float, nx: int, ny: int,
                 ids: np.ndarray | None = None) -> None:
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        self.ids = np.arange(len(boxes)) if ids is None else np.asarray(ids, dtype=np.int64)
        self.side, self.nx, self.ny = side, nx, ny
        i0, i1 = grid_cells(boxes[:, 0], side, nx), grid_cells(boxes[:, 2], side, nx)
        j0, j1 = grid_cells(boxes[:, 1], side, ny), grid_cells(boxes[:, 3], side, ny)
        wide = i1 - i0 + 1
        box, k = expand_ranges(np.zeros(len(boxes), dtype=np.int64), wide * (j1 - j0 + 1))  # k-th cell of a box
        key = self._key(np.asarray(world, dtype=np.int64)[box], j0[box] + k // wide[box], i0[box] + k % wide[box])
        order = np.argsort(key, kind="stable")
        self._keys, self._boxes = key[order], box[order]

    def _key(self, world: np.ndarray, j: np.ndarray, i: np.ndarray) -> np.ndarray:
        return (world * self.ny + j) * self.nx + i

    def query(self, points: np.ndarray, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (box, point) pairs of the same world where the box touches the point's cell: every
        pair where the box contains the point, and some where it does not.

        :param points: ``[P, 2]`` metres
        :param world: ``[P]`` the world of every point
        :return: ``(box id [M], point [M])``, by point, then box in ascending order
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        key = self._key(np.asarray(world, dtype=np.int64), grid_cells(points[:, 1], self.side, self.ny),
                        grid_cells(points[:, 0], self.side, self.nx))
        lo = np.searchsorted(self._keys, key, side="left")
        hi = np.searchsorted(self._keys, key, side="right")
        point, at = expand_ranges(lo, hi - lo)
        return self.ids[self._boxes[at]], point


def box_of_points(points: np.ndarray, reach: float) -> np.ndarray:
    """``[P, 4]`` the box of every point grown by ``reach`` on each side (a disc's box)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return np.concatenate([p - reach, p + reach], axis=1)


def box_of_segments(segments: np.ndarray, reach: float) -> np.ndarray:
    """``[S, 4]`` the bounding box of every segment ``[S, 2, 2]`` grown by ``reach``."""
    s = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    return np.concatenate([s.min(axis=1) - reach, s.max(axis=1) + reach], axis=1)


def box_of_circles(circles: np.ndarray, reach: float) -> np.ndarray:
    """``[C, 4]`` the bounding box of every circle ``[C, 3]`` (x, y, radius) grown by ``reach``."""
    c = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
    grow = c[:, 2:] + reach
    return np.concatenate([c[:, :2] - grow, c[:, :2] + grow], axis=1)


def near_pairs(pos: np.ndarray, size: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every ordered pair of distinct robots of a world within ``radius`` of each other.

    The distance is the engine's, ``hypot(x_i - x_j, y_i - y_j)`` (:attr:`envs.engine.WorldBatch.dists`),
    with its bits; ``d <= radius`` is then the same test as on the dense matrix. Worlds of fewer than
    :data:`DENSE_BELOW` robots compute that matrix, larger ones the grid's candidates only.

    :param pos: ``[W, N, 2]`` positions
    :param size: ``[W, 2]`` every world's (width, height), for the grid
    :param radius: metres
    :return: ``(world, i, j, d)``, each ``[M]``, by world, then i, then j
    """
    w, n = pos.shape[:2]
    if n < DENSE_BELOW:
        d = np.hypot(pos[..., :, None, 0] - pos[..., None, :, 0], pos[..., :, None, 1] - pos[..., None, :, 1])
        world, i, j = np.nonzero((d <= radius) & ~np.eye(n, dtype=bool))
        return world, i, j, d[world, i, j]
    flat = pos.reshape(-1, 2)
    world = np.repeat(np.arange(w), n)
    side, nx, ny = grid_shape(size, radius)
    reach = radius * (1 + 1e-9) + 1e-9  # a little wider than the exact test: float rounding stays inside
    cells = CellList(box_of_points(flat, reach), world, side, nx, ny)
    j, i = cells.query(flat, world)
    keep = i != j
    i, j = i[keep], j[keep]
    d = np.hypot(flat[i, 0] - flat[j, 0], flat[i, 1] - flat[j, 1])
    close = d <= radius
    i, j, d = i[close], j[close], d[close]
    return i // n, i % n, j % n, d


__all__ = ["DENSE_BELOW", "MAX_CELLS", "CellList", "box_of_circles", "box_of_points", "box_of_segments", "expand_ranges",
           "grid_cells", "grid_shape", "near_pairs"]
