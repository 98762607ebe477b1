"""A map-based guide: where the map hides a robot's goal, its row holds a waypoint instead.

The paper's robots know their goal as a relative position and the map only through their LiDAR, so
a robot whose goal lies behind a wall drives at the wall, and in a crowd at a corridor's mouth it can
be pushed along the wall and never find the gap again. With ``guide: map`` (a deployment option of
this package, not the paper's method) the static obstacles of every episode are known:

1. At the episode's start the world is cut into square cells of ``GUIDE_CELL`` metres. A cell is
   *free* when its centre is further than the robot's radius from every obstacle and wall
   (:func:`clearances`: the cells a robot's centre can occupy).
2. For every robot, the cost of the cheapest 8-connected path through free cells from every cell
   to its goal (:func:`path_lengths`): its length, with the cells closer than ``GUIDE_BUFFER`` to the
   free space's edge counted ``WALL_WEIGHT`` times, so that a path keeps to the middle of a gap.
3. At every step (:func:`waypoints`), a robot whose straight way to its goal crosses no blocked cell
   keeps its goal. Any other follows its cheapest path from its cell for up to ``LOOKAHEAD_CELLS``
   cells, and its row's goal becomes the farthest cell of that stretch that it can reach in a
   straight line through free cells (the path's first cell when none is), pushed out along its ray
   to ``MIN_WAYPOINT_DISTANCE`` when nearer.

Only the goal the robot *observes* changes: the reward, the arrival rule, the episode's end and the
screen all keep the real goal. Other robots are not part of the map. The cost is
``O(N x cells x path length)`` at each episode's start, and ``O(LOOKAHEAD_CELLS^2)`` per robot whose goal
is hidden per step: made for worlds of a few metres (``docs/evaluation.md``, "A map-based guide").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from envs.neighbours import grid_cells
from envs.worlds import World

GUIDE_CELL = 0.1
"""Side of a cell of the guide's grid, metres."""
GUIDE_BUFFER = 0.2
"""Metres beyond the robot's radius within which a free cell costs :data:`WALL_WEIGHT` times its length."""
WALL_WEIGHT = 3.0
"""The weight of a free cell near an obstacle (:data:`GUIDE_BUFFER`) in a path's cost; 1 elsewhere."""
LOOKAHEAD_CELLS = 40
"""How many cells of its shortest path a robot looks ahead for a waypoint (4 m at ``GUIDE_CELL``)."""
MIN_WAYPOINT_DISTANCE = 1.5
"""Metres: a waypoint nearer its robot is pushed out to this distance along the same ray, so that it never
looks like a goal about to be reached (the policy slows down within its arrival distances, up to 1.0 m).
Chosen among 1.5, 2.0 and 2.5 m on three seeds of the door and of the corridor with 8 robots
(``results/README.md``, "Deadlocks, seventh pass"); 0 keeps the path's cell."""
_MOVES = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])  # (row, col) steps


@dataclass(frozen=True)
class GuideMap:
    """One episode's map: its free cells and every robot's path costs to its goal."""

    free: np.ndarray
    """``[ny, nx]`` bool: cells whose centre a robot's centre can occupy (row = y, column = x)."""
    cost: np.ndarray
    """``[n, ny, nx]`` cost in metres of the cheapest path through free cells to each robot's goal (inf: none),
    for the episode's ``n`` robots."""
    next_cell: np.ndarray
    """``[n, ny * nx]`` the next cell (flat, ``row * nx + column``) of each robot's cheapest path from every
    cell: its cheapest neighbour where that is cheaper than the cell, else the cell itself (:func:`next_cells`)."""
    cell: float = GUIDE_CELL
    """Side of a cell, metres."""


def clearances(world: World, width: float, height: float, cell: float = GUIDE_CELL) -> np.ndarray:
    """Distance from the centre of every cell of ``[0, width] x [0, height]`` to the nearest obstacle.

    :param world: the episode's static content (its circles, polygons and walls)
    :param width: the world's width, metres
    :param height: the world's height, metres
    :param cell: the side of a cell, metres
    :return: ``[ny, nx]`` metres (negative inside an obstacle), ``ny = ceil(height / cell)``, ``nx = ceil(width / cell)``
    """
    nx, ny = int(np.ceil(width / cell - 1e-9)), int(np.ceil(height / cell - 1e-9))
    xs, ys = (np.arange(nx) + 0.5) * cell, (np.arange(ny) + 0.5) * cell
    centres = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)  # row-major: [ny * nx, 2]
    return world.clearance(centres).reshape(ny, nx)


def path_lengths(free: np.ndarray, targets: np.ndarray, cell: float = GUIDE_CELL,
                 weight: np.ndarray | None = None) -> np.ndarray:
    """Cost of the cheapest 8-connected path through free cells from every cell to each target cell.

    A step between two cells costs its length (``cell``, or ``sqrt(2) cell`` diagonally) times the
    mean of the two cells' weights; a target cell counts as free. The costs are exact: every cell is
    relaxed against its 8 neighbours until nothing changes (at most as many rounds as the longest
    cheapest path has cells).

    :param free: ``[ny, nx]`` bool
    :param targets: ``[K, 2]`` int (row, column) of each target cell
    :param cell: the side of a cell, metres
    :param weight: ``[ny, nx]`` every cell's weight (>= 1); None: 1 everywhere (path lengths)
    :return: ``[K, ny, nx]`` metres; inf where no path reaches the target (blocked cells included)
    """
    ny, nx = free.shape
    k = np.arange(len(targets))
    passable = np.zeros((len(targets), ny + 2, nx + 2), dtype=bool)  # a blocked border around the grid
    passable[:, 1:-1, 1:-1] = free
    passable[k, targets[:, 0] + 1, targets[:, 1] + 1] = True
    w = np.ones((ny + 2, nx + 2))
    if weight is not None:
        w[1:-1, 1:-1] = weight
    cost = np.full(passable.shape, np.inf)
    cost[k, targets[:, 0] + 1, targets[:, 1] + 1] = 0.0
    inner = (slice(None), slice(1, -1), slice(1, -1))
    steps = []
    for dr, dc in _MOVES:
        there = (slice(1 + dr, ny + 1 + dr), slice(1 + dc, nx + 1 + dc))
        steps.append(((slice(None), *there), cell * np.hypot(dr, dc) * 0.5 * (w[1:-1, 1:-1] + w[there])))
    while True:
        best = cost[inner].copy()
        for there, length in steps:
            np.minimum(best, cost[there] + length, out=best)
        best[~passable[inner]] = np.inf
        if np.array_equal(best, cost[inner]):
            return best
        cost[inner] = best


def build_guide(world: World, width: float, height: float, radius: float, cell: float = GUIDE_CELL) -> GuideMap:
    """The guide of one episode: its free cells and the path costs of every robot of the episode
    to its goal (the first ``world.n_present`` rows where the episode has fewer robots than rows:
    an absent robot has no path).

    :param world: the episode (its obstacles and goals)
    :param width: the world's width, metres
    :param height: the world's height, metres
    :param radius: the robot's radius, metres (the clearance of a free cell)
    :param cell: the side of a cell, metres
    """
    clear = clearances(world, width, height, cell)
    free = clear > radius
    weight = np.where(clear < radius + GUIDE_BUFFER, WALL_WEIGHT, 1.0)
    goals = world.goals if world.n_present is None else world.goals[:world.n_present]
    cost = path_lengths(free, _cells(goals, free.shape, cell), cell, weight)
    return GuideMap(free, cost, next_cells(cost), cell)


def next_cells(cost: np.ndarray) -> np.ndarray:
    """The next cell of every cell on its cheapest path: its cheapest 8-neighbour (the first in
    ``_MOVES`` order among equals) where that is cheaper than the cell, else the cell itself. A blocked
    cell (inf) so leads to its cheapest free neighbour.

    :param cost: ``[K, ny, nx]`` path costs (:func:`path_lengths`)
    :return: ``[K, ny * nx]`` int64 flat cells ``row * nx + column``
    """
    k, ny, nx = cost.shape
    padded = np.pad(cost, ((0, 0), (1, 1), (1, 1)), constant_values=np.inf)
    best, step = cost.copy(), np.zeros(cost.shape, dtype=np.int64)
    for dr, dc in _MOVES:
        c = padded[:, 1 + dr:ny + 1 + dr, 1 + dc:nx + 1 + dc]
        better = c < best
        best = np.where(better, c, best)
        step = np.where(better, dr * nx + dc, step)
    return (np.arange(ny * nx) + step.reshape(k, -1)).astype(np.int64)


def _cells(points: np.ndarray, shape: tuple[int, int], cell: float) -> np.ndarray:
    """``[..., 2]`` (row, column) of the cell that holds each point, clipped to the grid (the neighbour grid's rule)."""
    return np.stack([grid_cells(points[..., 1], cell, shape[0]), grid_cells(points[..., 0], cell, shape[1])], axis=-1)


def clear_lines(free: np.ndarray, starts: np.ndarray, ends: np.ndarray, cell: float = GUIDE_CELL) -> np.ndarray:
    """Whether the straight segment from each start to its end crosses free cells only.

    The segment is sampled every half cell, from one cell away from its start (a robot beside a wall
    stands in a blocked cell) to its end; a sample outside the grid is blocked.

    :param free: ``[ny, nx]`` bool
    :param starts: ``[..., 2]`` metres
    :param ends: ``[..., 2]`` metres, broadcast against ``starts``
    :param cell: the side of a cell, metres
    :return: ``[...]`` bool
    """
    starts, ends = np.broadcast_arrays(starts, ends)
    delta = ends - starts
    ny, nx = free.shape
    length = np.hypot(delta[..., 0], delta[..., 1])  # [...]
    inside_grid = length <= np.hypot(nx, ny) * cell  # a longer segment leaves the grid: not clear
    longest = float(np.max(length, where=inside_grid, initial=0.0))
    n = int(np.ceil(max(longest - cell, 0.0) / (0.5 * cell))) + 1
    s = np.minimum(cell + 0.5 * cell * np.arange(n), length[..., None])  # [..., n] distance from the start
    t = np.divide(s, length[..., None], out=np.zeros_like(s), where=length[..., None] > 0)
    col = np.floor((starts[..., 0, None] + t * delta[..., 0, None]) / cell)  # [..., n] the samples' cells
    row = np.floor((starts[..., 1, None] + t * delta[..., 1, None]) / cell)
    # the grid in a ring of blocked cells: a sample outside it reads the ring
    ring = np.zeros((ny + 2, nx + 2), dtype=bool)
    ring[1:-1, 1:-1] = free
    flat = np.clip(row, -1, ny).astype(np.int64) * (nx + 2) + np.clip(col, -1, nx).astype(np.int64) + (nx + 3)
    return ring.ravel()[flat].all(axis=-1) & inside_grid


def waypoints(guide: GuideMap, positions: np.ndarray, goals: np.ndarray,
              min_distance: float = MIN_WAYPOINT_DISTANCE) -> np.ndarray:
    """The point every robot's row holds as its goal: the goal itself when the robot can drive
    straight to it through free cells, else the farthest cell of its cheapest path (within
    :data:`LOOKAHEAD_CELLS`, from the robot's cell; from a blocked cell, from its cheapest neighbour)
    that it can drive to in a straight line (the path's first cell when it can reach none), pushed
    out along its ray to ``min_distance`` when it is nearer.

    A robot outside the grid (an absent one), or with no path to its goal, keeps its goal.

    :param guide: the episode's map (:func:`build_guide`, built for these goals)
    :param positions: ``[N, 2]`` the robots' positions, metres
    :param goals: ``[N, 2]`` their goals, metres
    :param min_distance: metres, :data:`MIN_WAYPOINT_DISTANCE` (0: the path's cell itself)
    :return: ``[N, 2]`` metres
    """
    free, cell = guide.free, guide.cell
    ny, nx = free.shape
    out = np.array(goals, dtype=np.float64)
    robots = np.flatnonzero((positions[:, 0] >= 0) & (positions[:, 0] < nx * cell) & (positions[:, 1] >= 0)
                            & (positions[:, 1] < ny * cell))
    robots = robots[~clear_lines(free, positions[robots], goals[robots], cell)]  # those whose goal is hidden
    if not len(robots):
        return out
    here = _cells(positions[robots], (ny, nx), cell)
    here = here[:, 0] * nx + here[:, 1]  # flat cells
    path = np.empty((len(robots), LOOKAHEAD_CELLS), dtype=np.int64)
    steps, offset = guide.next_cell.ravel(), robots * (ny * nx)  # each robot's row of next_cell, flat
    for step in range(LOOKAHEAD_CELLS):
        here = steps[offset + here]
        path[:, step] = here
    reach = np.isfinite(guide.cost.reshape(len(guide.cost), -1)[robots, path[:, 0]])
    stretch = (np.stack([path % nx, path // nx], axis=-1) + 0.5) * cell  # [M, L, 2] (x, y) of the path's cells
    seen = clear_lines(free, positions[robots, None], stretch, cell)  # [M, L]
    pick = np.where(seen.any(axis=1), LOOKAHEAD_CELLS - 1 - seen[:, ::-1].argmax(axis=1), 0)
    point = stretch[np.arange(len(robots)), pick]  # [M, 2]
    ray = point - positions[robots]
    length = np.hypot(ray[:, 0], ray[:, 1])[:, None]
    far = positions[robots] + ray * (min_distance / np.maximum(length, 1e-9))
    out[robots[reach]] = np.where(length < min_distance, far, point)[reach]
    return out


__all__ = ["GUIDE_BUFFER", "GUIDE_CELL", "LOOKAHEAD_CELLS", "MIN_WAYPOINT_DISTANCE", "WALL_WEIGHT", "GuideMap", "build_guide",
           "clear_lines", "clearances", "next_cells", "path_lengths", "waypoints"]
