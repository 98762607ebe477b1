"""Versioned entry point of the cooperative-navigation env (PettingZoo convention).

``parallel_env(**kwargs)`` returns the ParallelEnv, ``env(**kwargs)`` its AEC conversion,
``raw_env`` is the class, ``single_robot_env(**kwargs)`` a ``gymnasium.Env`` for N = 1.
See :mod:`envs.coop_nav` for the documentation.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import parallel_to_aec, wrappers

from envs.coop_nav import CoopNavEnv
from envs.single_robot import SingleRobotEnv

raw_env = CoopNavEnv


def parallel_env(scenario: str = "random", render_mode: str | None = None, **overrides: Any) -> CoopNavEnv:
    """The ParallelEnv. :param scenario: name or YAML path; :param overrides: scenario keys."""
    return CoopNavEnv(scenario, render_mode=render_mode, **overrides)


def env(scenario: str = "random", render_mode: str | None = None, **overrides: Any):
    """The AEC version, through PettingZoo's ``parallel_to_aec`` and its order enforcing."""
    aec = parallel_to_aec(parallel_env(scenario, render_mode=render_mode, **overrides))
    return wrappers.OrderEnforcingWrapper(aec)


def single_robot_env(scenario: str = "random", render_mode: str | None = None, **overrides: Any) -> SingleRobotEnv:
    """A ``gymnasium.Env`` over a one-robot world, for plain SB3 (``n_agents`` defaults to 1)."""
    return SingleRobotEnv(scenario, render_mode=render_mode, **overrides)


__all__ = ["env", "parallel_env", "raw_env", "single_robot_env"]
