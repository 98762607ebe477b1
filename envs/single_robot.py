"""A thin ``gymnasium.Env`` over a one-robot :class:`envs.coop_nav.CoopNavEnv`."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from envs.coop_nav import CoopNavEnv


class SingleRobotEnv(gym.Env):
    """The navigation task with N = 1, as a plain gymnasium env for SB3's single-agent tools.

    Observation and action are those of the multi-robot env's only robot (the same
    :class:`gbsrl_sb3.layout.ObsLayout` row, so the graph policies run on it unchanged).

    :param scenario: scenario name or YAML path
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    :param overrides: scenario keys; ``n_agents`` must be 1 (the default here)
    """

    metadata = CoopNavEnv.metadata

    def __init__(self, scenario: str = "random", render_mode: str | None = None, **overrides: Any) -> None:
        overrides.setdefault("n_agents", 1)
        if overrides["n_agents"] != 1:
            raise ValueError(f"n_agents: the single-robot env needs 1, got {overrides['n_agents']}; use parallel_env")
        self.par_env = CoopNavEnv(scenario, render_mode=render_mode, **overrides)
        self.agent = self.par_env.possible_agents[0]
        self.observation_space = self.par_env.observation_space(self.agent)
        self.action_space = self.par_env.action_space(self.agent)
        self.render_mode = render_mode
        # the specs the CBLF wrapper's defaults look for
        par = self.par_env
        self.layout, self.robot, self.lidar, self.dt = par.layout, par.robot, par.lidar, par.dt

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        obs, infos = self.par_env.reset(seed=seed, options=options)
        return obs[self.agent], infos[self.agent]

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, rew, term, trunc, infos = self.par_env.step({self.agent: action})
        return obs[self.agent], rew[self.agent], term[self.agent], trunc[self.agent], infos[self.agent]

    def render(self) -> np.ndarray | None:
        return self.par_env.render()

    def close(self) -> None:
        self.par_env.close()
