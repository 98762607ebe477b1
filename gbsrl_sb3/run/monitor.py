"""Episode statistics per world, not per agent row.

SB3's ``VecMonitor`` over the shared-parameter vector env would record each world's episode
once per robot, with per-robot rewards (``docs/pitfalls.md``). :class:`WorldMonitor` groups the
rows of each world (row ``k * N + i`` is robot i of world k), records one episode per world
with the team return and the outcome the env reports in its last-step info, and gives SB3
exactly one ``info["episode"]`` per world episode (on the world's first row), so that
``rollout/ep_rew_mean`` is the mean team return.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from gbsrl_sb3.algos.active import absent_after_reset, can_act_next
from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.infos import info_flags
from gbsrl_sb3.store.rundir import MONITOR_COLUMNS, read_monitor_rows


def count_interventions(intervened: np.ndarray, arrived: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One step's contribution to the intervention rate, per world.

    The intervention rate of an episode (or of many) is the share of the steps of robots not yet
    arrived whose action the screen changed: an arrived robot stands still whatever it is told,
    so its steps count neither way. Training (:class:`WorldMonitor`) and evaluation
    (:mod:`gbsrl_sb3.run.evaluate`) both count with this function.

    :param intervened: ``[W, N]`` the screen changed the robot's action this step
    :param arrived: ``[W, N]`` the robot had arrived before this step
    :return: ``(interventions [W], moving robot-steps [W])``
    """
    moving = ~arrived
    return (intervened & moving).sum(axis=-1), moving.sum(axis=-1)


def intervention_rate(interventions: float, moving_steps: float) -> float:
    """``interventions / moving_steps``, nan when no robot could move (see :func:`count_interventions`)."""
    return float(interventions / moving_steps) if moving_steps else float("nan")


class WorldMonitor(VecEnvWrapper):
    """One record per world episode: team return, length, outcome, safety figures.

    :param venv: the vector env, ``n_worlds * n_agents`` rows, world by world
    :param n_agents: robots per world
    :param filename: ``monitor.csv`` to write (None: keep in memory only)
    :param start_timesteps: timesteps already done (a resumed run); rows of ``filename``
        recorded after that point are dropped, the others kept
    """

    def __init__(self, venv: VecEnv, n_agents: int, filename: str | Path | None = None, start_timesteps: int = 0) -> None:
        super().__init__(venv)
        if venv.num_envs % n_agents:
            raise ValueError(f"n_agents: {venv.num_envs} rows do not split into worlds of {n_agents}")
        self.n_agents, self.n_worlds = n_agents, venv.num_envs // n_agents
        self.timesteps = start_timesteps
        self.t_start = time.time()
        self.episodes: list[dict] = []
        self._interventions = np.zeros(self.n_worlds)  # screened steps of moving robots, per world
        self._moving = np.zeros(self.n_worlds)  # steps of robots not yet arrived, per world
        self._unverified = np.zeros(self.n_worlds)  # steps of moving robots whose executed action had h < 0
        self._arrived = np.zeros(self.num_envs, dtype=bool)  # [rows] arrived before the current step
        self._file = None
        if filename is not None:
            self.start_file(Path(filename), start_timesteps)

    def start_file(self, path: Path, start: int = 0) -> None:
        """Start writing ``monitor.csv``; on a resumed run (``start`` > 0) the rows recorded up
        to ``start`` timesteps are kept (a row cut short by a kill is dropped), the rest replaced.

        :param path: the file
        :param start: timesteps already done
        """
        self.timesteps = start
        kept: list[dict] = []
        if start and path.exists():
            rows = read_monitor_rows(path).dicts()  # a row cut short by a kill is dropped
            self.t_start = time.time() - float(rows[-1]["t"]) if rows else self.t_start
            kept = [r for r in rows if int(r["timesteps"]) <= start]
        meta = {"t_start": self.t_start, "n_worlds": self.n_worlds, "n_agents": self.n_agents}

        def write(f: Any) -> None:
            f.write("#" + json.dumps(meta) + "\n")
            writer = csv.DictWriter(f, fieldnames=MONITOR_COLUMNS)
            writer.writeheader()
            writer.writerows(kept)

        atomic_write(path, write)  # the earlier rows are replaced only once the new file is complete
        self._file = path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=MONITOR_COLUMNS)

    def reset(self) -> np.ndarray:
        self._interventions[:] = 0
        self._moving[:] = 0
        self._unverified[:] = 0
        obs = self.venv.reset()
        absent = absent_after_reset(self.venv)  # robots absent from the first episodes never move
        self._arrived[:] = False if absent is None else absent
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.timesteps += self.num_envs
        if "cblf_intervened" in infos[0]:  # the rate counts robots that could still move, as evaluation does
            hit = info_flags(infos, "cblf_intervened")
            shape = (self.n_worlds, self.n_agents)
            hits, moving = count_interventions(hit.reshape(shape), self._arrived.reshape(shape))
            self._interventions += hits
            self._moving += moving
            if "cblf_unverified" in infos[0]:
                bad = info_flags(infos, "cblf_unverified")
                self._unverified += count_interventions(bad.reshape(shape), self._arrived.reshape(shape))[0]
            # a new episode: nobody arrived
            self._arrived = ~can_act_next(info_flags(infos, "arrived"), dones, info_flags(infos, "absent"))
        for k in np.flatnonzero(dones[:: self.n_agents]):
            info = infos[k * self.n_agents]
            length = int(info.get("episode_length", 0))
            screened = "cblf_intervened" in info
            record = {
                "timesteps": self.timesteps,
                "r": float(info.get("team_return", np.nan)),
                "l": length,
                "t": round(time.time() - self.t_start, 3),
                "outcome": info.get("outcome", ""),
                "min_separation": float(info.get("min_separation", np.nan)),
                "intervention_rate": intervention_rate(self._interventions[k], self._moving[k]) if screened else np.nan,
                "unverified": int(self._unverified[k]) if screened else np.nan,
            }
            self._interventions[k] = self._moving[k] = self._unverified[k] = 0
            self.episodes.append(record)
            info["episode"] = {"r": record["r"], "l": length, "t": record["t"]}
            info["is_success"] = record["outcome"] == "success"
            if self._file is not None:
                self._writer.writerow(record)
                self._file.flush()
        return obs, rewards, dones, infos

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        super().close()
