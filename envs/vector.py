"""W worlds of coop_nav_v0 as one vector env with a row per robot, stepped as one batch.

:class:`CoopNavVectorEnv` is what SuperSuit's ``pettingzoo_env_to_vec_env_v1`` +
``concat_vec_envs_v1`` make of W copies of the PettingZoo env (row ``k * N + i`` is robot i of
world k; float32 rewards; a world that ends is reset at once, its last observation in every
robot's ``info["terminal_observation"]``; world k is reset with ``seed + k``), with the same
interface (``reset(seed, options) -> (obs, infos)``, ``step_async`` / ``step_wait`` /
``step -> (obs, rewards, terminations, truncations, infos)``), so that the same SB3 adapter
wraps either (:func:`gbsrl_sb3.vec_env.make_vec_env`). But the W worlds advance together in
:class:`envs.engine.WorldBatch` instead of one after the other: one set of array operations
per step whatever W. ``tests/test_vector.py`` checks that both produce the same numbers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from envs.engine import WorldBatch
from envs.scenario import ScenarioConfig, load_scenario
from envs.worlds import WorldSampler


class CoopNavVectorEnv:
    """``n_worlds`` worlds of a scenario, ``n_worlds * N`` rows, automatic resets.

    :param scenario: a :class:`~envs.scenario.ScenarioConfig`, a scenario name or a YAML path
    :param n_worlds: number of worlds W
    :param overrides: scenario keys (with a name or path)
    """

    metadata = {"name": "coop_nav_v0", "render_modes": [], "autoreset_mode": "next-step"}
    render_mode = None

    def __init__(self, scenario: ScenarioConfig | str = "random", n_worlds: int = 1, **overrides: Any) -> None:
        cfg = scenario if isinstance(scenario, ScenarioConfig) else load_scenario(scenario, **overrides)
        self.config = cfg
        self.batch = WorldBatch(cfg, n_worlds)
        self.sampler = WorldSampler(cfg)
        self.robot, self.lidar, self.dt, self.layout = cfg.robot, cfg.lidar, cfg.dt, self.batch.layout
        self.n_worlds, self.n_agents = self.batch.n_worlds, cfg.n_agents
        self.num_envs = self.n_worlds * self.n_agents
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.layout.size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.np_randoms = [seeding.np_random(None)[0] for _ in range(self.n_worlds)]
        """One random generator per world: world k draws its episodes from its own stream."""
        self._actions: np.ndarray | None = None

    def reset_worlds(self, ks: list[int] | np.ndarray, seeds: list[int | None] | None = None) -> np.ndarray:
        """Start new episodes in worlds ``ks`` (each with a fresh generator from its seed, if given).

        :param ks: world indices
        :param seeds: one seed or None per world (None: the world's generator goes on)
        :return: ``[len(ks), N, obs_dim]`` their first observation rows
        """
        for k, seed in zip(ks, seeds or [None] * len(ks)):
            if seed is not None:
                self.np_randoms[k] = seeding.np_random(int(seed))[0]
        idx = np.asarray(ks, dtype=np.int64)
        self.batch.noise_rngs = self.np_randoms
        self.batch.load(idx, [self.sampler.draw(self.np_randoms[k]) for k in idx])
        return self.batch.observe(idx)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, list[dict]]:
        """Reset every world; world k gets ``seed + k`` when a seed is given.

        :return: ``([W * N, obs_dim] observations, W * N infos)``: empty, but with
            ``n_agents_choices`` every robot's ``absent`` flag, as the PettingZoo env's reset gives them
        """
        ks = list(range(self.n_worlds))
        obs = self.reset_worlds(ks, None if seed is None else [seed + k for k in ks])
        return obs.reshape(self.num_envs, -1), [info for k in ks for info in self.batch.absent_infos(k)]

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        return self.step(self._actions)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        """Step every world; finished worlds are reset at once.

        :param actions: ``[W * N, 2]`` normalised (v, w); NaN is refused as in the PettingZoo env
        :return: ``(obs [W*N, D] float32, rewards [W*N] float32, terminations [W*N] bool,
            truncations [W*N] bool, infos)``; the rows of a finished world carry the next
            episode's first observation and, in their infos, the episode summary and
            ``terminal_observation``
        """
        n, b = self.n_agents, self.batch
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions: expected shape ({self.num_envs}, 2) (a row per robot: normalised v, w), "
                             f"got {a.shape}")
        if np.isnan(a).any():
            row = int(np.argmax(np.isnan(a).any(axis=1)))
            raise ValueError(f"actions[{row}] (world {row // n}, robot_{row % n}): {a[row]!r} contains NaN; NaN actions "
                             "are refused (infinite ones saturate); put the safety screen in front to replace them")
        reward, collided, terminated, truncated = b.step(a.reshape(self.n_worlds, n, 2))
        obs = b.observe()  # [W, N, D]
        infos = b.infos(collided)
        ended = np.flatnonzero(terminated | truncated)
        if len(ended):
            for k in ended:
                last = b.episode_info(k, bool(collided[k].any()), bool(truncated[k]))
                for i in range(n):
                    infos[k * n + i].update(last, terminal_observation=obs[k, i].copy())
            obs[ended] = self.reset_worlds(ended)
            if b.varying:  # as SuperSuit merges the reset infos: the new episode's absent flags
                for k in ended:
                    for i, info in enumerate(b.absent_infos(k)):
                        infos[k * n + i].update(info)
        return (obs.reshape(self.num_envs, -1), reward.astype(np.float32).ravel(), np.repeat(terminated, n),
                np.repeat(truncated, n), infos)

    def render(self) -> None:
        raise NotImplementedError("the batched env does not render; render a coop_nav_v0.parallel_env(render_mode=...)")

    def close(self) -> None:
        pass

    def env_is_wrapped(self, wrapper_class: type) -> list[bool]:
        return [False] * self.num_envs


__all__ = ["CoopNavVectorEnv"]
