"""The CBLF safety screen (:mod:`gbsrl_sb3.safety.cblf`, paper sec. IV-B) as env wrappers.

Two wrappers over one core: :class:`CBLFActionWrapper` for any single-robot ``gymnasium``
env, and :class:`CBLFVecEnvWrapper` for an SB3 ``VecEnv`` whose rows are robots (the
shared-parameter vector env of :mod:`gbsrl_sb3.vec_env`), screened in one batched call per
step. The env-specific parts are passed in:

* ``scan_fn(obs, info) -> ranges``: the latest LiDAR scan in metres, ``[n_beams]`` for one
  robot (``obs`` and ``info`` from the last ``reset`` / ``step``), ``[num_envs, n_beams]`` for a
  VecEnv (``obs`` ``[num_envs, ...]`` and the list of infos);
* ``to_unicycle(action) -> (v, w)`` and ``from_unicycle(v, w) -> action``: the map between the
  env's actions and the unicycle command, batched over leading dimensions;
* a :class:`gbsrl_sb3.safety.cblf.CBLFConfig` (beams, limits, radii, horizon).

What is not passed is built from the specs the env offers (``layout``, ``robot``, ``lidar``,
``dt``; ``envs.coop_nav_v0`` offers them): :func:`gbsrl_sb3.safety.adapter.env_specs` says where
they are read, :class:`~gbsrl_sb3.safety.adapter.ScreenAdapter` and
:meth:`CBLFConfig.from_env` build the defaults. The wrappers never write to the env they wrap.

Both wrappers put ``cblf_intervened`` (bool: the nominal action failed the check and the screen
chose the executed one), ``cblf_action`` (the executed action, in the env's action space),
``cblf_h`` (float, h of eq. 8 of the executed action, metres;
negative only when the fallback stop could not be verified either) and ``cblf_unverified``
(bool: ``cblf_h < 0``, the executed action is not verified; ``docs/screen.md``, "When the stop
cannot be verified") into every step's info, and count ``n_steps``, ``n_interventions``,
``n_unverified`` and ``intervention_rate`` since construction. The wrappers do not know which
robots have arrived: a parked robot's rows are counted like the others.

With ``CBLFConfig.liveness = "escape"`` the wrappers keep the liveness state of every row
(:class:`gbsrl_sb3.safety.liveness.Liveness`; reset with its world: at ``reset`` and, in the
VecEnv, for the rows whose ``dones`` is True): a stalled row's nominal action is replaced by its
escape, which the same screen checks. Such a row counts as intervened; ``cblf_escape`` (bool) says
that it held an escape, ``n_escapes`` counts the escapes begun.

With ``CBLFConfig.intervention_penalty = c > 0`` the wrappers subtract ``c ||a - a*||^2`` from
each row's reward (``a`` the policy's action clipped to the action space, ``a*`` the executed one)
and put the amount into ``info["cblf_penalty"]``: the one signal a learner gets that the screen
replaced its action. Nothing executed changes.

Wiring check: ``scan_fn`` must return range ``i`` along ``config.angles[i]`` (``beam_angles``;
``docs/screen.md``). A scan in another order makes the screen look the wrong way, and the first
sign is a collision after an action the screen had verified. So both wrappers watch for one: a
true ``info["collided"]`` or ``info["collision"]`` (bool) after a step whose executed action
had ``h >= 0``, or, for an env whose info has neither key, a range of the next scan below
``robot_radius`` (an obstacle inside the footprint). The first time, they warn
(:class:`CBLFWiringWarning`, naming ``beam_angles``) and stop watching.

.. note:: An RL algorithm on top stores the *policy's* action (PPO keeps ``u_t`` and its
   log-probability in the rollout buffer), while the env executes the screened ``u_t*``. That
   is intended (``docs/design.md``, "Data flow"): the screen is part of the environment seen by the policy.
   :class:`~gbsrl_sb3.algos.ppo.MAPPO` with ``executed_actions=True`` stores ``info["cblf_action"]``
   instead where the screen intervened.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from gbsrl_sb3.infos import info_flags
from gbsrl_sb3.safety.adapter import SPEC_ATTRS, FromUnicycle, ScanFn, ScreenAdapter, ScreenObs, ToUnicycle, env_specs
from gbsrl_sb3.safety.cblf import CBLFConfig, CBLFWiringWarning, screen, screen_rows
from gbsrl_sb3.safety.liveness import Liveness, screen_live

COLLISION_KEYS = ("collided", "collision")
"""Info keys read as "this robot collided in this step" (bool), in this order."""


def _gap2(space: gym.spaces.Box, nominal: Any, executed: np.ndarray) -> np.ndarray:
    """``(clip(nominal) - executed)^2`` per element: the policy's action clipped to ``space`` (what
    the env would have executed unscreened) against the executed one."""
    d = np.clip(np.asarray(nominal, dtype=np.float64), space.low, space.high) - executed
    return d * d


def _collision_flag(info: Any) -> tuple[bool, str] | None:
    """(collided, the key that says so) from a step's info, or None when it has no such key."""
    if isinstance(info, dict):
        for key in COLLISION_KEYS:
            value = info.get(key)
            if isinstance(value, (bool, np.bool_)):
                return bool(value), key
    return None


def _collision_rows(infos: list, verified: np.ndarray) -> tuple[list[tuple[int, str]], list[int]]:
    """Of the rows where ``verified`` is True: those whose info reports a collision (with the key
    that says so), and those whose info has no collision key. One dict read per row where every
    info holds a bool under the first key (a batch of this package's worlds), :func:`_collision_flag`
    per verified row otherwise.

    :param infos: the step's infos, one per row
    :param verified: ``[rows]`` bool
    """
    key = COLLISION_KEYS[0]
    first = [info.get(key) if type(info) is dict else None for info in infos]
    if all(type(value) is bool for value in first):
        return [(i, key) for i, value in enumerate(first) if value and verified[i]], []
    rows = np.flatnonzero(verified).tolist()
    flags = [_collision_flag(infos[i]) for i in rows]
    return [(i, f[1]) for i, f in zip(rows, flags) if f and f[0]], [i for i, f in zip(rows, flags) if f is None]


def _warn_wiring(who: str, config: CBLFConfig, how: str, h: float) -> None:
    warnings.warn(
        f"{who}: {how} after a step whose action the screen had verified (h = {h:.3g} m >= 0): the screen thought "
        "this was free. Most often the scan is not in the order of the config's beam angles: range i of the scan "
        "must be the beam at CBLFConfig.beam_angles[i] (radians, 0 straight ahead, counter-clockwise positive); "
        f"now beam 0 is taken at {np.degrees(config.angles[0]):.1f} deg and beam 1 at "
        f"{np.degrees(config.angles[min(1, config.n_beams - 1)]):.1f} deg. Check beam_angles, e.g. with "
        "CBLFConfig.check_wiring (docs/screen.md). Other causes: obstacles faster than obstacle_speed "
        f"({config.obstacle_speed:g} m/s), obstacles thinner than the beam spacing, a LiDAR off the robot's centre. "
        "Warned once.",
        CBLFWiringWarning,
        stacklevel=3,
    )


def _inside_footprint(ranges: np.ndarray, config: CBLFConfig) -> np.ndarray:
    """``[...]`` the scan ``[..., n_beams]`` reads a range below robot_radius (NaN ignored)."""
    return np.fmin.reduce(np.asarray(ranges, dtype=np.float64), axis=-1) < config.robot_radius


def _resolve(
    who: str, env: Any, config: CBLFConfig | None, scan_fn: Any, to_unicycle: Any, from_unicycle: Any
) -> tuple[CBLFConfig, ScanFn, ToUnicycle, FromUnicycle, ScreenObs | None]:
    """Fill in what was not passed from the specs the env offers (:func:`~gbsrl_sb3.safety.adapter.env_specs`),
    or say what to pass. The last item is the adapter's fused ``screen_obs`` when all three maps are its own."""
    if config is not None and not isinstance(config, CBLFConfig):
        raise TypeError(f"{who}: config must be a gbsrl_sb3.safety.cblf.CBLFConfig, got {type(config).__name__}")
    if config is not None and None not in (scan_fn, to_unicycle, from_unicycle):
        return config, scan_fn, to_unicycle, from_unicycle, None
    specs = env_specs(env)
    if specs is None:
        missing = [n for n, f in (("config", config), ("scan_fn", scan_fn), ("to_unicycle", to_unicycle),
                                  ("from_unicycle", from_unicycle)) if f is None]
        raise ValueError(
            f"{who}: pass {', '.join(missing)}: the env offers no {' / '.join(SPEC_ATTRS)} to build them from "
            "(envs.coop_nav_v0 does; see gbsrl_sb3.safety.adapter)"
        )
    adapter = ScreenAdapter.from_specs(specs)
    if config is None:
        config = CBLFConfig.from_specs(specs.robot, specs.lidar, specs.dt)
    fused = adapter.screen_obs if scan_fn is None and to_unicycle is None and from_unicycle is None else None
    return (config, scan_fn or adapter.scan_fn, to_unicycle or adapter.to_unicycle, from_unicycle or adapter.from_unicycle,
            fused)


def _check_box(who: str, space: Any, default_map: bool) -> None:
    if not isinstance(space, gym.spaces.Box):
        raise TypeError(f"{who} needs a Box action space (continuous (v, w) commands), got {space!r}")
    if default_map and space.shape != (2,):
        raise TypeError(
            f"{who}: the default action map needs a Box of shape (2,) (normalised v, w), got shape {space.shape}; "
            "pass to_unicycle= and from_unicycle="
        )


class CBLFActionWrapper(gym.ActionWrapper):
    """Screen a single robot's actions with the CBLF (paper eq. 7-9) before the env executes them.

    The wrapper keeps the observation and info of the last ``reset`` / ``step`` and reads the
    scan from them with ``scan_fn``. A safe action is passed through unchanged (the same
    object); a screened one is ``from_unicycle(v*, w*)``. PPO (or any algorithm) stores the
    policy's action, the env executes the screened one: intended, see the module docstring.

    :param env: a gymnasium env with a Box action space
    :param config: the screen's settings; None = ``CBLFConfig.from_specs(env.robot, env.lidar, env.dt)``
    :param scan_fn: ``(obs, info) -> [n_beams]`` ranges in metres, range ``i`` along
        ``config.angles[i]`` (``docs/screen.md``); None = the coop_nav layout
    :param to_unicycle: ``action -> (v, w)``; None = ``env.robot.to_unicycle``
    :param from_unicycle: ``(v, w) -> action``; None = ``env.robot.from_unicycle``
    """

    def __init__(
        self,
        env: gym.Env,
        config: CBLFConfig | None = None,
        scan_fn: ScanFn | None = None,
        to_unicycle: ToUnicycle | None = None,
        from_unicycle: FromUnicycle | None = None,
    ) -> None:
        _check_box(type(self).__name__, env.action_space, to_unicycle is None)
        super().__init__(env)
        self.config, self.scan_fn, self.to_unicycle, self.from_unicycle, _ = _resolve(
            type(self).__name__, env, config, scan_fn, to_unicycle, from_unicycle
        )
        self._last: tuple[Any, Any] | None = None
        self.n_steps = 0
        """Actions screened since construction."""
        self.n_interventions = 0
        """Of those, the ones whose nominal action failed the check."""
        self.n_unverified = 0
        """Of those, the ones whose executed action has h < 0 (not even the fallback was verified)."""
        self.liveness = Liveness(self.config, 1) if self.config.liveness == "escape" else None
        """The liveness state (``config.liveness == "escape"``), else None."""
        self.last_intervened = False
        self.last_escape = False
        self.last_h = 0.0
        self.last_penalty = 0.0
        """Reward taken at the last step (``config.intervention_penalty``)."""
        self.wiring_warned = False
        """The wiring warning was given (see the module docstring); it is given once."""

    @property
    def intervention_rate(self) -> float:
        """Fraction of screened actions the screen replaced (0 before the first step)."""
        return self.n_interventions / self.n_steps if self.n_steps else 0.0

    def _watch(self, obs: Any, info: Any) -> None:
        """Warn once when the env reports a collision after a verified action."""
        if self.wiring_warned or self.last_h < 0.0:
            return
        flag = _collision_flag(info)
        if flag is not None:
            hit, how = flag[0], f"the env reports a collision (info[{flag[1]!r}])"
        else:
            ranges = np.asarray(self.scan_fn(obs, info), dtype=np.float64).reshape(-1)
            hit, how = bool(_inside_footprint(ranges, self.config)), "the scan reads a range below robot_radius"
        if hit:
            self.wiring_warned = True
            _warn_wiring(type(self).__name__, self.config, how, self.last_h)

    @property
    def n_escapes(self) -> int:
        """Escapes begun since construction (0 without liveness)."""
        return self.liveness.n_escapes if self.liveness is not None else 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        self._last = (obs, info)
        if self.liveness is not None:
            self.liveness.reset()
        return obs, info

    def action(self, action: Any) -> Any:
        """The screened action for the latest scan (eq. 9)."""
        if self._last is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() before step(): the screen needs a scan")
        ranges = np.asarray(self.scan_fn(*self._last), dtype=np.float64).reshape(-1)  # [n_beams]
        v, w = self.to_unicycle(np.asarray(action))
        v, w = np.asarray(v, dtype=np.float64).reshape(()), np.asarray(w, dtype=np.float64).reshape(())
        escape, turn = False, None
        if self.liveness is not None:
            v_n, w_n, turn_n, esc = self.liveness.plan(v.reshape(1), w.reshape(1))
            v, w, turn, escape = v_n.reshape(()), w_n.reshape(()), turn_n[0], bool(esc[0])
        v_s, w_s, intervened, h = screen(ranges, v, w, self.config, turn)
        intervened = bool(intervened) or escape
        if self.liveness is not None:
            self.liveness.update(np.atleast_1d(v_s), np.atleast_1d(w_s), np.array([intervened]), np.array([escape]),
                                 scans=lambda k: ranges.reshape(1, -1)[k])
        self.last_intervened, self.last_escape, self.last_h = intervened, escape, float(h)
        self.n_steps += 1
        self.n_interventions += self.last_intervened
        self.n_unverified += self.last_h < 0.0
        self.last_penalty = 0.0
        if not self.last_intervened:
            return action
        out = np.asarray(self.from_unicycle(v_s, w_s)).astype(self.action_space.dtype, copy=False)
        if self.config.intervention_penalty:
            self.last_penalty = float(self.config.intervention_penalty * _gap2(self.action_space, action, out).sum())
        return out

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        executed = self.action(action)
        obs, reward, terminated, truncated, info = self.env.step(executed)
        info = {**info, "cblf_intervened": self.last_intervened, "cblf_action": executed, "cblf_h": self.last_h,
                "cblf_unverified": self.last_h < 0.0}
        if self.liveness is not None:
            info["cblf_escape"] = self.last_escape
        if self.config.intervention_penalty:
            info["cblf_penalty"] = self.last_penalty
            reward = reward - self.last_penalty
        self._watch(obs, info)
        self._last = (obs, info)
        return obs, reward, terminated, truncated, info

    def __repr__(self) -> str:
        c = self.config
        return (
            f"<{type(self).__name__}{self.env} r_safe={c.r_safe:g} horizon={c.horizon_steps}x{c.dt:g}s "
            f"beams={c.n_beams} interventions={self.n_interventions}/{self.n_steps} unverified={self.n_unverified}>"
        )


class CBLFVecEnvWrapper(VecEnvWrapper):
    """Screen every row of an SB3 VecEnv with the CBLF (paper eq. 7-9): one batched call per step.

    Each row is one robot (SuperSuit's vector env of :mod:`gbsrl_sb3.vec_env`, or a
    ``DummyVecEnv`` of single-robot envs). Safe rows keep their actions bitwise; the others get
    ``from_unicycle(v*, w*)``. PPO stores the policy's actions, the env executes the screened
    ones: intended, see the module docstring.

    :param venv: the VecEnv, Box action space
    :param config: the screen's settings; None = from the env's ``robot``, ``lidar``, ``dt``
    :param scan_fn: ``(obs [num_envs, ...], infos) -> [num_envs, n_beams]`` ranges in metres,
        column ``i`` along ``config.angles[i]``; None = the coop_nav layout
    :param to_unicycle: ``actions [num_envs, ...] -> (v, w)``; None = ``robot.to_unicycle``
    :param from_unicycle: ``(v, w) -> actions``; None = ``robot.from_unicycle``
    """

    def __init__(
        self,
        venv: VecEnv,
        config: CBLFConfig | None = None,
        scan_fn: ScanFn | None = None,
        to_unicycle: ToUnicycle | None = None,
        from_unicycle: FromUnicycle | None = None,
    ) -> None:
        if not isinstance(venv, VecEnv):
            raise TypeError(f"{type(self).__name__} wraps an SB3 VecEnv, got {type(venv).__name__}")
        _check_box(type(self).__name__, venv.action_space, to_unicycle is None)
        super().__init__(venv)
        self.config, self.scan_fn, self.to_unicycle, self.from_unicycle, self._screen_obs = _resolve(
            type(self).__name__, venv, config, scan_fn, to_unicycle, from_unicycle
        )
        self._obs: Any = None
        self._infos: list[dict] = [{} for _ in range(self.num_envs)]
        self.last_intervened = np.zeros(self.num_envs, dtype=bool)
        """``[num_envs]`` rows the screen changed at the last step."""
        self.last_h = np.zeros(self.num_envs)
        """``[num_envs]`` h of the actions executed at the last step."""
        self.last_escape = np.zeros(self.num_envs, dtype=bool)
        """``[num_envs]`` rows that held an escape at the last step (liveness)."""
        self.last_penalty = np.zeros(self.num_envs, dtype=np.float32)
        """``[num_envs]`` reward taken from each row at the last step (``config.intervention_penalty``)."""
        self.last_executed: np.ndarray | None = None
        """``[num_envs, ...]`` the actions executed at the last step (``info["cblf_action"]``)."""
        self.liveness = Liveness(self.config, self.num_envs) if self.config.liveness == "escape" else None
        """The liveness state of every row (``config.liveness == "escape"``), else None."""
        self.n_steps = 0
        """Row-steps (agent-steps) screened since construction."""
        self.n_interventions = 0
        """Of those, the ones whose nominal action failed the check."""
        self.n_unverified = 0
        """Of those, the ones whose executed action has h < 0 (not even the fallback was verified)."""
        self.wiring_warned = False
        """The wiring warning was given (see the module docstring); it is given once."""

    @property
    def intervention_rate(self) -> float:
        """Fraction of row-steps the screen replaced (0 before the first step)."""
        return self.n_interventions / self.n_steps if self.n_steps else 0.0

    def _watch(self, obs: Any, dones: np.ndarray, infos: list[dict]) -> None:
        """Warn once when a row reports a collision after a verified action (the scan of a row
        that ended is read from its ``terminal_observation``, where the VecEnv keeps one)."""
        if self.wiring_warned:
            return
        collided, unknown = _collision_rows(infos, self.last_h >= 0.0)  # of the verified rows
        hits = [(i, f"row {i}: the env reports a collision (info[{key!r}])") for i, key in collided]
        if not hits and unknown and isinstance(obs, np.ndarray):
            rows = obs
            ended = [i for i in unknown if dones[i]]
            if ended:
                rows = obs.copy()
                for i in ended:
                    last = infos[i].get("terminal_observation")
                    if last is None or np.shape(last) != obs.shape[1:]:
                        unknown.remove(i)  # its scan is lost: the row shows the next episode
                    else:
                        rows[i] = last
            inside = _inside_footprint(np.asarray(self.scan_fn(rows, infos)), self.config)  # [num_envs]
            hits = [(i, f"row {i}: the scan reads a range below robot_radius") for i in unknown if inside[i]]
        if hits:
            self.wiring_warned = True
            _warn_wiring(type(self).__name__, self.config, hits[0][1], float(self.last_h[hits[0][0]]))

    @property
    def n_escapes(self) -> int:
        """Escapes begun since construction (0 without liveness)."""
        return self.liveness.n_escapes if self.liveness is not None else 0

    def reset(self) -> Any:
        obs = self.venv.reset()
        self._obs = obs
        if self.liveness is not None:
            self.liveness.reset()
        self._infos = list(getattr(self.venv, "reset_infos", None) or [{} for _ in range(self.num_envs)])
        self.reset_infos = self._infos  # SB3's place for the infos of a reset
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() before step(): the screen needs a scan")
        actions = np.asarray(actions)
        absent = info_flags(self._infos, "absent")
        if absent.any():
            out, intervened, h = self._screen_present(actions, np.flatnonzero(~absent))
        elif self.liveness is None:
            out, intervened, h = self.screen_actions(self._obs, self._infos, actions)
        else:
            out, intervened, h = self._screen_live(actions)
        self.last_intervened, self.last_h, self.last_executed = intervened, h, out
        self.n_steps += self.num_envs - int(absent.sum())
        self.n_interventions += int(intervened.sum())
        self.n_unverified += int((h < 0.0).sum())
        if self.config.intervention_penalty:
            gap = _gap2(self.action_space, actions.reshape(out.shape), out).reshape(self.num_envs, -1).sum(axis=1)
            self.last_penalty = (self.config.intervention_penalty * gap * intervened).astype(np.float32)
        self.venv.step_async(out)

    def screen_actions(self, obs: Any, infos: list[dict], actions: np.ndarray,
                       turn: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The screen of ``actions`` after ``obs`` (what :meth:`step` executes, without liveness):
        :func:`screen_rows` on the scan, or, with the env's own maps, the adapter's single
        compiled call (the same values).

        :param obs: ``[num_envs, ...]`` the observations the actions answer
        :param infos: their infos (for ``scan_fn``)
        :param actions: ``[num_envs, ...]`` the nominal actions
        :param turn: ``[num_envs]`` the fallback's turn per row (:func:`gbsrl_sb3.safety.cblf.screen`), None: the config's
        :return: ``(executed actions, intervened [num_envs], h [num_envs])``
        """
        if self._screen_obs is not None:
            fused = self._screen_obs(obs, actions, self.config, turn)
            if fused is not None:
                return fused
        return screen_rows(actions, self.scan_fn(obs, infos), self.config, self.to_unicycle, self.from_unicycle, turn)

    def _screen_live(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`screen_actions` behind the liveness layer: the escaping rows' actions replaced by
        their escapes (checked by the same screen), then the executed actions read back."""
        out, intervened, h, escaping = screen_live(
            self.liveness, actions, lambda nominal, turn: self.screen_actions(self._obs, self._infos, nominal, turn),
            self.to_unicycle, self.from_unicycle, scans=lambda k: np.asarray(self.scan_fn(self._obs, self._infos))[k])
        self.last_escape = escaping
        return out, intervened, h

    def _screen_present(self, actions: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The screen of the rows ``keep`` only: the others are robots absent from their episode
        (``info["absent"]``, an env that draws its robot count), whose rows hold no scan and whose
        actions the env ignores; they pass through, never count as intervened, and have h = +inf."""
        obs, infos = self._obs[keep], [self._infos[i] for i in keep]
        if self.liveness is None:
            sub, hit, h_sub = self.screen_actions(obs, infos, actions[keep])
            escaping = np.zeros(len(keep), dtype=bool)
        else:
            sub, hit, h_sub, escaping = screen_live(
                self.liveness, actions[keep], lambda nominal, turn: self.screen_actions(obs, infos, nominal, turn),
                self.to_unicycle, self.from_unicycle, rows=keep, scans=lambda k: np.asarray(self.scan_fn(obs, infos))[k])
        out = np.array(actions, dtype=np.result_type(actions, sub))
        out[keep] = sub
        intervened, h = np.zeros(self.num_envs, dtype=bool), np.full(self.num_envs, np.inf)
        intervened[keep], h[keep] = hit, h_sub
        self.last_escape = np.zeros(self.num_envs, dtype=bool)
        self.last_escape[keep] = escaping
        return out, intervened, h

    def step_wait(self) -> tuple:
        obs, rewards, dones, infos = self.venv.step_wait()
        for info, iv, h, a in zip(infos, self.last_intervened.tolist(), self.last_h.tolist(), self.last_executed):
            info["cblf_intervened"] = iv
            info["cblf_h"] = h
            info["cblf_unverified"] = h < 0.0
            info["cblf_action"] = a
        if self.liveness is not None:
            for info, esc in zip(infos, self.last_escape.tolist()):
                info["cblf_escape"] = esc
            self.liveness.reset(np.asarray(dones, dtype=bool))  # a world that ended starts its rows afresh
        if self.config.intervention_penalty:
            rewards = rewards - self.last_penalty
            for info, p in zip(infos, self.last_penalty.tolist()):
                info["cblf_penalty"] = p
        self._watch(obs, np.asarray(dones), infos)
        self._obs, self._infos = obs, infos
        return obs, rewards, dones, infos

    def __repr__(self) -> str:
        c = self.config
        return (
            f"{type(self).__name__}(num_envs={self.num_envs}, r_safe={c.r_safe:g}, horizon={c.horizon_steps}x{c.dt:g}s, "
            f"beams={c.n_beams}, interventions={self.n_interventions}/{self.n_steps}, unverified={self.n_unverified})"
        )


__all__ = ["COLLISION_KEYS", "CBLFActionWrapper", "CBLFVecEnvWrapper", "CBLFWiringWarning", "screen_rows"]
