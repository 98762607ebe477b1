"""Cooperative navigation of N differential-drive robots with LiDAR (paper sec. III-IV-A).

| Import             | ``from envs import coop_nav_v0``                         |
|--------------------|----------------------------------------------------------|
| Agents             | ``robot_0`` ... ``robot_{N-1}``, N = 1 .. n_max            |
| Action shape       | ``(2,)`` in [-1, 1]: normalised (v, w)                    |
| Observation shape  | ``(layout.size,)``: 456 for 8 x 36 (464 with max_neighbours) |
| Parallel API       | yes; AEC through ``coop_nav_v0.env()``                    |

Observations
    One flat row per robot laid out by :class:`gbsrl_sb3.layout.ObsLayout`, ego first:
    for every slot the node (LiDAR / R_max, beams in the order of ``docs/screen.md``; x, y
    about the world centre / the position scale ``position_scale`` (default half the larger
    world side); theta / pi; v / v_max; w / w_max; goal dx, dy in that robot's frame / the
    position scale and goal bearing / pi), the relative pose E_ij in the ego's frame (same
    scales), the R_c mask M_i of eq. (9), the presence mask and the R_c adjacency among all
    robots.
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
    ``CHANGELOG.md`` (the env is ``v0``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from envs.engine import WorldBatch
from envs.scenario import ScenarioConfig, load_scenario
from envs.worlds import World, WorldSampler, check_world, make_world


class CoopNavEnv(ParallelEnv):
    """PettingZoo ParallelEnv of the cooperative-navigation task (see the module docstring).

    The physics is a one-world :class:`envs.engine.WorldBatch`, the code that the batched
    training env (:class:`envs.vector.CoopNavVectorEnv`) runs on many worlds at once.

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
        self.batch = WorldBatch(cfg, 1)
        self.robot, self.lidar, self.dt, self.layout = cfg.robot, cfg.lidar, cfg.dt, self.batch.layout
        self.possible_agents = [f"robot_{i}" for i in range(cfg.n_agents)]
        self.agents: list[str] = []
        self._obs_space = spaces.Box(-np.inf, np.inf, (self.layout.size,), np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.np_random, self.np_random_seed = seeding.np_random(None)
        self.sampler = WorldSampler(cfg)  # resolves a mixture's components once
        for comp in self.sampler.components:  # random / crossing worlds are valid by construction, the others
            if comp.layout not in ("random", "crossing"):
                check_world(make_world(comp, np.random.default_rng(0)), comp, where=str(scenario))
        self._fig = None
        self.screen_flags: np.ndarray | None = None
        """Set by a safety-screen wrapper: ``[N]`` robots whose action it changed, drawn in renders."""

    # --- the state of the one world (views into the batch) -----------------------------
    @property
    def world(self) -> World | None:
        """The current episode's starts, goals and obstacles (None before the first reset)."""
        return self.batch.worlds[0]

    @property
    def scene(self) -> ScenarioConfig:
        """The current episode's scenario: a mixture's drawn component, else :attr:`config`."""
        world = self.batch.worlds[0]
        return world.config if world is not None and world.config is not None else self.config

    @property
    def arrival_distance(self) -> float:
        """The current episode's arrival distance (drawn per episode with ``arrival_distances``)."""
        return float(self.batch.arrival[0])

    @property
    def pose(self) -> np.ndarray:
        """``[N, 3]`` poses (x, y, theta); a view, writable."""
        return self.batch.pose[0]

    @property
    def vel(self) -> np.ndarray:
        """``[N, 2]`` last executed (v, w)."""
        return self.batch.vel[0]

    @property
    def arrived(self) -> np.ndarray:
        """``[N]`` robots that have arrived; a view, writable."""
        return self.batch.arrived[0]

    @property
    def ranges(self) -> np.ndarray:
        """``[N, B]`` LiDAR ranges in metres."""
        return self.batch.ranges[0]

    @property
    def dists(self) -> np.ndarray:
        """``[N, N]`` centre distances between robots."""
        return self.batch.dists[0]

    @property
    def collided_with(self) -> list[str]:
        """What each robot hit at the last step (robot / obstacle names, ``wall``, or "")."""
        return self.batch.collided_with[0]

    @property
    def t(self) -> int:
        """Steps taken in the current episode."""
        return int(self.batch.t[0])

    # --- PettingZoo API ----------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        self.batch.noise_rngs = [self.np_random]
        self.batch.load([0], [self.sampler.draw(self.np_random)])
        self.agents = list(self.possible_agents)
        self.screen_flags = None
        # SuperSuit merges the reset infos over the last step's infos at auto-reset: empty, but with
        # n_agents_choices every robot's absent flag of the new episode (what its row can do next)
        return dict(zip(self.agents, self.batch.observe()[0])), dict(zip(self.agents, self.batch.absent_infos(0)))

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        a = self._action_array(actions)  # [N, 2]
        reward, collided, terminated, truncated = self.batch.step(a[None])
        done, timeout = bool(terminated[0]), bool(truncated[0])
        agents = self.agents
        infos = dict(zip(agents, self.batch.infos(collided)))
        if done or timeout:
            last = self.batch.episode_info(0, bool(collided[0].any()), timeout)
            for info in infos.values():
                info.update(last)
        result = (dict(zip(agents, self.batch.observe()[0])), dict(zip(agents, reward[0].tolist())),
                  dict.fromkeys(agents, done), dict.fromkeys(agents, timeout), infos)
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

    def vector_env(self, n_worlds: int) -> Any:
        """``n_worlds`` worlds of this env's scenario stepped as one batch, a row per robot
        (:class:`envs.vector.CoopNavVectorEnv`), what :func:`gbsrl_sb3.vec_env.make_vec_env` uses.

        :param n_worlds: number of worlds W
        """
        from envs.vector import CoopNavVectorEnv

        return CoopNavVectorEnv(self.config, n_worlds)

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


__all__ = ["CoopNavEnv"]
