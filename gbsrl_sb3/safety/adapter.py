"""How the screen reads an env: its specs, where the scan is, how actions map to (v, w).

The screen (``gbsrl_sb3.safety``) needs four things from an env, and nothing else:

* a :class:`gbsrl_sb3.safety.cblf.CBLFConfig` (beams, limits, radii, horizon);
* ``scan_fn(obs, info) -> ranges``: the latest LiDAR scan in metres, range ``i`` along the
  config's ``angles[i]`` (the beam convention: ``docs/screen.md``);
* ``to_unicycle(action) -> (v, w)`` and ``from_unicycle(v, w) -> action``, batched over leading
  dimensions.

A user's own env passes all four to the wrappers. An env can instead *offer its specs*: four
attributes on its unwrapped env, ``layout`` (a :class:`gbsrl_sb3.layout.ObsLayout`: the ego's
scan is slot 0's LiDAR block, normalised by ``lidar.r_max``), ``robot`` (radius, limits,
``to_unicycle`` / ``from_unicycle``), ``lidar`` (``n_beams``, ``fov``, ``r_max`` and, where it
has them, ``angles``: the direction of every beam in the scan's order, which
:meth:`CBLFConfig.from_specs` takes for ``beam_angles``) and ``dt``.
``envs.coop_nav_v0`` does. :func:`env_specs` reads them from exactly one place per kind of env:

* a gymnasium env or a PettingZoo env: ``env.unwrapped``;
* an SB3 VecEnv: ``venv.get_attr(name, indices=[0])``, SB3's own way to ask the first env
  (``gbsrl_sb3.vec_env.make_vec_env`` answers it from its first world; ``DummyVecEnv``
  asks its gymnasium env, which forwards to ``unwrapped``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gbsrl_sb3.safety import cblf_jit

ScanFn = Callable[[Any, Any], np.ndarray]
ToUnicycle = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
FromUnicycle = Callable[[np.ndarray, np.ndarray], np.ndarray]
ScreenObs = Callable[..., "tuple[np.ndarray, np.ndarray, np.ndarray] | None"]
"""``(obs, actions, config, turn=None) -> (executed actions, intervened, h)`` or None (see ScreenAdapter.screen_obs)."""

SPEC_ATTRS = ("layout", "robot", "lidar", "dt")
"""The attributes an env offers the screen (see the module docstring)."""


@dataclass(frozen=True)
class EnvSpecs:
    """What an env offers the screen."""

    layout: Any
    """the observation layout (:class:`gbsrl_sb3.layout.ObsLayout`)"""
    robot: Any
    """the robot: ``radius``, ``v_min`` .. ``w_max``, ``to_unicycle``, ``from_unicycle`` (``envs.spec.RobotSpec``)"""
    lidar: Any
    """the LiDAR: ``n_beams``, ``fov``, ``r_max``, optionally ``angles`` (``envs.spec.LidarSpec``)"""
    dt: float
    """the control period in seconds"""


def _is_vec_env(env: Any) -> bool:
    """An SB3 VecEnv (duck-typed, so that this module needs no SB3)."""
    return hasattr(env, "num_envs") and hasattr(env, "get_attr") and hasattr(env, "step_async")


def env_specs(env: Any) -> EnvSpecs | None:
    """The specs an env offers the screen, or None when it offers none.

    :param env: a gymnasium env, a PettingZoo env or an SB3 VecEnv
    :return: the specs (see the module docstring for where they are read)
    """
    if _is_vec_env(env):
        try:
            values = [env.get_attr(name, indices=[0])[0] for name in SPEC_ATTRS]
        except AttributeError:
            return None
    else:
        base = getattr(env, "unwrapped", env)
        if not all(hasattr(base, name) for name in SPEC_ATTRS):
            return None
        values = [getattr(base, name) for name in SPEC_ATTRS]
    return EnvSpecs(*values)


@dataclass(frozen=True)
class ScreenAdapter:
    """The env-specific maps of the screen: where the scan is, how actions map to (v, w)."""

    scan_fn: ScanFn
    """``(obs, info) -> ranges`` in metres, ``[..., n_beams]``"""
    to_unicycle: ToUnicycle
    """``actions [..., A] -> (v [...], w [...])``"""
    from_unicycle: FromUnicycle
    """``(v, w) -> actions [..., A]``"""
    screen_obs: ScreenObs | None = None
    """``(obs, actions, config, turn=None) -> (executed actions, intervened, h)``: the three maps and the
    screen in one compiled call, the same values as :func:`gbsrl_sb3.safety.wrappers.screen_rows`
    after the maps (``turn``: the fallback's turn per row, as :func:`gbsrl_sb3.safety.cblf.screen`
    takes it); it returns None for arrays it does not take (then the maps are called).
    None when numba is missing or the robot's action map is not known to be affine."""

    @classmethod
    def for_layout(cls, layout: Any, robot: Any, lidar: Any) -> ScreenAdapter:
        """The maps for rows laid out by an :class:`~gbsrl_sb3.layout.ObsLayout` (``envs.coop_nav_v0``).

        The ego's ranges are slot 0's LiDAR block of the row, normalised by R_max, in the order
        of ``lidar.angles``; actions in
        [-1, 1]^2 map affinely to (v, w) (``robot.to_unicycle`` / ``robot.from_unicycle``).
        A robot whose ``affine_actions`` is True (``envs.spec.RobotSpec``, unless a subclass
        changes its maps) declares those maps to be the clipped affine maps of [-1, 1]^2 onto
        ``[robot.low, robot.high]``; with numba, the adapter then screens float32 rows whose scan
        fits the config in one compiled call (``screen_obs``).

        :param layout: the env's observation layout
        :param robot: the env's robot spec
        :param lidar: the env's LiDAR spec
        """
        r_max = float(lidar.r_max)

        def scan_fn(obs: Any, info: Any = None) -> np.ndarray:
            return layout.split(np.asarray(obs)).nodes[..., 0, layout.lidar_slice] * r_max  # [..., n_beams] metres

        screen_obs = None
        if cblf_jit.AVAILABLE and getattr(robot, "affine_actions", False) is True:
            index = np.arange(layout.size)[None]  # [1, size] every column's own index
            cols = np.ascontiguousarray(layout.split(index).nodes[0, 0, layout.lidar_slice], dtype=np.int64)  # [n_b]
            bounds = np.stack([np.asarray(robot.low, dtype=np.float64), np.asarray(robot.high, dtype=np.float64)])

            last: list[tuple[Any, np.ndarray]] = [(None, cols)]  # (config, the scan columns in its beam order)

            def screen_obs(obs: Any, actions: np.ndarray, config: Any, turn: np.ndarray | None = None) -> tuple | None:
                obs, actions = np.asarray(obs), np.asarray(actions)
                if (obs.dtype != np.float32 or actions.dtype != np.float32 or obs.ndim != 2 or obs.shape[1] != layout.size
                        or actions.shape != (len(obs), 2) or config.n_beams != len(cols)):
                    return None  # the maps run (and say what does not fit)
                seen, ordered = last[0]
                if seen is not config:
                    perm = config._beams.perm
                    ordered = cols if perm is None else np.ascontiguousarray(cols[perm])
                    last[0] = (config, ordered)  # one item: a thread reads a config with its own columns
                # checked above (cblf_jit.screen_obs checks the same for any caller): the compiled call itself
                return cblf_jit.screen_obs_unchecked(obs, ordered, r_max, actions, bounds, config, turn)

        return cls(scan_fn, robot.to_unicycle, robot.from_unicycle, screen_obs)

    @classmethod
    def from_specs(cls, specs: EnvSpecs) -> ScreenAdapter:
        """The maps of an env that offers its specs (:func:`env_specs`)."""
        return cls.for_layout(specs.layout, specs.robot, specs.lidar)
