"""Layout families: each draws one episode's starts, goals and obstacles (a :class:`World`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from envs.geometry import point_segment_distance, points_in_polygon, polygon_segments, rectangle_vertices
from envs.scenario import FixedObstacle, RandomLayout, ScenarioConfig, mixture_components, tile_sides

PARKED = 1.0e6
"""Metres: the scale of where absent robots park (:func:`absent_positions`)."""


@dataclass
class World:
    """One episode's static content. Obstacles are reduced to circles and segments."""

    starts: np.ndarray
    """``[N, 3]`` start poses (x, y, theta)."""
    goals: np.ndarray
    """``[N, 2]`` goal positions."""
    circles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """``[C, 3]`` round obstacles (x, y, radius)."""
    polygons: list[np.ndarray] = field(default_factory=list)
    """Closed polygons ``[K, 2]`` (rectangles included), for drawing and inside tests."""
    lines: list[np.ndarray] = field(default_factory=list)
    """Open linestrings ``[K, 2]`` (walls)."""
    circle_names: list[str] = field(default_factory=list)
    """Name of every circle, reported on collision."""
    shape_names: list[str] = field(default_factory=list)
    """Name of every polygon, then every linestring."""
    config: ScenarioConfig | None = None
    """The scenario this episode was drawn from (a mixture's component); None = the env's own."""
    arrival_distance: float | None = None
    """This episode's arrival distance (drawn from ``arrival_distances``); None = the scenario's."""
    origins: np.ndarray | None = None
    """``[N, 2]`` the point each robot's own position is observed about (its tile's centre with
    ``random.tile``); None = the world centre."""
    n_present: int | None = None
    """Robots of this episode (drawn from ``n_agents_choices``); the rows after them are absent
    (:func:`pad_absent`). None: every robot is present."""
    slot_keys: np.ndarray | None = None
    """``[N]`` the rank of every robot in the rows' slot order (``slot_order: shuffled``); None: by index."""

    def __post_init__(self) -> None:
        segs, owner = [], []
        for k, poly in enumerate(self.polygons):
            segs.append(polygon_segments(poly, closed=True))
            owner += [k] * len(poly)
        for k, line in enumerate(self.lines):
            segs.append(polygon_segments(line, closed=False))
            owner += [len(self.polygons) + k] * (len(line) - 1)
        self.segments = np.concatenate(segs) if segs else np.zeros((0, 2, 2))  # [S, 2, 2]
        self.segment_owner = np.asarray(owner, dtype=np.int64)  # [S]

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest obstacle surface, negative inside one.

        :param points: ``[P, 2]``
        :return: ``[P]``
        """
        d = np.full(len(points), np.inf)
        if len(self.circles):
            dc = np.linalg.norm(points[:, None] - self.circles[None, :, :2], axis=-1) - self.circles[:, 2]
            d = np.minimum(d, dc.min(axis=1))
        if len(self.segments):
            d = np.minimum(d, point_segment_distance(points, self.segments).min(axis=1))
        for poly in self.polygons:
            d = np.where(points_in_polygon(points, poly), -np.abs(d), d)
        return d


def _walls(cfg: ScenarioConfig) -> list[np.ndarray]:
    w, h = cfg.width, cfg.height
    return [np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h], [0.0, 0.0]])] if cfg.boundary_walls else []


def _names(cfg: ScenarioConfig, polygons: list) -> list[str]:
    return [f"obstacle_{k}" for k in range(len(polygons))] + (["wall"] if cfg.boundary_walls else [])


def _heading_to(starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    d = goals - starts[:, :2]
    return np.arctan2(d[:, 1], d[:, 0])


def _random(cfg: ScenarioConfig, rng: np.random.Generator) -> World:
    if cfg.random.tile is not None:
        return _random_tiled(cfg, rng)
    p, n = cfg.random, cfg.n_agents
    lo, hi = np.array([0.0, 0.0]), np.array([cfg.width, cfg.height])
    circles, polygons = _place_obstacles(p, p.n_circles, p.n_rectangles, lo, hi, rng)
    world = World(np.zeros((n, 3)), np.zeros((n, 2)), np.array(circles).reshape(-1, 3), polygons, _walls(cfg),
                  [f"circle_{k}" for k in range(len(circles))], _names(cfg, polygons))  # starts and goals below
    starts, goals = _place_robots(p, cfg.robot.radius, n, world, lo, hi, rng)
    world.starts[:, :2], world.starts[:, 2], world.goals[:] = starts, rng.uniform(-np.pi, np.pi, size=n), goals
    return world


def _place_obstacles(p: RandomLayout, n_circles: int, n_rectangles: int, lo: np.ndarray, hi: np.ndarray,
                     rng: np.random.Generator) -> tuple[list[list[float]], list[np.ndarray]]:
    """Round and rectangular obstacles in the box ``[lo, hi]``: bounding disks kept ``passage``
    apart and clear of the box's sides (see :class:`envs.scenario.RandomLayout`).

    :return: ``(circles [x, y, r], rectangles as [4, 2] vertices)``
    """
    disks: list[tuple[np.ndarray, float]] = []
    circles, polygons = [], []
    kinds = ["circle"] * n_circles + ["rectangle"] * n_rectangles
    for kind in kinds:
        for _ in range(p.max_tries):
            if kind == "circle":
                rad = 0.5 * rng.uniform(*p.size)
                bound = rad
            else:
                length, width = rng.uniform(*p.size, size=2)
                bound = 0.5 * np.hypot(length, width)
            centre = rng.uniform(lo + bound + p.passage, hi - bound - p.passage)
            if all(math.dist(centre, c) >= bound + b + p.passage for c, b in disks):
                break
        else:
            raise ValueError(f"random: could not place {len(kinds)} obstacles in {p.max_tries} tries; "
                             "use fewer or smaller obstacles, a smaller passage or a larger world")
        disks.append((centre, bound))
        if kind == "circle":
            circles.append([centre[0], centre[1], rad])
        else:
            polygons.append(rectangle_vertices(centre[0], centre[1], rng.uniform(-np.pi, np.pi), length, width))
    return circles, polygons


def _place_robots(p: RandomLayout, r: float, n: int, world: World, lo: np.ndarray, hi: np.ndarray,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Starts and goals of ``n`` robots of radius ``r`` in the box ``[lo, hi]``: ``clearance`` from
    the box's sides and ``world``'s obstacles, ``2 r + clearance`` from each other, the start-goal
    distance within ``[min_goal_distance, max_goal_distance]``.

    :return: ``(starts [n, 2], goals [n, 2])``
    """
    margin, sep = r + p.clearance, 2 * r + p.clearance
    starts, goals, k, drawn = np.zeros((n, 2)), np.zeros((n, 2)), 0, 0
    while k < n:  # rejection sampling, a batch of candidate (start, goal) pairs at a time
        if drawn >= p.max_tries:
            raise ValueError(f"random: could not place robot {k}'s start and goal in {p.max_tries} tries; "
                             "use fewer robots, a larger world or a smaller random.min_goal_distance")
        cand = rng.uniform(lo + margin, hi - margin, size=(64, 2, 2))  # [K, start / goal, xy]
        drawn += 64
        dist = np.linalg.norm(cand[:, 1] - cand[:, 0], axis=1)
        clear = world.clearance(cand.reshape(-1, 2)).reshape(-1, 2).min(axis=1)
        for s, g in cand[(dist >= p.min_goal_distance) & (dist <= p.max_goal_distance) & (clear >= margin)]:
            if k and (np.linalg.norm(starts[:k] - s, axis=1).min() < sep or np.linalg.norm(goals[:k] - g, axis=1).min() < sep):
                continue
            starts[k], goals[k] = s, g
            k += 1
            if k == n:
                break
    return starts, goals


def _random_tiled(cfg: ScenarioConfig, rng: np.random.Generator) -> World:
    """The random layout drawn tile by tile (``random.tile``): tile t holds circles ``t, t + T, ...``
    and rectangles likewise of the layout's counts, and robots ``t, t + T, ...`` (T tiles, row by
    row from the origin), each tile drawn as :func:`_random` draws a world of its size.

    Tiles are independent and the world stays feasible: every obstacle keeps ``passage`` from its
    tile's sides, so from those of the other tiles too, and every start and goal keeps
    ``clearance + radius`` from its tile's sides, so ``2 (clearance + radius)`` from another tile's.
    """
    p, n = cfg.random, cfg.n_agents
    tw, th, nx, ny = tile_sides(cfg)
    n_tiles = nx * ny
    starts, goals, origins = np.zeros((n, 3)), np.zeros((n, 2)), np.zeros((n, 2))
    circles: list[list[float]] = []
    polygons: list[np.ndarray] = []
    for t in range(n_tiles):
        lo = np.array([(t % nx) * tw, (t // nx) * th])
        hi = lo + np.array([tw, th])
        circ, poly = _place_obstacles(p, len(range(t, p.n_circles, n_tiles)), len(range(t, p.n_rectangles, n_tiles)),
                                      lo, hi, rng)  # the round-robin share of tile t
        robots = np.arange(t, n, n_tiles)
        if len(robots):
            tile = World(np.zeros((0, 3)), np.zeros((0, 2)), np.array(circ).reshape(-1, 3), poly)
            s, g = _place_robots(p, cfg.robot.radius, len(robots), tile, lo, hi, rng)
            starts[robots, :2], starts[robots, 2], goals[robots] = s, rng.uniform(-np.pi, np.pi, size=len(robots)), g
            origins[robots] = lo + 0.5 * (hi - lo)
        circles += circ
        polygons += poly
    return World(starts, goals, np.array(circles).reshape(-1, 3), polygons, _walls(cfg),
                 [f"circle_{k}" for k in range(len(circles))], _names(cfg, polygons), origins=origins)


def _swap(cfg: ScenarioConfig, rng: np.random.Generator) -> World:
    n, p = cfg.n_agents, cfg.swap
    centre = np.array([cfg.width / 2, cfg.height / 2])
    phi = 2 * np.pi * np.arange(n) / n + rng.uniform(-p.jitter, p.jitter)
    ring = np.column_stack([np.cos(phi), np.sin(phi)])
    starts, goals = centre + p.radius * ring, centre - p.radius * ring
    circles = np.array([[centre[0], centre[1], p.pillar]]) if p.pillar > 0 else np.zeros((0, 3))
    return World(np.column_stack([starts, _heading_to(np.column_stack([starts, phi]), goals)]), goals,
                 circles, [], _walls(cfg), ["pillar"] * len(circles), _names(cfg, []))


def _corridor(cfg: ScenarioConfig, rng: np.random.Generator) -> World:
    n, p, r = cfg.n_agents, cfg.corridor, cfg.robot.radius
    xm, ym = cfg.width / 2, cfg.height / 2
    x0, x1 = xm - p.length / 2, xm + p.length / 2
    left = np.arange(n) % 2 == 0
    k = np.arange(n) // 2
    n_rows = int(np.ceil(n / 2))
    ys = ym + (k - (n_rows - 1) / 2) * max(4 * r, min(0.8, (cfg.height - 2 * p.margin) / max(n_rows, 1)))
    ys = ys + rng.uniform(-0.05, 0.05, size=n)
    # drawn after the robots (which an offset leaves where they were), and only with an offset: the same worlds
    yc = ym + rng.uniform(-p.offset, p.offset) if p.offset > 0 else ym
    walls = [np.array([[x0, 0.0], [x1, 0.0], [x1, yc - p.gap / 2], [x0, yc - p.gap / 2]]),
             np.array([[x0, yc + p.gap / 2], [x1, yc + p.gap / 2], [x1, cfg.height], [x0, cfg.height]])]
    sx = np.where(left, p.margin, cfg.width - p.margin)
    gx = np.where(left, cfg.width - p.margin, p.margin)
    starts, goals = np.column_stack([sx, ys]), np.column_stack([gx, ys[::-1] if n > 1 else ys])
    theta = np.where(left, 0.0, np.pi)
    return World(np.column_stack([starts, theta]), goals, np.zeros((0, 3)), walls, _walls(cfg),
                 [], ["corridor_wall_s", "corridor_wall_n"] + (["wall"] if cfg.boundary_walls else []))


def _sudden_stop(cfg: ScenarioConfig, rng: np.random.Generator) -> World:
    n, p = cfg.n_agents, cfg.sudden_stop
    ym = cfg.height / 2 + rng.uniform(-0.1, 0.1)
    # robot 0 leads the column along +x and robot i starts i spacings behind it. Goals are
    # ordered the same way along the line: the leader stops first, right in the trailing
    # robots' straight path (paper Fig. 3), and every follower has to get past it.
    i = np.arange(n)
    head = p.margin + (n - 1) * p.spacing
    starts = np.column_stack([head - i * p.spacing, np.full(n, ym), np.zeros(n)])
    span = cfg.width - p.margin - head
    if span <= 0:
        raise ValueError(f"sudden_stop: a column of {n} robots {p.spacing} m apart leaves no room for goals in a "
                         f"{cfg.width} m wide world; use a larger width or a smaller sudden_stop.spacing / margin")
    goals = np.column_stack([head + span * (i + 1) / n, ym + np.where(i % 2 == 0, 0.0, p.lateral)])
    return World(starts, goals, np.zeros((0, 3)), [], _walls(cfg), [], _names(cfg, []))


def _fixed(cfg: ScenarioConfig, rng: np.random.Generator) -> World:
    robots = cfg.fixed.robots[: cfg.n_agents]
    circles, polygons, lines, cnames, pnames, lnames = [], [], [], [], [], []
    for k, ob in enumerate(cfg.fixed.obstacles):
        name = ob.name or f"obstacle_{k}"
        if ob.shape == "circle":
            circles.append([*ob.center, ob.radius])
            cnames.append(name)
        elif ob.shape == "rectangle":
            polygons.append(rectangle_vertices(*ob.center, ob.theta, ob.length, ob.width))
            pnames.append(name)
        elif ob.shape == "polygon":
            polygons.append(np.asarray(ob.vertices, dtype=np.float64))
            pnames.append(name)
        else:
            lines.append(np.asarray(ob.vertices, dtype=np.float64))
            lnames.append(name)
    lines += _walls(cfg)
    lnames += ["wall"] if cfg.boundary_walls else []
    return World(np.array([rb.start for rb in robots], dtype=np.float64).reshape(-1, 3),
                 np.array([rb.goal for rb in robots], dtype=np.float64).reshape(-1, 2),
                 np.array(circles, dtype=np.float64).reshape(-1, 3), polygons, lines, cnames, pnames + lnames)


def _crossing(cfg: ScenarioConfig, rng: np.random.Generator) -> World:
    n, p, r = cfg.n_agents, cfg.crossing, cfg.robot.radius
    w, h = cfg.width, cfg.height
    east = np.arange(n) % 2 == 0  # even robots cross west -> east, odd ones south -> north
    n_e, n_n = int(east.sum()), int((~east).sum())
    lane = 2 * p.margin  # lanes keep clear of the corners, where the start lines meet
    along_e = np.linspace(lane, h - lane, n_e + 2)[1:-1] + rng.uniform(-p.jitter, p.jitter, n_e)  # y of each flow-E robot
    along_n = np.linspace(lane, w - lane, n_n + 2)[1:-1] + rng.uniform(-p.jitter, p.jitter, n_n)  # x of each flow-N robot
    starts, goals = np.zeros((n, 3)), np.zeros((n, 2))
    starts[east] = np.column_stack([np.full(n_e, p.margin), along_e, np.zeros(n_e)])
    goals[east] = np.column_stack([np.full(n_e, w - p.margin), along_e + rng.uniform(-p.jitter, p.jitter, n_e)])
    starts[~east] = np.column_stack([along_n, np.full(n_n, p.margin), np.full(n_n, np.pi / 2)])
    goals[~east] = np.column_stack([along_n + rng.uniform(-p.jitter, p.jitter, n_n), np.full(n_n, h - p.margin)])
    lo = np.array([p.margin + r + p.clearance] * 2)
    hi = np.array([w, h]) - lo
    circles: list[list[float]] = []
    for k in range(p.n_obstacles):
        for _ in range(p.max_tries):
            rad = 0.5 * rng.uniform(*p.size)
            centre = rng.uniform(lo + rad, hi - rad)
            if all(np.hypot(*(centre - c[:2])) >= rad + c[2] + p.passage for c in circles):
                break
        else:
            raise ValueError(f"crossing: could not place obstacle {k} of {p.n_obstacles} in {p.max_tries} tries; use "
                             "fewer or smaller obstacles, a smaller passage or a larger world")
        circles.append([centre[0], centre[1], rad])
    return World(starts, goals, np.array(circles).reshape(-1, 3), [], _walls(cfg),
                 [f"circle_{k}" for k in range(len(circles))], _names(cfg, []))


GENERATORS = {"random": _random, "swap": _swap, "corridor": _corridor, "sudden_stop": _sudden_stop,
              "crossing": _crossing, "fixed": _fixed}


def make_world(cfg: ScenarioConfig, rng: np.random.Generator) -> World:
    """Draw one episode's world for a scenario (not a mixture: see :class:`WorldSampler`).

    :param cfg: the scenario
    :param rng: the env's random generator (the only source of randomness)
    :return: starts, goals and obstacles
    """
    return GENERATORS[cfg.layout](cfg, rng)


def absent_positions(first: int, n: int) -> np.ndarray:
    """``[n - first, 2]`` where absent robots ``first .. n - 1`` park: far outside every world
    (beyond any LiDAR range and R_c) and far from each other, so that nothing ever meets them."""
    k = np.arange(first, n, dtype=np.float64)
    return np.column_stack([PARKED * (2.0 + k), np.full(len(k), PARKED)])


def pad_absent(world: World, n: int) -> World:
    """Give a world of ``len(world.starts)`` robots ``n`` rows: the extra robots are absent, at
    :func:`absent_positions` with their goals where they stand.

    :param world: a drawn world (modified in place)
    :param n: the rows of the scenario (its ``n_agents``)
    :return: the world
    """
    m = len(world.starts)
    world.n_present = m
    if m < n:
        far = absent_positions(m, n)
        world.starts = np.concatenate([world.starts, np.column_stack([far, np.zeros(n - m)])])
        world.goals = np.concatenate([world.goals, far])
        if world.origins is not None:
            world.origins = np.concatenate([world.origins, far])
    return world


class WorldSampler:
    """Draws every episode's world of a scenario, a mixture included.

    A plain scenario draws exactly what :func:`make_world` draws (the same random numbers). A
    mixture first draws its component (by weight); with ``n_agents_choices``, the episode's robot
    count comes next; then the world; with ``arrival_distances``, one of them; with ``slot_order:
    shuffled``, the slot ranks last. The drawn world carries its component (``World.config``,
    with the drawn count as its ``n_agents``) and arrival distance (``World.arrival_distance``).

    :param cfg: the scenario
    """

    def __init__(self, cfg: ScenarioConfig) -> None:
        self.config = cfg
        self.components = mixture_components(cfg) if cfg.layout == "mixture" else [cfg]
        weights = np.array([item.weight for item in cfg.mixture] or [1.0])
        self._p = weights / weights.sum()
        self._sized: dict[tuple[int, int], ScenarioConfig] = {}  # (component, N) -> that component with N robots

    def draw(self, rng: np.random.Generator) -> World:
        """One episode's world.

        :param rng: the world's random generator
        """
        cfg = self.config
        c = int(rng.choice(len(self.components), p=self._p)) if cfg.layout == "mixture" else 0
        comp = self.components[c]
        if comp.n_agents_choices:
            n = int(comp.n_agents_choices[int(rng.integers(len(comp.n_agents_choices)))])
            if (c, n) not in self._sized:
                self._sized[c, n] = replace(comp, n_agents=n, n_agents_choices=())
            comp = self._sized[c, n]
        world = make_world(comp, rng)
        world.config = comp if comp is not cfg else None
        if cfg.arrival_distances:
            world.arrival_distance = float(cfg.arrival_distances[int(rng.integers(len(cfg.arrival_distances)))])
        if len(world.starts) < cfg.n_agents:
            pad_absent(world, cfg.n_agents)
        if cfg.slot_order == "shuffled":
            world.slot_keys = rng.permutation(cfg.n_agents)
        return world


def check_world(world: World, cfg: ScenarioConfig, where: str) -> None:
    """Reject impossible worlds: a start or goal inside or touching an obstacle, robots
    overlapping at the start, positions outside the world.

    :param world: the world to check
    :param cfg: its scenario
    :param where: file name for messages
    """
    r = cfg.robot.radius

    def name(i: int, key: str) -> str:
        return f"fixed.robots[{i}].{key}" if cfg.layout == "fixed" else f"{cfg.layout} layout: robot {i}'s {key}"

    for key, pts in (("start", world.starts[:, :2]), ("goal", world.goals)):
        clear = world.clearance(pts)
        for i in np.flatnonzero(clear < (r if key == "start" else 0.0)):
            raise ValueError(f"{where}: {name(i, key)}: {pts[i].round(3).tolist()} lies inside or within the robot "
                             f"radius {r} of an obstacle")
        outside = (pts < 0).any(axis=1) | (pts[:, 0] > cfg.width) | (pts[:, 1] > cfg.height)
        for i in np.flatnonzero(outside):
            raise ValueError(f"{where}: {name(i, key)}: {pts[i].round(3).tolist()} lies outside the "
                             f"{cfg.width} x {cfg.height} world")
    d = np.linalg.norm(world.starts[:, None, :2] - world.starts[None, :, :2], axis=-1) + np.eye(len(world.starts)) * 1e9
    for i, j in zip(*np.nonzero(np.triu(d < 2 * r))):
        raise ValueError(f"{where}: {name(i, 'start')} and {name(j, 'start')} overlap (closer than 2 x radius)")


__all__ = ["GENERATORS", "FixedObstacle", "World", "WorldSampler", "absent_positions", "check_world", "make_world",
           "pad_absent"]
