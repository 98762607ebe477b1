"""Cooperative navigation of N differential-drive robots with LiDAR (paper sec. III-IV-A).

| Import             | ``from envs import coop_nav_v0``                         |
|--------------------|----------------------------------------------------------|
| Agents             | ``robot_0`` ... ``robot_{N-1}``, N = 1 .. n_max            |
| Action shape       | ``(2,)`` in [-1, 1]: normalised (v, w)                    |
| Observation shape  | ``(ObsLayout(n_max, n_beams).size,)`` (456 for 8 x 36)    |
| Parallel API       | yes; AEC through ``coop_nav_v0.env()``                    |

Observations
    One flat row per robot laid out by :class:`gbsrl_sb3.layout.ObsLayout`, ego first:
    for every slot the node (LiDAR / R_max; x, y about the world centre / half the world
    size; theta / pi; v / v_max; w / w_max; goal dx, dy in that robot's frame / half the world
    size and goal bearing / pi), the relative pose E_ij in the ego's frame (same scales), the
    R_c mask M_i of eq. (9), the presence mask and the R_c adjacency among all robots.
    The paper's actor input zeta_i omits the goal; a navigation policy cannot work without
    it, so the node includes it for the actor too.

Actions
    ``a in [-1, 1]^2`` maps affinely to ``v in [v_min, v_max]`` and ``w in [w_min, w_max]``
    (Turtlebot3 Burger: [0, 0.22] m/s, [-2.84, 2.84] rad/s); values outside are clipped
    (actuator saturation). The pose is integrated exactly along the arc of eq. (1).

Rewards
    Eq. (2)-(6) per robot with the coefficients of :class:`envs.scenario.RewardConfig`.
    Arrival bonus once, collision penalty for each robot involved; own, mean and max distance
    reduction; tiered LiDAR penalty; |w|, spin and stagnation penalties. A robot that had
    already arrived keeps only the team terms (its own terms are zero: it cannot act).

Episode end
    Termination for all robots at the first collision (robot-robot, robot-obstacle or
    robot-wall), or when every robot has arrived (success). Truncation for all at T_max
    steps (timeout); ``info["TimeLimit.truncated"]`` is then True so that SB3 bootstraps
    through SuperSuit's vector env. An arrived robot stops (its actions are ignored) and stays
    in the world as an obstacle. The agent set never changes within an episode.

Info (per robot, every step; ``reset`` returns empty infos, since SuperSuit's vector env
merges the reset infos over the last step's at an automatic reset)
    ``arrived``, ``collided``, ``collided_with`` (robot name, obstacle name, ``wall`` or ""),
    ``dist_to_goal``, ``min_lidar`` (metres). On the last step also ``outcome``
    (``success`` / ``collision`` / ``timeout``), ``episode_length``, ``team_return`` (sum
    over steps of the mean reward) and ``min_separation`` (smallest centre distance between
    two robots during the episode, nan with one robot).

Arguments
    ``parallel_env(scenario="random", render_mode=None, **overrides)``: a scenario name,
    a scenario YAML file or an ir-sim world file; overrides are keys of
    :class:`envs.scenario.ScenarioConfig` (``n_agents=6``, ``arrival_distance=1.0``,
    ``reward={"beta_C": -20}``, ...).

Version History
    v0: initial release.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from envs.geometry import cast_rays, integrate_unicycle, point_segment_distance, relative_pose_components
from envs.scenario import ScenarioConfig, load_scenario
from envs.worlds import World, check_world, make_world
from gbsrl_sb3.layout import ObsLayout


class CoopNavEnv(ParallelEnv):
    """PettingZoo ParallelEnv of the cooperative-navigation task (see the module docstring).

    :param scenario: scenario name, scenario YAML path or ir-sim world path
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    :param overrides: keys of :class:`envs.scenario.ScenarioConfig` that win over the file
    """

    metadata = {"name": "coop_nav_v0", "render_modes": ["human", "rgb_array"], "is_parallelizable": True, "render_fps": 10}

    def __init__(self, scenario: str = "random", render_mode: str | None = None, **overrides: Any) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode: {render_mode!r} is not one of {[None, *self.metadata['render_modes']]}")
        cfg = scenario if isinstance(scenario, ScenarioConfig) else load_scenario(scenario, **overrides)
        self.config: ScenarioConfig = cfg
        self.render_mode = render_mode
        self.robot, self.lidar, self.dt = cfg.robot, cfg.lidar, cfg.dt
        self.layout = ObsLayout(cfg.n_max, cfg.lidar.n_beams)
        n = cfg.n_agents
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._obs_space = spaces.Box(-np.inf, np.inf, (self.layout.size,), np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        # slot order of every ego: itself first, then the others by index
        self._order = np.array([[i] + [j for j in range(n) if j != i] for i in range(n)], dtype=np.int64)  # [N, N]
        self._pos_scale = 0.5 * max(cfg.width, cfg.height)
        self._centre = np.array([cfg.width / 2, cfg.height / 2])
        self._v_scale = max(abs(cfg.robot.v_min), abs(cfg.robot.v_max))
        self._w_scale = max(abs(cfg.robot.w_min), abs(cfg.robot.w_max))
        self._beams = cfg.lidar.angles.astype(np.float32)  # [B]
        self._pairs = np.triu_indices(n, 1)  # robot pairs i < j
        self._rows = np.arange(n)[:, None]  # [N, 1]
        self._tiers = np.array([cfg.reward.l0, cfg.reward.l1, cfg.reward.l2])
        self._tier_penalty = np.array([cfg.reward.beta1, cfg.reward.beta2, cfg.reward.beta3, 0.0])
        self._self_mask = None  # [N, C + N], built per world in reset
        self._vel_scale = np.array([self._v_scale, self._w_scale])
        self._gather = self._gather_index()  # [N, layout.size]
        rc = cfg.reward
        self._spin_v, self._spin_w = rc.spin_v * cfg.robot.v_max, rc.spin_w * self._w_scale
        self._stag_v = rc.stagnation_v * cfg.robot.v_max
        self.np_random, self.np_random_seed = seeding.np_random(None)
        if cfg.layout != "random":  # random worlds are valid by construction; the others by their parameters
            check_world(make_world(cfg, np.random.default_rng(0)), cfg, where=str(scenario))
        self.world: World | None = None
        self._fig = None
        self.screen_flags: np.ndarray | None = None
        """Set by a safety-screen wrapper: ``[N]`` robots whose action it changed, drawn in renders."""

    # --- PettingZoo API ----------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        cfg, n = self.config, self.config.n_agents
        self.world = make_world(cfg, self.np_random)
        n_c = len(self.world.circles)
        # the LiDAR runs in float32 (ranges to about a micrometre): a quarter faster
        self._segments32 = self.world.segments.astype(np.float32)  # [S, 2, 2]
        self._circles = np.concatenate([self.world.circles, np.zeros((n, 3))]).astype(np.float32)  # [C + N, 3]
        self._circles[n_c:, 2] = self.robot.radius  # obstacles, then the robots
        self._self_mask = np.ones((n, n_c + n), dtype=bool)
        self._self_mask[np.arange(n), n_c + np.arange(n)] = False  # a robot does not see itself
        self.agents = list(self.possible_agents)
        self.pose = self.world.starts.astype(np.float64).copy()  # [N, 3]
        self.vel = np.zeros((n, 2))  # [N, 2] last executed (v, w)
        self.arrived = np.zeros(n, dtype=bool)
        self.collided_with = [""] * n
        self.t = 0
        self.team_return = 0.0
        self.screen_flags = None
        self.dist = np.linalg.norm(self.world.goals - self.pose[:, :2], axis=1)  # [N]
        self._sense()
        self.min_separation = float(self._sep.min()) if n > 1 else float("nan")  # no pair with one robot
        obs = self._observe()
        # empty reset infos: SuperSuit merges them over the last step's infos at auto-reset
        return dict(zip(self.agents, obs)), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        a = self._action_array(actions)  # [N, 2]
        cfg, rc = self.config, self.config.reward
        u = self.robot.saturate(a)  # [N, 2] saturated (v, w)
        was_arrived = self.arrived.copy()
        u[was_arrived] = 0.0  # arrived robots stop and stay
        self.vel = u
        v, w = u[:, 0], u[:, 1]
        self.pose = integrate_unicycle(self.pose, v, w, self.dt)
        self.t += 1
        dist_new = np.hypot(self.world.goals[:, 0] - self.pose[:, 0], self.world.goals[:, 1] - self.pose[:, 1])  # [N]
        delta = (self.dist - dist_new) * ~was_arrived  # [N] distance reduction
        self.dist = dist_new
        self._sense()
        collided = self._collisions()
        newly = ~was_arrived & (dist_new <= cfg.arrival_distance) & ~collided
        self.arrived |= newly
        if len(self._sep):
            self.min_separation = min(self.min_separation, float(self._sep.min()))

        # reward eq. (2)-(6); a robot that had arrived keeps only the team terms
        own = ~was_arrived
        self._l_min = l_min = self._ranges.min(axis=1)  # [N]
        r_task = rc.beta_A * newly + rc.beta_C * collided
        team = rc.w2 * delta.sum() / len(delta) + rc.w3 * delta.max()
        r_nav = (rc.w0 + rc.w4 * self.arrived.any()) * delta - rc.w1 * own + team
        r_obs = self._tier_penalty[np.searchsorted(self._tiers, l_min, side="right")]  # eq. (5)
        aw = np.abs(w)
        r_motion = rc.beta_w * aw + rc.beta_S * ((v < self._spin_v) & (aw > self._spin_w)) + rc.beta_st * (v < self._stag_v)
        reward = r_task + r_nav + (r_obs + r_motion) * own  # [N]
        reward_list = reward.tolist()
        self.team_return += sum(reward_list) / len(reward_list)

        done = bool(collided.any()) or bool(self.arrived.all())
        timeout = not done and self.t >= cfg.t_max
        obs = self._observe()
        infos = self._infos(collided)
        if done or timeout:
            outcome = "collision" if collided.any() else ("success" if done else "timeout")
            for info in infos.values():
                info.update(outcome=outcome, episode_length=self.t, team_return=self.team_return,
                            min_separation=self.min_separation, **{"TimeLimit.truncated": timeout})
        agents = self.agents
        result = (dict(zip(agents, obs)), dict(zip(agents, reward_list)), dict.fromkeys(agents, done),
                  dict.fromkeys(agents, timeout), infos)
        if done or timeout:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return result

    def render(self) -> np.ndarray | None:
        """Draw robots, headings, goals, obstacles, LiDAR rays, communication edges and the
        robots whose action a screen changed. ``rgb_array`` returns ``[H, W, 3]`` uint8."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from envs.rendering import draw

        frame, self._fig = draw(self, self._fig, show=self.render_mode == "human")
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None

    def state(self) -> np.ndarray:
        """Global state: every robot's pose, velocity, goal and arrival flag, ``[N * 8]``."""
        return np.column_stack([self.pose, self.vel, self.world.goals, self.arrived]).astype(np.float32).ravel()

    # --- internals ---------------------------------------------------------------------
    def _action_array(self, actions: dict[str, Any]) -> np.ndarray:
        """The actions as ``[N, 2]`` float64 in agent order, or an error naming the robot.

        Rule: every robot gets an action of shape (2,) every step (an arrived robot's is
        ignored); values outside [-1, 1], infinities included, saturate; NaN is refused, so that
        no NaN ever reaches the world state (a screen in front replaces it, see
        ``gbsrl_sb3.safety.cblf.screen``).
        """
        if len(actions) != len(self.agents) or any(agent not in actions for agent in self.agents):
            missing = [agent for agent in self.agents if agent not in actions]
            extra = [agent for agent in actions if agent not in self.agents]
            raise KeyError(f"actions: no action for {missing}, unknown agents {extra}; every robot of "
                           f"{self.agents} acts every step (arrived ones are ignored)")
        reason = "ragged"
        try:
            a = np.array([actions[agent] for agent in self.agents], dtype=np.float64)  # [N, 2]
        except (TypeError, ValueError) as err:
            a, reason = None, str(err)
        if a is None or a.shape != (len(self.agents), 2):
            for agent in self.agents:
                shape = np.shape(actions[agent])
                if shape != (2,):
                    raise ValueError(f"actions[{agent!r}]: expected shape (2,) (normalised v, w), got {shape}")
            raise ValueError(f"actions: cannot read them as numbers ({reason})")
        nan = np.isnan(a)  # [N, 2] (a sum would turn inf - inf into NaN)
        if nan.any():
            agent = self.agents[int(np.argmax(nan.any(axis=1)))]
            raise ValueError(f"actions[{agent!r}]: {actions[agent]!r} contains NaN; NaN actions are refused "
                             "(infinite ones saturate); put the safety screen in front to replace them")
        return a

    def _sense(self) -> None:
        """LiDAR ranges and pairwise distances for the current poses."""
        n, pos = self.config.n_agents, self.pose[:, :2]
        self._circles[-n:, :2] = pos
        pose32 = self.pose.astype(np.float32)
        angles = pose32[:, 2:3] + self._beams  # [N, B]
        self._ranges = cast_rays(pose32[:, :2], angles, self._segments32, self._circles, self.lidar.r_max, self._self_mask)
        self._dists = np.hypot(pos[:, 0, None] - pos[:, 0], pos[:, 1, None] - pos[:, 1])  # [N, N]
        self._sep = self._dists[self._pairs]

    def _collisions(self) -> np.ndarray:
        """Which robots touch another robot, an obstacle or a wall; records with what."""
        w, n, r = self.world, self.config.n_agents, self.robot.radius
        pos = self.pose[:, :2]
        d_seg = point_segment_distance(pos, w.segments) if len(w.segments) else np.full((n, 1), np.inf)  # [N, S]
        d_circ = np.hypot(pos[:, 0, None] - w.circles[:, 0], pos[:, 1, None] - w.circles[:, 1]) - w.circles[:, 2]  # [N, C]
        close = self._dists < 2 * r  # [N, N], diagonal True
        hit = (d_seg.min(axis=1) < r) | (close.sum(axis=1) > 1)
        if len(w.circles):
            hit |= d_circ.min(axis=1) < r
        names = [""] * n
        for i in np.flatnonzero(hit) if hit.any() else ():  # only on the (final) collision step
            others = [self.possible_agents[j] for j in np.flatnonzero(close[i]) if j != i]
            segs = [w.shape_names[w.segment_owner[k]] for k in np.flatnonzero(d_seg[i] < r)] if len(w.segments) else []
            names[i] = ", ".join(others + segs + [w.circle_names[k] for k in np.flatnonzero(d_circ[i] < r)])
        self.collided_with = names
        return hit

    def _gather_index(self) -> np.ndarray:
        """Index of every entry of every observation row into the flat source vector of
        :meth:`_observe`, written through the layout's views (ego-first slot order, zero padding).

        The source is ``[ranges (N x n_beams), 8 state / goal columns (N each), E_x, E_y,
        E_theta (N x N each), adjacency (N x N), 1, 0]``: columns, so that building it is a
        single concatenation.

        :return: ``[N, layout.size]`` int64
        """
        lay, n, nb = self.layout, self.config.n_agents, self.lidar.n_beams
        o, rows = self._order, self._rows  # o[i, j]: robot in slot j of ego i
        cols = n * nb + n * np.arange(lay.node_dim - nb)  # start of each state / goal column
        e0 = n * lay.node_dim  # start of E_x; E_y and E_theta follow, N x N each
        a0 = e0 + 3 * n * n
        one, zero = a0 + n * n, a0 + n * n + 1
        idx = np.full((n, lay.size), zero, dtype=np.int64)
        p = lay.split(idx)
        p.nodes[:, :n, :nb] = o[:, :, None] * nb + np.arange(nb)
        p.nodes[:, :n, nb:] = cols + o[:, :, None]
        p.poses[:, :n] = e0 + n * n * np.arange(3) + (rows * n + o)[:, :, None]
        p.comm[:, :n] = a0 + rows * n + o
        p.present[:, :n] = one
        p.adjacency[:, :n, :n] = a0 + o[:, :, None] * n + o[:, None, :]
        return idx

    def _observe(self) -> np.ndarray:
        """Observation rows of all robots, ``[N, layout.size]`` float32: the per-robot node
        columns, the relative poses E_ij and the R_c adjacency are computed once, then every
        row is one gather from them (see :meth:`_gather_index`)."""
        x, y, th = self.pose[:, 0], self.pose[:, 1], self.pose[:, 2]
        c, s = np.cos(th), np.sin(th)
        gx, gy = self.world.goals[:, 0] - x, self.world.goals[:, 1] - y  # [N]
        gx, gy = c * gx + s * gy, c * gy - s * gx  # goal in own frame
        ex, ey, eth = relative_pose_components(self.pose)  # [N, N] each: E_ij of sec. IV-C, j in i's frame
        k = 1.0 / self._pos_scale
        src = np.concatenate([
            (self._ranges / self.lidar.r_max).ravel(),
            (x - self._centre[0]) * k, (y - self._centre[1]) * k, th / np.pi,
            self.vel[:, 0] / self._v_scale, self.vel[:, 1] / self._w_scale,
            gx * k, gy * k, np.arctan2(gy, gx) / np.pi,
            (ex * k).ravel(), (ey * k).ravel(), (eth / np.pi).ravel(),
            (self._dists <= self.config.comm_range).ravel(),  # [N x N], diagonal True
            (1.0, 0.0),
        ], dtype=np.float32)
        return src[self._gather]

    def _infos(self, collided: np.ndarray) -> dict[str, dict]:
        rows = zip(self.possible_agents, self.arrived.tolist(), collided.tolist(), self.collided_with,
                   self.dist.tolist(), self._l_min.tolist())
        return {agent: {"arrived": arr, "collided": col, "collided_with": what, "dist_to_goal": d, "min_lidar": lm}
                for agent, arr, col, what, d, lm in rows}


__all__ = ["CoopNavEnv"]
