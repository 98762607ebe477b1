"""The physics of W worlds x N robots, advanced together by one set of array operations per step.

:class:`WorldBatch` holds the state of W worlds of one scenario (poses, velocities, arrivals,
LiDAR ranges, distances) as ``[W, N, ...]`` arrays, and implements the task of
:mod:`envs.coop_nav` on all of them at once: the arc kinematics of eq. (1), the LiDAR, the
collision and arrival rules, the reward of eq. (2)-(6), the episode ends and the observation
rows. The PettingZoo env is a one-world batch (:class:`envs.coop_nav.CoopNavEnv`); the vector
env that training uses is a W-world batch with automatic resets
(:class:`envs.vector.CoopNavVectorEnv`). Both run this code, so they agree bit for bit.

Worlds may hold different numbers of obstacles (shape arrays are padded to the largest world
with shapes that are never hit nor touched, see :func:`envs.geometry.cast_rays`). Every
elementwise operation is the same whatever W, and reductions run over robots or shapes of one
world only: a world's trajectory does not depend on the other worlds in the batch.

**Two ways to find what is near.** With the default observation rows (every robot in every
row, an ``N x N`` adjacency) the engine keeps the dense ``[W, N, N]`` robot distances: the
rows need them anyway. With ``max_neighbours: K`` (rows of the ego and its K nearest robots
within R_c, :meth:`WorldBatch.observe`) it never forms an ``N x N`` array: the robot pairs
within ``max(R_c, 2 radius)`` come from a uniform grid (:func:`envs.neighbours.near_pairs`), the
robot-obstacle collision candidates from a grid of the static shapes, and the LiDAR tests each
robot against the shapes of the grid cells within its reach (:func:`envs.lidar_jit.cast_rays_jit`,
in either mode for a large world). A step is then O(N) at a fixed density, and the physics
(poses, ranges, collisions and what was hit, rewards, ends, the smallest separation) is that of
the dense engine bit for bit (``tests/test_neighbours.py``).
"""

from __future__ import annotations

import numpy as np

from envs import lidar_jit
from envs.geometry import (
    cast_rays,
    integrate_unicycle,
    point_segment_distance,
    relative_pose_components,
    relative_pose_pairs,
)
from envs.guide import GuideMap, build_guide, waypoints
from envs.neighbours import CellList, box_of_circles, box_of_segments, grid_shape, near_pairs
from envs.scenario import ScenarioConfig
from envs.worlds import World

FAR = 1.0e6
"""Where padding shapes lie (metres): beyond any LiDAR range and any collision distance."""


def position_scale(cfg: ScenarioConfig) -> float:
    """Metres per unit of the position features: ``position_scale``, else half the larger world side."""
    return cfg.position_scale or 0.5 * max(cfg.width, cfg.height)


class WorldBatch:
    """State and one-step dynamics of ``n_worlds`` worlds of one scenario.

    :param config: the scenario (robot count, specs, reward, ranges)
    :param n_worlds: number of worlds W
    """

    def __init__(self, config: ScenarioConfig, n_worlds: int = 1) -> None:
        if not isinstance(n_worlds, (int, np.integer)) or n_worlds < 1:
            raise ValueError(f"n_worlds: must be an integer >= 1, got {n_worlds!r}")
        cfg, n, w = config, config.n_agents, int(n_worlds)
        self.config, self.n_worlds, self.n_agents = cfg, w, n
        self.robot, self.lidar, self.dt = cfg.robot, cfg.lidar, cfg.dt
        self.max_neighbours = cfg.max_neighbours
        """K of the nearest-neighbour rows, or None: every robot in every row (the dense engine)."""
        self.sparse = cfg.max_neighbours is not None
        self.layout = cfg.obs_layout
        rc = cfg.reward
        self._pos_scale = np.full(w, position_scale(cfg))  # [W] per world: a mixture's worlds differ
        self._centre = np.tile([cfg.width / 2, cfg.height / 2], (w, 1))  # [W, 2]
        self._origin = np.broadcast_to(self._centre[:, None], (w, n, 2)).copy()  # [W, N, 2] own position's origin
        self.arrival = np.full(w, cfg.arrival_distance)
        """``[W]`` arrival distance of every world's episode."""
        self.t_max = np.full(w, cfg.t_max)
        """``[W]`` episode length of every world's episode."""
        self._v_scale = max(abs(cfg.robot.v_min), abs(cfg.robot.v_max))
        self._w_scale = max(abs(cfg.robot.w_min), abs(cfg.robot.w_max))
        self._beams = cfg.lidar.angles.astype(np.float32)  # [B]
        self._near_radius = max(cfg.comm_range, 2 * cfg.robot.radius)  # metres: the robot pairs the sparse engine keeps
        self._tiers = np.array([rc.l0, rc.l1, rc.l2])
        self._tier_penalty = np.array([rc.beta1, rc.beta2, rc.beta3, 0.0])
        self._spin_v, self._spin_w = rc.spin_v * cfg.robot.v_max, rc.spin_w * self._w_scale
        self._stag_v = rc.stagnation_v * cfg.robot.v_max
        self.varying = bool(cfg.n_agents_choices)
        """Whether episodes draw their robot count (``n_agents_choices``): robots may be absent."""
        self.slot_order = cfg.slot_order
        if not self.sparse:  # the dense rows' [N, N] index arrays
            self._order = np.array([[i] + [j for j in range(n) if j != i] for i in range(n)], dtype=np.int64)  # [N, N]
            self._pairs = np.triu_indices(n, 1)  # robot pairs i < j
            self._gather = self._gather_index(self._order)  # [N, layout.size]
        self.worlds: list[World | None] = [None] * w
        """The static content of every world's current episode."""
        self.guides: list[GuideMap | None] = [None] * w
        """Every world's map-based guide for its episode (``guide: map``, :mod:`envs.guide`), or None."""
        self._guided = False  # whether any world has a guide
        self.pose = np.zeros((w, n, 3))
        """``[W, N, 3]`` poses (x, y, theta)."""
        self.vel = np.zeros((w, n, 2))
        """``[W, N, 2]`` last executed (v, w)."""
        self.goals = np.zeros((w, n, 2))
        self.arrived = np.zeros((w, n), dtype=bool)
        self.present = np.ones((w, n), dtype=bool)
        """``[W, N]`` robots of the current episode; the others are absent (``n_agents_choices``)."""
        self.n_present = np.full(w, n)
        """``[W]`` robots of every world's current episode."""
        self._slot_keys = np.tile(np.arange(n), (w, 1))  # [W, N] every robot's rank in the slot order (shuffled)
        self.dist = np.zeros((w, n))
        """``[W, N]`` distance to goal."""
        self.t = np.zeros(w, dtype=np.int64)
        """``[W]`` steps taken in the current episode."""
        self.team_return = np.zeros(w)
        """``[W]`` sum over steps of the mean reward."""
        self.min_separation = np.full(w, np.nan)
        """``[W]`` smallest centre distance between two robots so far (nan with one robot)."""
        self.ranges = np.zeros((w, n, cfg.lidar.n_beams), dtype=np.float32)
        """``[W, N, B]`` LiDAR ranges in metres."""
        self._dists = None if self.sparse else np.zeros((w, n, n))  # [W, N, N], the dense engine only
        self._near = tuple(np.zeros(0, dtype=t) for t in (np.int64, np.int64, np.int64, np.float64))
        """The sparse engine's robot pairs ``(world, i, j, d)`` within ``max(R_c, 2 radius)``, i != j."""
        self._shape_cells: tuple[CellList, CellList] | None = None  # the sparse engine's static shapes
        self.l_min = np.zeros((w, n))
        """``[W, N]`` shortest LiDAR range (metres) after the last step."""
        self.collided_with: list[list[str]] = [[""] * n for _ in range(w)]
        """Per world and robot: what it hit at the last step (robot / obstacle names, ``wall``, or "")."""
        self.noise_rngs: list[np.random.Generator] | None = None
        """One generator per world for LiDAR noise (``lidar.range_std`` / ``angle_std``), set by the
        env that owns the worlds (the world's own episode generator)."""
        self._resize_shapes(1, 1)

    # --- worlds ----------------------------------------------------------------------------
    def _resize_shapes(self, n_seg: int, n_circ: int) -> None:
        """(Re)allocate the padded shape arrays for ``n_seg`` segments and ``n_circ`` obstacle circles."""
        w, n = self.n_worlds, self.n_agents
        self.segments = np.full((w, n_seg, 2, 2), FAR)  # [W, S, 2, 2]
        self.obstacles = np.zeros((w, n_circ, 3))  # [W, C, 3] round obstacles (x, y, r)
        self.obstacles[:, :, :2] = FAR
        self._segments32 = self.segments.astype(np.float32)
        self._circles32 = np.zeros((w, n_circ + n, 3), dtype=np.float32)  # [W, C + N, 3] obstacles, then robots
        self._circles32[:, :n_circ, :2] = FAR
        self._circles32[:, n_circ:, 2] = self.robot.radius
        self._self_mask = None  # [N, C + N] for the numpy cast, made when it first runs (:meth:`_robot_mask`)
        for k, world in enumerate(self.worlds):
            if world is not None:
                self._write_shapes(k, world)

    def _write_shapes(self, k: int, world: World) -> None:
        s, c = len(world.segments), len(world.circles)
        self.segments[k] = FAR
        self.segments[k, :s] = world.segments
        self._segments32[k] = self.segments[k]
        self.obstacles[k] = 0.0
        self.obstacles[k, :, :2] = FAR
        self.obstacles[k, :c] = world.circles
        self._circles32[k, : self.obstacles.shape[1]] = self.obstacles[k]

    def load(self, ks: list[int] | np.ndarray, worlds: list[World]) -> None:
        """Start new episodes in worlds ``ks``: their shapes, starts and goals; sensed, ready to observe.

        :param ks: world indices
        :param worlds: each one's episode content (:func:`envs.worlds.make_world`)
        """
        s, c = self.segments.shape[1], self.obstacles.shape[1]
        s_new, c_new = max(len(w.segments) for w in worlds), max(len(w.circles) for w in worlds)
        for k, world in zip(ks, worlds):
            self.worlds[k] = world
        if s_new > s or c_new > c:
            self._resize_shapes(max(s, s_new), max(c, c_new))  # writes every loaded world
        else:
            for k, world in zip(ks, worlds):
                self._write_shapes(k, world)
        idx = np.asarray(ks, dtype=np.int64)
        self._shape_cells = None  # the shapes changed: the sparse engine bins them again
        for k, world in zip(idx, worlds):  # the episode's own scenario (a mixture's component) and arrival distance
            comp = world.config or self.config
            self.arrival[k] = world.arrival_distance or comp.arrival_distance
            self.t_max[k] = comp.t_max
            self._centre[k] = (comp.width / 2, comp.height / 2)
            self._origin[k] = self._centre[k] if world.origins is None else world.origins
            self._pos_scale[k] = position_scale(comp)
            self.guides[k] = build_guide(world, comp.width, comp.height, comp.robot.radius) if comp.guide == "map" else None
        self._guided = any(g is not None for g in self.guides)
        self.pose[idx] = [w.starts for w in worlds]
        self.vel[idx] = 0.0
        self.goals[idx] = [w.goals for w in worlds]
        self.n_present[idx] = [w.n_present or self.n_agents for w in worlds]
        self.present[idx] = np.arange(self.n_agents) < self.n_present[idx, None]
        self.arrived[idx] = ~self.present[idx]  # an absent robot never moves nor counts as one still travelling
        if self.slot_order == "shuffled":
            self._slot_keys[idx] = [w.slot_keys for w in worlds]
        self.t[idx] = 0
        self.team_return[idx] = 0.0
        for k in idx:
            self.collided_with[k] = [""] * self.n_agents
        self.dist[idx] = np.linalg.norm(self.goals[idx] - self.pose[idx, :, :2], axis=-1)
        self._sense(idx)
        self.l_min[idx] = self.ranges[idx].min(axis=-1)
        self.min_separation[idx] = self._separation(idx) if self.n_agents > 1 else np.nan
        if self.varying:
            self.min_separation[idx[self.n_present[idx] < 2]] = np.nan

    # --- dynamics --------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance every world by one control period.

        :param actions: ``[W, N, 2]`` normalised (v, w), already free of NaN (see
            :meth:`envs.coop_nav.CoopNavEnv.step`); out-of-range values saturate
        :return: ``(reward [W, N], collided [W, N], terminated [W], truncated [W])``. A world
            terminates at its first collision or once all its robots have arrived, and is
            truncated at ``t_max`` steps (timeout)
        """
        rc, n = self.config.reward, self.n_agents
        u = self.robot.saturate(actions)  # [W, N, 2] saturated (v, w)
        was_arrived = self.arrived.copy()
        u[was_arrived] = 0.0  # arrived robots stop and stay
        self.vel = u
        v, w = u[..., 0], u[..., 1]
        self.pose = integrate_unicycle(self.pose, v, w, self.dt)
        self.t += 1
        dist_new = np.hypot(self.goals[..., 0] - self.pose[..., 0], self.goals[..., 1] - self.pose[..., 1])  # [W, N]
        delta = (self.dist - dist_new) * ~was_arrived  # [W, N] distance reduction
        self.dist = dist_new
        everything = slice(None)
        self._sense(everything)
        collided = self._collisions()
        newly = ~was_arrived & (dist_new <= self.arrival[:, None]) & ~collided
        self.arrived |= newly
        if n > 1:
            np.fmin(self.min_separation, self._separation(everything), out=self.min_separation)
            if self.varying:
                self.min_separation[self.n_present < 2] = np.nan

        # reward eq. (2)-(6); a robot that had arrived keeps only the team terms
        own = ~was_arrived
        self.l_min = l_min = self.ranges.min(axis=-1)  # [W, N]
        r_task = rc.beta_A * newly + rc.beta_C * collided
        n_w = self.n_present[:, None]  # [W, 1] the team: the episode's robots (absent ones never move: delta 0)
        best = delta.max(axis=-1, keepdims=True) if not self.varying else \
            np.max(delta, axis=-1, keepdims=True, where=self.present, initial=-np.inf)  # an absent robot's 0 is no progress
        team = rc.w2 * delta.sum(axis=-1, keepdims=True) / n_w + rc.w3 * best
        any_arrived = (self.arrived & self.present).any(axis=-1, keepdims=True)
        r_nav = (rc.w0 + rc.w4 * any_arrived) * delta - rc.w1 * own + team
        r_obs = self._tier_penalty[np.searchsorted(self._tiers, l_min, side="right")]  # eq. (5)
        aw = np.abs(w)
        r_motion = rc.beta_w * aw + rc.beta_S * ((v < self._spin_v) & (aw > self._spin_w)) + rc.beta_st * (v < self._stag_v)
        reward = r_task + r_nav + (r_obs + r_motion) * own  # [W, N]
        if self.varying:
            reward *= self.present  # an absent robot has no reward
        self.team_return += reward.sum(axis=-1) / self.n_present
        terminated = collided.any(axis=-1) | self.arrived.all(axis=-1)
        truncated = ~terminated & (self.t >= self.t_max)
        return reward, collided, terminated, truncated

    def _sense(self, idx: np.ndarray | slice) -> None:
        """LiDAR ranges and robot distances of worlds ``idx`` for their current poses.

        The cast is :func:`envs.lidar_jit.cast_rays_jit` (one compiled loop); where numba does not
        import, its numpy reference :func:`envs.geometry.cast_rays` runs instead, with the same bits.
        Beam ``b`` points along ``lidar.angles[b]`` from the sensor's heading (``docs/screen.md``)."""
        n, pose, lidar = self.n_agents, self.pose[idx], self.lidar  # [w, N, 3]
        pos = pose[..., :2]
        self._circles32[idx, -n:, :2] = pos
        pose32 = pose.astype(np.float32)
        origins, headings = pose32[..., :2], pose32[..., 2]  # [w, N, 2], [w, N]
        if not lidar.centred:  # the sensor's pose on the robot
            ox, oy, oth = lidar.offset
            c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
            origins = np.stack([pos[..., 0] + c * ox - s * oy, pos[..., 1] + s * ox + c * oy], axis=-1).astype(np.float32)
            headings = headings + np.float32(oth)
        segs, circs = self._segments32[idx], self._circles32[idx]
        angles = headings[..., None] + self._beams  # [w, N, B]
        if lidar.angle_std > 0:  # every beam cast slightly off its nominal direction
            angles = angles + self._noise(idx, lidar.angle_std, angles.shape[1:])
        if lidar_jit.AVAILABLE:  # the robots' own footprints follow the obstacle circles
            ranges = lidar_jit.cast_rays_jit(origins, angles, segs, circs, lidar.r_max, own=self.obstacles.shape[1],
                                             sizes=2 * self._centre[idx])
        else:
            ranges = cast_rays(origins, angles, segs, circs, lidar.r_max, self._robot_mask())
        if lidar.range_std > 0:  # Gaussian noise on the returns that hit something, as ir-sim
            noise = self._noise(idx, lidar.range_std, ranges.shape[1:])
            ranges += np.where(ranges < lidar.r_max, noise, np.float32(0.0))
        if lidar.r_min > 0 or lidar.range_std > 0:
            np.clip(ranges, lidar.r_min, lidar.r_max, out=ranges)
        self.ranges[idx] = ranges
        if self.sparse:  # every world's pairs (the others' did not move): one grid for the batch
            self._near = near_pairs(self.pose[..., :2], 2 * self._centre, self._near_radius)
        else:
            self._dists[idx] = np.hypot(pos[..., :, None, 0] - pos[..., None, :, 0],
                                        pos[..., :, None, 1] - pos[..., None, :, 1])

    @property
    def dists(self) -> np.ndarray:
        """``[W, N, N]`` centre distances between robots: the dense engine's array (writable), or,
        with ``max_neighbours``, computed when asked (rendering; O(N^2), not used by a step)."""
        if self._dists is not None:
            return self._dists
        pos = self.pose[..., :2]
        return np.hypot(pos[..., :, None, 0] - pos[..., None, :, 0], pos[..., :, None, 1] - pos[..., None, :, 1])

    def _robot_mask(self) -> np.ndarray:
        """``[N, C + N]`` the circles a robot's rays may hit: all but its own footprint (the numpy cast)."""
        n, c = self.n_agents, self.obstacles.shape[1]
        if self._self_mask is None or self._self_mask.shape[1] != c + n:
            self._self_mask = np.ones((n, c + n), dtype=bool)
            self._self_mask[np.arange(n), c + np.arange(n)] = False  # a robot does not see itself
        return self._self_mask

    def _noise(self, idx: np.ndarray | slice, std: float, shape: tuple[int, ...]) -> np.ndarray:
        """``[w, *shape]`` float32 Gaussian noise of scale ``std`` for worlds ``idx``, each drawn
        from its own generator (the beam angles' and the ranges' noise)."""
        k = np.arange(self.n_worlds)[idx]
        return np.stack([self.noise_rngs[j].normal(0.0, std, shape) for j in k]).astype(np.float32)

    def _separation(self, idx: np.ndarray | slice) -> np.ndarray:
        """``[w]`` smallest distance between two robots of worlds ``idx`` (needs N >= 2).

        The sparse engine takes it over its pairs within ``max(R_c, 2 radius)``; a world without
        any such pair (robots far apart) computes all of its pairs, so the value is always the dense one."""
        if not self.sparse:
            return self._dists[idx][:, self._pairs[0], self._pairs[1]].min(axis=-1)
        ks = np.arange(self.n_worlds)[idx]
        best = np.full(self.n_worlds, np.inf)
        world, _, _, d = self._near
        np.minimum.at(best, world, d)
        for k in ks[np.isinf(best[ks])]:  # no pair nearby: every pair of that world
            pos = self.pose[k, :, :2]
            i, j = np.triu_indices(self.n_agents, 1)
            best[k] = np.hypot(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]).min()
        return best[ks]

    def _collisions(self) -> np.ndarray:
        """``[W, N]`` robots that touch another robot, an obstacle or a wall; records with what."""
        if self.sparse:
            return self._collisions_near()
        r, pos = self.robot.radius, self.pose[..., :2]
        d_seg = point_segment_distance(pos, self.segments)  # [W, N, S]
        ob = self.obstacles
        d_circ = np.hypot(pos[..., :, None, 0] - ob[:, None, :, 0], pos[..., :, None, 1] - ob[:, None, :, 1]) \
            - ob[:, None, :, 2]  # [W, N, C]
        close = self._dists < 2 * r  # [W, N, N], diagonal True
        hit = (d_seg.min(axis=-1) < r) | (close.sum(axis=-1) > 1) | (d_circ.min(axis=-1) < r)
        for k in np.flatnonzero(hit.any(axis=1)):  # only on a world's (final) collision step
            world, names = self.worlds[k], [""] * self.n_agents
            for i in np.flatnonzero(hit[k]):
                others = [f"robot_{j}" for j in np.flatnonzero(close[k, i]) if j != i]
                segs = [world.shape_names[world.segment_owner[s]] for s in np.flatnonzero(d_seg[k, i] < r)]
                names[i] = ", ".join(others + segs + [world.circle_names[c] for c in np.flatnonzero(d_circ[k, i] < r)])
            self.collided_with[k] = names
        return hit

    def _static_cells(self) -> tuple[CellList, CellList]:
        """The segments and obstacle circles of every world, grown by the robot radius (+ 1 mm),
        in a grid of 1 m cells: the robot-obstacle collision candidates (made once per load)."""
        if self._shape_cells is None:
            reach = self.robot.radius + 1e-3
            side, nx, ny = grid_shape(2 * self._centre, 1.0)
            cells = []
            for boxes in (box_of_segments(self.segments, reach), box_of_circles(self.obstacles, reach)):
                world = np.repeat(np.arange(self.n_worlds), len(boxes) // self.n_worlds)
                real = boxes[:, 0] < FAR / 2  # padding lies at FAR: never within reach
                cells.append(CellList(boxes[real], world[real], side, nx, ny, ids=np.flatnonzero(real)))
            self._shape_cells = (cells[0], cells[1])
        return self._shape_cells

    def _collisions_near(self) -> np.ndarray:
        """:meth:`_collisions` from the candidates of a grid: the same flags and names, in O(N)."""
        r, n, w = self.robot.radius, self.n_agents, self.n_worlds
        pos = self.pose[..., :2].reshape(-1, 2)  # [W N, 2]
        robot_world = np.repeat(np.arange(w), n)
        seg_cells, circ_cells = self._static_cells()
        q, p = seg_cells.query(pos, robot_world)  # flat (world, segment), flat (world, robot)
        segs = self.segments.reshape(-1, 2, 2)
        d_seg = point_segment_distance(pos[p][:, None], segs[q][:, None])[:, 0, 0]  # [M]
        seg_hit = d_seg < r
        qc, pc = circ_cells.query(pos, robot_world)
        ob = self.obstacles.reshape(-1, 3)
        d_circ = np.hypot(pos[pc, 0] - ob[qc, 0], pos[pc, 1] - ob[qc, 1]) - ob[qc, 2]  # [M']
        circ_hit = d_circ < r
        world, i, j, d = self._near
        close = d < 2 * r
        hit = np.zeros(w * n, dtype=bool)
        hit[p[seg_hit]] = True
        hit[pc[circ_hit]] = True
        hit[(world * n + i)[close]] = True
        hit = hit.reshape(w, n)
        n_seg, n_circ = self.segments.shape[1], self.obstacles.shape[1]
        for k in np.flatnonzero(hit.any(axis=1)):  # only on a world's (final) collision step
            wld, names = self.worlds[k], [""] * n
            for a in np.flatnonzero(hit[k]):
                row = k * n + a
                others = [f"robot_{b}" for b in j[close & (world == k) & (i == a)]]
                segs_hit = [wld.shape_names[wld.segment_owner[s % n_seg]] for s in q[seg_hit & (p == row)]]
                circs_hit = [wld.circle_names[c % n_circ] for c in qc[circ_hit & (pc == row)]]
                names[a] = ", ".join(others + segs_hit + circs_hit)
            self.collided_with[k] = names
        return hit

    # --- observations ----------------------------------------------------------------------
    def _gather_index(self, order: np.ndarray) -> np.ndarray:
        """Index of every entry of every observation row into the flat source vector of
        :meth:`observe`, written through the layout's views (the ego first, zero padding).

        The source is ``[ranges (N x n_beams), 8 state / goal columns (N each), E_x, E_y,
        E_theta (N x N each), adjacency (N x N), presence (N), 0]``: columns, so that building it
        is a single concatenation.

        :param order: ``[..., N, N]`` the robot in slot j of ego i's row (``order[..., i, 0] = i``)
        :return: ``[..., N, layout.size]`` int64
        """
        lay, n, nb = self.layout, self.n_agents, self.lidar.n_beams
        o, rows = order, np.arange(n)[:, None]  # o[..., i, j]: robot in slot j of ego i
        cols = n * nb + n * np.arange(lay.node_dim - nb)  # start of each state / goal column
        e0 = n * lay.node_dim  # start of E_x; E_y and E_theta follow, N x N each
        a0 = e0 + 3 * n * n
        presence, zero = a0 + n * n, a0 + n * n + n
        idx = np.full((*o.shape[:-1], lay.size), zero, dtype=np.int64)
        p = lay.split(idx)
        p.nodes[..., :n, :nb] = o[..., None] * nb + np.arange(nb)
        p.nodes[..., :n, nb:] = cols + o[..., None]
        p.poses[..., :n, :] = e0 + n * n * np.arange(3) + (rows * n + o)[..., None]
        p.comm[..., :n] = a0 + rows * n + o
        p.present[..., :n] = presence + o
        p.adjacency[..., :n, :n] = a0 + o[..., :, :, None] * n + o[..., :, None, :]
        return idx

    def _slot_order(self, sel: np.ndarray | slice) -> np.ndarray | None:
        """``[w, N, N]`` the robot in every slot of every row of worlds ``sel`` (the ego, then the
        others by :attr:`~envs.scenario.ScenarioConfig.slot_order`, absent robots last), or None
        where that is the fixed index order."""
        if self.slot_order == "index":
            return None  # absent robots are the last indices: the index order puts them last already
        n = self.n_agents
        if self.slot_order == "distance":
            key = self._dists[sel].copy()  # [w, N, N]
        else:
            keys = self._slot_keys[sel]  # [w, N]
            key = np.broadcast_to(keys[:, None, :], (len(keys), n, n)).astype(np.float64)
        key = np.where(self.present[sel, None, :], key, np.inf)
        key[:, np.arange(n), np.arange(n)] = -1.0  # the ego first
        return np.argsort(key, axis=-1, kind="stable")

    def observe(self, idx: np.ndarray | None = None) -> np.ndarray:
        """Observation rows of every robot of worlds ``idx`` (default all), ``[w, N, layout.size]``
        float32: the per-robot node columns, the relative poses E_ij and the R_c adjacency are
        computed once per world, then every row is one gather from them (:meth:`_gather_index`).
        With ``max_neighbours`` the rows of :meth:`_observe_nearest` instead."""
        sel = slice(None) if idx is None else idx
        if self.sparse:
            return self._observe_nearest(sel)
        pose = self.pose[sel]
        ex, ey, eth = relative_pose_components(pose)  # [w, N, N] each: E_ij of sec. IV-C, j in i's frame
        k, w = 1.0 / self._pos_scale[sel, None], len(pose)  # [w, 1]
        ranges, nodes, adjacency = self.ranges[sel] / self.lidar.r_max, self._node_columns(sel, k), self._dists[sel] <= \
            self.config.comm_range  # [N x N], diagonal True
        present = self.present[sel]  # [w, N]
        if self.varying:  # an absent robot's entries are zero, in every row
            pair = present[:, :, None] & present[:, None, :]  # [w, N, N]
            ranges, nodes, adjacency = ranges * present[..., None], [c * present for c in nodes], adjacency & pair
            ex, ey, eth = ex * pair, ey * pair, eth * pair
        src = np.concatenate([
            ranges.reshape(w, -1), *nodes,
            (ex * k[..., None]).reshape(w, -1), (ey * k[..., None]).reshape(w, -1), (eth / np.pi).reshape(w, -1),
            adjacency.reshape(w, -1), present, np.zeros((w, 1)),
        ], axis=1, dtype=np.float32)
        order = self._slot_order(sel)
        if order is None:
            rows = src[:, self._gather]
        else:
            gather = self._gather_index(order).reshape(w, -1)  # [w, N * layout.size]
            rows = np.take_along_axis(src, gather, axis=1).reshape(w, self.n_agents, -1)
        if self.varying:
            rows[~present] = 0.0  # an absent robot's own row
        return rows

    def _node_columns(self, sel: np.ndarray | slice, k: np.ndarray) -> list[np.ndarray]:
        """The 8 state and goal columns of every robot's node, ``[w, N]`` float64 each: own x, y about
        its origin (the world centre, or its tile's) and theta, v, w, the goal's dx, dy in its
        frame and bearing, scaled as the node of :class:`gbsrl_sb3.layout.ObsLayout` is. A world with a
        map-based guide has a waypoint for the goal where its map hides the goal (:meth:`row_goals`).

        :param sel: the worlds
        :param k: ``[w, 1]`` 1 / position scale of every world
        """
        pose, goals, vel, origin = self.pose[sel], self.row_goals(sel), self.vel[sel], self._origin[sel]
        x, y, th = pose[..., 0], pose[..., 1], pose[..., 2]  # [w, N]
        c, s = np.cos(th), np.sin(th)
        gx, gy = goals[..., 0] - x, goals[..., 1] - y
        gx, gy = c * gx + s * gy, c * gy - s * gx  # goal in own frame
        return [(x - origin[..., 0]) * k, (y - origin[..., 1]) * k, th / np.pi, vel[..., 0] / self._v_scale,
                vel[..., 1] / self._w_scale, gx * k, gy * k, np.arctan2(gy, gx) / np.pi]

    def row_goals(self, sel: np.ndarray | slice) -> np.ndarray:
        """``[w, N, 2]`` the goal every robot's row holds: its goal, or in a world with a guide
        (``guide: map``) the waypoint of :func:`envs.guide.waypoints`.

        :param sel: the worlds
        """
        goals = self.goals[sel]
        if not self._guided:
            return goals
        goals = goals.copy()
        for j, k in enumerate(np.arange(self.n_worlds)[sel]):
            if self.guides[k] is not None:  # the episode's robots (the first n_present rows); absent rows are zeros
                n = self.n_present[k]
                goals[j, :n] = waypoints(self.guides[k], self.pose[k, :n, :2], self.goals[k, :n])
        return goals

    def neighbour_slots(self, sel: np.ndarray | slice) -> np.ndarray:
        """The robot in every slot of every row of worlds ``sel`` with ``max_neighbours = K``: the ego,
        then the K nearest other robots within R_c (eq. 9) by distance, ties by index, then -1 (padding).

        :param sel: the worlds
        :return: ``[w N, K + 1]`` int64, row ``k N + i`` robot i of the k-th selected world
        """
        n, cap = self.n_agents, self.max_neighbours
        ks = np.arange(self.n_worlds)[sel]
        local = np.full(self.n_worlds, -1)
        local[ks] = np.arange(len(ks))
        world, i, j, d = self._near
        pick = (d <= self.config.comm_range) & (local[world] >= 0)
        lw, i, j, d = local[world[pick]], i[pick], j[pick], d[pick]
        order = np.lexsort((j, d, i, lw))  # by world, ego, distance, index
        ego, j = (lw * n + i)[order], j[order]
        rank = np.arange(len(ego)) - np.searchsorted(ego, ego, side="left")  # 0 = the nearest
        near = rank < cap
        slots = np.full((len(ks) * n, cap + 1), -1, dtype=np.int64)
        slots[:, 0] = np.tile(np.arange(n), len(ks))
        slots[ego[near], rank[near] + 1] = j[near]
        return slots

    def _observe_nearest(self, sel: np.ndarray | slice) -> np.ndarray:
        """Rows over the ego and its ``max_neighbours`` nearest robots within R_c
        (:meth:`neighbour_slots`), in the layout's format with ``n_max = K + 1`` slots: per slot
        the node and E_ij, the R_c mask (1 for every robot there), presence, the R_c adjacency
        among the slots and the robot's index + 1. O(N K^2) numbers for N robots; the entries of a
        slot are those the dense rows hold for that robot (a policy reads such a row as the dense
        row of the same neighbourhood, ``tests/test_neighbours.py``)."""
        lay, n = self.layout, self.n_agents
        k = 1.0 / self._pos_scale[sel, None]  # [w, 1]
        w = len(k)
        nodes = np.concatenate([self.ranges[sel] / self.lidar.r_max, np.stack(self._node_columns(sel, k), axis=-1)],
                               axis=-1, dtype=np.float32).reshape(w * n, -1)  # [w N, F]
        slots = self.neighbour_slots(sel)  # [w N, K + 1]
        present = slots >= 0
        base = np.repeat(np.arange(w) * n, n)[:, None]  # [w N, 1] the first row of each one's world
        src = np.where(present, base + slots, base)  # [w N, K + 1] flat robot of every slot (padding: any)
        rows = np.zeros((w * n, lay.size), dtype=np.float32)
        p = lay.split(rows)
        p.nodes[present] = nodes[src[present]]
        pose = self.pose[sel].reshape(-1, 3)
        ego = np.broadcast_to(np.arange(w * n)[:, None], src.shape)[present]
        ex, ey, eth = relative_pose_pairs(pose[ego], pose[src[present]])  # [M] E_ij of sec. IV-C
        scale = np.repeat(k[:, 0], n)[ego]
        p.poses[present] = np.stack([ex * scale, ey * scale, eth / np.pi], axis=-1)
        p.comm[present] = 1.0  # every slot lies within R_c: M_i of eq. (9)
        p.present[present] = 1.0
        p.robots[present] = slots[present] + 1  # who is in each slot, for a critic that reads the whole world
        pos = pose[src, :2]  # [w N, K + 1, 2]
        d = np.hypot(pos[:, :, None, 0] - pos[:, None, :, 0], pos[:, :, None, 1] - pos[:, None, :, 1])
        p.adjacency[:] = (d <= self.config.comm_range) & present[:, :, None] & present[:, None, :]
        if self.varying:
            rows[~self.present[sel].ravel()] = 0.0  # an absent robot's row (nobody else's holds it: it is never near)
        return rows.reshape(w, n, lay.size)

    def infos(self, collided: np.ndarray) -> list[dict]:
        """The per-robot info dicts of every world after a step, world by world (see :mod:`envs.coop_nav`).

        :param collided: ``[W, N]`` the step's collision flags
        """
        names = [name for world in self.collided_with for name in world]
        rows = zip(self.arrived.ravel().tolist(), collided.ravel().tolist(), names, self.dist.ravel().tolist(),
                   self.l_min.ravel().tolist())
        infos = [{"arrived": arr, "collided": col, "collided_with": what, "dist_to_goal": d, "min_lidar": lm}
                 for arr, col, what, d, lm in rows]
        if self.varying:
            for info, absent in zip(infos, (~self.present).ravel().tolist()):
                info["absent"] = absent
        return infos

    def absent_infos(self, k: int) -> list[dict]:
        """World k's reset infos: every robot's ``absent`` flag in the new episode (with
        ``n_agents_choices``; empty infos otherwise), so that a row's last step before a reset says
        whether it can act in the next episode (:func:`gbsrl_sb3.algos.active.can_act_next`)."""
        return [{"absent": bool(a)} if self.varying else {} for a in ~self.present[k]]

    def episode_info(self, k: int, collided: bool, truncated: bool) -> dict:
        """What every robot's info holds on world k's last step: outcome, length, return, separation."""
        outcome = "collision" if collided else ("timeout" if truncated else "success")
        return {"outcome": outcome, "episode_length": int(self.t[k]), "team_return": float(self.team_return[k]),
                "min_separation": float(self.min_separation[k]), "TimeLimit.truncated": bool(truncated)}


__all__ = ["FAR", "WorldBatch", "position_scale"]
