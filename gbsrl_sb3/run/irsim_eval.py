"""A trained controller driving ir-sim 2.12's robots: the sim-to-sim check of ``docs/irsim.md``.

Every trial builds the world with ``irsim.make(path, seed=seed)`` and then, at every step:

1. reads each robot's state (x, y, theta), goal, last (v, w) and its own ``lidar2d`` scan from
   ir-sim (beams in ir-sim's order, which is this env's);
2. writes them into a one-world :class:`envs.engine.WorldBatch` of the same world and builds the
   observation rows with its :meth:`~envs.engine.WorldBatch.observe`, the code the built-in env
   observes with;
3. runs the run's controller (:func:`gbsrl_sb3.run.build.make_controller`: the policy, then the
   run's screen), maps the executed actions to (v, w) with :meth:`envs.spec.RobotSpec.saturate`,
   stops the robots that have arrived (v = w = 0, as the built-in env does) and sends (v, w) to
   ir-sim, which integrates, senses and checks the robots itself;
4. reads the outcome from ir-sim's flags: a robot's ``collision`` ends the trial as
   ``collision``, every robot's ``arrive`` (latched, as this env's arrivals) as ``success``, and
   ``t_max`` steps as ``timeout``.

The trials are :class:`gbsrl_sb3.store.records.Trial` records, as
:func:`gbsrl_sb3.run.evaluate.run_trials`' are. ir-sim has no reward, so ``team_return`` is NaN.
``min_separation`` is the smallest centre distance between two robots over the trial, start
included. ``interventions`` / ``moving_steps`` are counted as the built-in evaluation counts them
(:func:`gbsrl_sb3.run.monitor.count_interventions`).

The built-in side of the same trial is :func:`seeded_scenario`: the world file translated by
:func:`envs.irsim.irsim_to_scenario` with the trial's seed, which draws ir-sim's random groups as
``irsim.make(path, seed=seed)`` does (the file's ``custom.seed`` is then not used). Each trial
checks that ir-sim built the same starts and goals.

ir-sim is an optional extra (``pip install -e .[irsim]``); it is imported only here, when a trial
runs.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from envs import coop_nav_v0
from envs.coop_nav import CoopNavEnv
from envs.engine import WorldBatch
from envs.irsim import is_irsim_world
from envs.scenario import ScenarioConfig, load_scenario
from gbsrl_sb3.dataclass_io import read_yaml_mapping
from gbsrl_sb3.run.build import make_controller
from gbsrl_sb3.run.config import TrainConfig
from gbsrl_sb3.run.monitor import count_interventions
from gbsrl_sb3.store.records import Trial

INSTALL_HINT = "pip install -e .[irsim]"
"""How to install the optional ir-sim extra."""
SAME_WORLD_TOL = 1e-6
"""Largest difference (metres, radians) allowed between ir-sim's start poses / goals and the translated world's."""


def import_irsim() -> Any:
    """The ``irsim`` package, or an ImportError that says how to install it."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # ir-sim prints the display backends it cannot load
            import irsim
    except ImportError as err:
        raise ImportError(f"--sim irsim: ir-sim is not installed ({err}); it is an optional extra: "
                          f"{INSTALL_HINT}") from None
    return irsim


def is_irsim_file(scenario: str | Path | None) -> bool:
    """Whether ``scenario`` names a YAML file in ir-sim's world format (see :func:`envs.irsim.is_irsim_world`).

    :param scenario: a scenario name or path, or None
    """
    if scenario is None:
        return False
    path = Path(scenario)
    return path.suffix in (".yaml", ".yml") and path.is_file() and is_irsim_world(read_yaml_mapping(path, "--scenario"))


def check_irsim_file(scenario: str | Path | None) -> Path:
    """The ir-sim world file that ``--sim irsim`` needs, or a ValueError saying what is wrong.

    :param scenario: the ``--scenario`` argument
    :return: its path
    """
    if scenario is None:
        raise ValueError("--sim irsim: needs --scenario WORLD.yaml, a world file in ir-sim's format "
                         "(e.g. tests/data/irsim/eval_random4.yaml)")
    path = Path(scenario)
    if path.suffix not in (".yaml", ".yml"):
        raise ValueError(f"--scenario {scenario}: --sim irsim needs an ir-sim world file (*.yaml), not a scenario name")
    if not path.is_file():
        raise FileNotFoundError(f"--scenario {scenario}: no such file (--sim irsim needs an ir-sim world file)")
    if not is_irsim_file(path):
        raise ValueError(f"--scenario {scenario}: not a world in ir-sim's format (no world / robot objects); "
                         "--sim irsim runs ir-sim world files only, see docs/irsim.md")
    return path


def seeded_scenario(path: str | Path, seed: int, **overrides: Any) -> ScenarioConfig:
    """This env's scenario of an ir-sim world as ``irsim.make(path, seed=seed)`` draws it.

    The random groups and shapes are drawn with ``seed`` instead of the file's ``custom.seed``
    (:func:`envs.scenario.load_scenario`'s ``irsim_seed``). The file's warning about ignored keys is
    silenced here: the evaluation's first load of the file gives it once.

    :param path: an ir-sim world file
    :param seed: the trial's seed
    :param overrides: scenario keys that win (``arrival_distance``, ...); None values are dropped
    :return: the validated scenario
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return load_scenario(path, irsim_seed=int(seed), **overrides)


def seeded_env_fn(path: str | Path, **overrides: Any) -> Callable[[int], CoopNavEnv]:
    """A builder of the built-in env of each trial of an ir-sim world (for ``run_trials``' ``env_of``).

    :param path: an ir-sim world file
    :param overrides: scenario keys, e.g. ``arrival_distance=1.0``
    :return: ``seed -> env`` whose world is the one ``irsim.make(path, seed=seed)`` builds
    """
    return lambda seed: coop_nav_v0.parallel_env(seeded_scenario(path, seed, **overrides))


# --- one ir-sim world ---------------------------------------------------------------------------
def make_irsim_env(path: str | Path, seed: int, arrival_distance: float | None = None) -> Any:
    """ir-sim's env of a world file, headless and quiet, its goal threshold overridden.

    :param path: an ir-sim world file
    :param seed: ``irsim.make``'s seed (its random groups and noise)
    :param arrival_distance: every robot's ``goal_threshold`` (ir-sim: arrived once closer than
        it); None keeps the file's
    :return: the ir-sim env
    """
    irsim = import_irsim()
    env = irsim.make(str(path), display=False, headless=True, log_level="ERROR", seed=int(seed))
    if arrival_distance is not None:
        for robot in env.robot_list:
            robot.goal_threshold = float(arrival_distance)
    return env


def irsim_offset(env: Any) -> np.ndarray:
    """ir-sim's ``world.offset`` (x, y): this env's coordinates are ir-sim's minus it (``docs/irsim.md``)."""
    return np.asarray(env._world.offset, dtype=np.float64).reshape(2)


def read_irsim(env: Any, batch: WorldBatch) -> None:
    """Write ir-sim's robot states into world 0 of ``batch``: pose, last (v, w), goal, LiDAR
    ranges and robot distances, everything :meth:`envs.engine.WorldBatch.observe` reads.

    :param env: an ir-sim env whose robots are the batch's, in order
    :param batch: a one-world batch of the same scenario
    """
    robots, offset = env.robot_list, irsim_offset(env)
    pose = np.array([robot.state[:3, 0] for robot in robots], dtype=np.float64)
    pose[:, :2] -= offset
    batch.pose[0] = pose
    batch.vel[0] = [robot.velocity[:2, 0] for robot in robots]
    batch.goals[0] = np.array([robot.goal[:2, 0] for robot in robots], dtype=np.float64) - offset
    batch.ranges[0] = [np.asarray(robot.get_lidar_scan()["ranges"], dtype=np.float64) for robot in robots]
    pos = pose[:, :2]
    batch.dists[0] = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)


def irsim_rows(env: Any, batch: WorldBatch) -> np.ndarray:
    """The observation rows of ir-sim's robots, ``[N, layout.size]`` float32 (see :func:`read_irsim`).

    :param env: an ir-sim env
    :param batch: a one-world batch of the same scenario
    """
    read_irsim(env, batch)
    return batch.observe()[0]


def check_same_world(env: Any, scenario: ScenarioConfig, where: str) -> None:
    """Raise a RuntimeError if ir-sim's robots, start poses or goals differ from the translated world.

    :param env: the ir-sim env of the trial
    :param scenario: this env's scenario of the same file and seed
    :param where: file and seed, for the message
    """
    robots, offset = env.robot_list, irsim_offset(env)
    if len(robots) != scenario.n_agents:
        raise RuntimeError(f"{where}: ir-sim built {len(robots)} robots, the translated world has {scenario.n_agents}")
    starts = np.array([robot.state[:3, 0] for robot in robots]) - [*offset, 0.0]
    goals = np.array([robot.goal[:2, 0] for robot in robots]) - offset
    mine = scenario.fixed.robots[: scenario.n_agents]
    turn = np.angle(np.exp(1j * (starts[:, 2] - [r.start[2] for r in mine])))  # heading difference, wrapped
    gap = max(np.abs(starts[:, :2] - [r.start[:2] for r in mine]).max(), np.abs(goals - [r.goal for r in mine]).max(),
              np.abs(turn).max())
    if gap > SAME_WORLD_TOL:
        raise RuntimeError(f"{where}: ir-sim's starts / goals differ from the translated world's by {gap:.3g} m "
                           "(another ir-sim version's random draws?); envs/irsim.py mirrors ir-sim 2.12")


def _separation(env: Any) -> float:
    """Smallest centre distance between two of ir-sim's robots (nan with one robot)."""
    pos = np.array([robot.state[:2, 0] for robot in env.robot_list])
    if len(pos) < 2:
        return float("nan")
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    return float(d[np.triu_indices(len(pos), 1)].min())


# --- trials -------------------------------------------------------------------------------------
@dataclass
class IrsimTrial:
    """One trial in progress: its ir-sim env, the batch its observations are built in, its tallies."""

    trial: int
    seed: int
    env: Any
    """The trial's ir-sim env."""
    batch: WorldBatch
    """A one-world batch of the same scenario (specs, observation code)."""
    arrived: np.ndarray
    """``[N]`` robots that have arrived (ir-sim's ``arrive``, latched)."""
    separation: float
    """Smallest robot centre distance so far."""
    t: int = 0
    interventions: int = 0
    moving_steps: int = 0
    unverified: int = 0

    def advance(self, actions: np.ndarray, intervened: np.ndarray | None, unverified: np.ndarray | None = None
                ) -> str | None:
        """Send one step's executed actions to ir-sim and read its flags.

        :param actions: ``[N, 2]`` the controller's executed normalised actions
        :param intervened: ``[N]`` the screen changed the robot's action, or None without screen
        :param unverified: ``[N]`` the executed action's h < 0, or None without screen
        :return: the outcome once the trial is over (``collision``, ``success``, ``timeout``), else None
        """
        robots = self.env.robot_list
        if intervened is not None:
            hits, moving = count_interventions(np.asarray(intervened, dtype=bool), self.arrived)
            self.interventions, self.moving_steps = self.interventions + int(hits), self.moving_steps + int(moving)
        if unverified is not None:
            self.unverified += int(count_interventions(np.asarray(unverified, dtype=bool), self.arrived)[0])
        u = self.batch.robot.saturate(actions)  # [N, 2] (v, w)
        u[self.arrived] = 0.0  # arrived robots stop and stay, as in the built-in env
        self.env.step([u[k].reshape(2, 1) for k in range(len(robots))], action_id=[robot.id for robot in robots])
        self.t += 1
        self.arrived |= np.array([robot.arrive for robot in robots], dtype=bool)
        self.separation = float(np.fmin(self.separation, _separation(self.env)))
        if any(robot.collision for robot in robots):
            return "collision"
        if self.arrived.all():
            return "success"
        return "timeout" if self.t >= self.batch.config.t_max else None

    def record(self, outcome: str) -> Trial:
        """The finished trial's record (no reward in ir-sim: ``team_return`` is nan).

        :param outcome: how it ended (:meth:`advance`)
        """
        return Trial(trial=self.trial, env_seed=self.seed, outcome=outcome, length=self.t, team_return=float("nan"),
                     min_separation=self.separation, interventions=self.interventions, moving_steps=self.moving_steps,
                     unverified=self.unverified)


def start_trial(path: Path, trial: int, seed: int, arrival_distance: float | None) -> IrsimTrial:
    """Build a trial's world in ir-sim and check it is the translated world of the same seed.

    :param path: the ir-sim world file
    :param trial: the trial's index
    :param seed: its seed
    :param arrival_distance: the robots' goal threshold (None: the file's)
    """
    scenario = seeded_scenario(path, seed, arrival_distance=arrival_distance)
    env = make_irsim_env(path, seed, arrival_distance)
    check_same_world(env, scenario, f"{path} (seed {seed})")
    return IrsimTrial(trial, int(seed), env, WorldBatch(scenario, 1), np.zeros(scenario.n_agents, dtype=bool),
                      _separation(env))


def run_irsim_trials(model: Any, cfg: TrainConfig, world_path: str | Path, seeds: Sequence[int],
                     arrival_distance: float | None = None, deterministic: bool = True,
                     n_parallel: int = 10) -> list[Trial]:
    """Play one episode per seed in ir-sim 2.12 with a run's controller (policy, then its screen).

    ``n_parallel`` ir-sim envs are stepped side by side with one policy call per step (what costs
    most), as :func:`gbsrl_sb3.run.evaluate.run_trials` steps the built-in worlds. Trials repeat
    exactly for the same ``n_parallel``; another one changes the policy's batch, hence its output
    in the last float bits (the outcomes and lengths stay the same: tests/test_irsim_eval.py).

    :param model: an SB3 model or policy (``predict``)
    :param cfg: its configuration (the screen)
    :param world_path: an ir-sim world file
    :param seeds: ``irsim.make`` seed of each trial; the same seed gives the same world as
        :func:`seeded_scenario` in the built-in env
    :param arrival_distance: the robots' ``goal_threshold`` (None: the file's)
    :param deterministic: act with the policy's mean action (else sample it)
    :param n_parallel: ir-sim envs stepped together
    :return: one record per trial, in seed order, as :func:`gbsrl_sb3.run.evaluate.run_trials` returns them
    """
    path = check_irsim_file(world_path)
    import_irsim()
    load_scenario(path, arrival_distance=arrival_distance)  # refuses what cannot be honoured; warns once
    pending = list(enumerate(int(s) for s in seeds))[::-1]
    active = [start_trial(path, *pending.pop(), arrival_distance) for _ in range(min(n_parallel, len(pending)))]
    if not active:
        return []
    world = coop_nav_v0.parallel_env(active[0].batch.config)  # every trial shares robot, LiDAR and layout
    act = make_controller(model, cfg, world, deterministic)
    stride = world.layout.n_max  # a trial in slot s holds the controller's slots s * stride + 0, 1, ...
    slots = list(range(len(active)))
    records: dict[int, Trial] = {}
    while active:
        index = np.concatenate([s * stride + np.arange(state.batch.n_agents) for s, state in zip(slots, active)])
        actions, intervened, unverified = act.step(np.concatenate([irsim_rows(state.env, state.batch)
                                                                   for state in active]), index)
        k, running, kept = 0, [], []
        for slot, state in zip(slots, active):
            n = state.batch.n_agents
            outcome = state.advance(actions[k : k + n], None if intervened is None else intervened[k : k + n],
                                    None if unverified is None else unverified[k : k + n])
            k += n
            if outcome is None:
                running.append(state)
                kept.append(slot)
                continue
            records[state.trial] = state.record(outcome)
            state.env.end(ending_time=0.0)
            if pending:
                running.append(start_trial(path, *pending.pop(), arrival_distance))
                kept.append(slot)
                act.reset(slot * stride + np.arange(stride))  # a new trial: its robots' liveness afresh
        active, slots = running, kept
    return [records[t] for t in range(len(seeds))]


__all__ = ["IrsimTrial", "check_irsim_file", "check_same_world", "import_irsim", "irsim_rows", "is_irsim_file",
           "make_irsim_env", "read_irsim", "run_irsim_trials", "seeded_env_fn", "seeded_scenario", "start_trial"]
