"""The evaluation protocol (``docs/evaluation.md``): fixed seeds shared by every method.

Trial k of every (configuration, arrival distance, N) resets its world with seed
``EVAL_SEED_BASE + k``, so all methods meet identical scenarios; the seeds lie far from the
training seeds (``seed .. seed + n_worlds``). The policy acts deterministically; a
configuration with a screen is evaluated with the same screen (its controller,
:func:`gbsrl_sb3.run.build.make_controller`).

A run is evaluated on its own scenario, or on another one (``scenario``), in this package's env
or in ir-sim 2.12 (``sim="irsim"``, :mod:`gbsrl_sb3.run.irsim_eval`), with the same seeds and
the same CSV columns. Both simulators' trials are :class:`gbsrl_sb3.store.records.Trial`
records, and a cell's figures are the metrics declared there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from envs.scenario import GUIDES, ScenarioConfig, load_scenario
from gbsrl_sb3.run.build import load_trained, make_controller, make_env_fn
from gbsrl_sb3.run.config import TrainConfig, read_run_config_file, validate
from gbsrl_sb3.run.irsim_eval import check_irsim_file, import_irsim, is_irsim_file, run_irsim_trials, seeded_env_fn
from gbsrl_sb3.run.monitor import count_interventions, intervention_rate
from gbsrl_sb3.run.scale import RULES, grown_world, with_layout
from gbsrl_sb3.store.models import checkpoint_path, checkpoints
from gbsrl_sb3.store.records import (
    AVG_STEPS,
    EPISODE_COLUMNS,
    EPISODES,
    EVAL_COLUMNS,
    INTERVENTION_RATE,
    MIN_SEPARATION,
    RATES,
    SUCCESS_RATE,
    UNVERIFIED_STEPS,
    Cell,
    Trial,
)
from gbsrl_sb3.store.rundir import (
    CONFIG_FILE,
    EVAL_FILE,
    GUIDE_VARIANT,
    NO_SCREEN,
    SCREEN_VARIANT,
    check_writable,
    write_csv,
)

EVAL_SEED_BASE = 1_000_000
"""Seed of trial 0; trial k uses EVAL_SEED_BASE + k."""
SIMS = ("builtin", "irsim")
"""Simulators of :func:`evaluate_run`: this package's env, or ir-sim 2.12 (:mod:`gbsrl_sb3.run.irsim_eval`)."""


@dataclass
class _Running:
    """A trial in progress in one env: its index and seed, its last observation, the screen's tallies."""

    trial: int
    seed: int
    obs: dict
    interventions: int = 0
    moving_steps: int = 0
    unverified: int = 0

    def count(self, intervened: np.ndarray, unverified: np.ndarray, arrived: np.ndarray) -> None:
        """Add one step's screened and unverified robot-steps (:func:`gbsrl_sb3.run.monitor.count_interventions`).

        :param intervened: ``[N]`` the screen changed the robot's action
        :param unverified: ``[N]`` the executed action's h < 0
        :param arrived: ``[N]`` the robot had arrived
        """
        hits, moving = count_interventions(intervened, arrived)
        self.interventions += int(hits)
        self.moving_steps += int(moving)
        self.unverified += int(count_interventions(unverified, arrived)[0])

    def record(self, info: dict) -> Trial:
        """The finished trial's record.

        :param info: the env's last info of a robot (``outcome``, ``episode_length``, ...)
        """
        return Trial(trial=self.trial, env_seed=self.seed, outcome=info["outcome"], length=info["episode_length"],
                     team_return=info["team_return"], min_separation=info["min_separation"],
                     interventions=self.interventions, moving_steps=self.moving_steps, unverified=self.unverified)


def _start(envs: list, i: int, pending: list[tuple[int, int]], env_of: Callable[[int], Any] | None) -> _Running:
    """Reset env ``i`` (built first with ``env_of``) for the next pending trial.

    :param envs: the envs stepped together
    :param i: the env to use
    :param pending: ``(trial, seed)`` still to play, the next one last
    :param env_of: builds a trial's env from its seed, or None
    :return: the trial, started
    """
    trial, seed = pending.pop()
    if env_of is not None:
        envs[i] = env_of(int(seed))
    obs, _ = envs[i].reset(seed=int(seed))
    return _Running(trial, int(seed), obs)


def run_trials(model: Any, cfg: TrainConfig, seeds: Sequence[int], n_parallel: int = 10, deterministic: bool = True,
               env_of: Callable[[int], Any] | None = None, on_trial: Callable[[int], None] | None = None,
               **env_overrides: Any) -> list[Trial]:
    """Play one episode per seed, ``n_parallel`` worlds at a time, one policy call per step.

    :param model: an SB3 model or policy (``predict``)
    :param cfg: its configuration (env and screen)
    :param seeds: reset seed of each trial
    :param n_parallel: worlds stepped together
    :param deterministic: act with the policy's mean action (else sample it, with SB3's global RNG)
    :param env_of: builds each trial's env from its seed, for worlds drawn once per seed (an
        ir-sim world's random groups: :func:`gbsrl_sb3.run.irsim_eval.seeded_env_fn`); every env
        must share robot, LiDAR and layout. None: the configuration's env, reset with the seed
    :param on_trial: called with the number of finished trials each time a trial ends (progress)
    :param env_overrides: scenario keys (``n_agents``, ``arrival_distance`` ...), without ``env_of``
    :return: one record per trial, in seed order
    """
    if env_of is not None and env_overrides:
        raise ValueError(f"run_trials: env_of builds the envs; scenario keys {sorted(env_overrides)} belong in it")
    slots = min(n_parallel, len(seeds))
    if env_of is None:
        env_fn = make_env_fn(cfg, **env_overrides)
        envs = [env_fn() for _ in range(slots)]
    else:
        envs = [None] * slots  # built per trial by _start
    screened = cfg.screen is not None
    pending = list(enumerate(seeds))[::-1]
    active = {i: _start(envs, i, pending, env_of) for i in range(len(envs))}  # env index -> trial
    results: dict[int, Trial] = {}
    act = make_controller(model, cfg, envs[0], deterministic)
    # env i's robots hold the controller's slots i * stride + 0, 1, ...; a world may hold more robots
    # than n_max slots of a row (rows of the K nearest robots, max_neighbours)
    stride = max(envs[0].layout.n_max, len(envs[0].possible_agents))
    while active:
        order = sorted(active)
        index = np.concatenate([i * stride + np.arange(len(envs[i].agents)) for i in order])
        actions, intervened, unverified = act.step(np.concatenate([np.stack(list(active[i].obs.values()))
                                                                   for i in order]), index)
        k = 0
        for i in order:
            env, state = envs[i], active[i]
            n = len(env.agents)
            if screened:
                state.count(intervened[k : k + n], unverified[k : k + n], env.arrived)
            state.obs, _, _, _, infos = env.step(dict(zip(env.agents, actions[k : k + n])))
            k += n
            if not env.agents:
                results[state.trial] = state.record(infos[env.possible_agents[0]])
                del active[i]
                if on_trial is not None:
                    on_trial(len(results))
                if pending:
                    active[i] = _start(envs, i, pending, env_of)
                    act.reset(i * stride + np.arange(stride))  # a new trial: its robots' liveness afresh
    return [results[t] for t in range(len(seeds))]


def play_episode(env: Any, controller: Any, seed: int, on_step: Callable[[Any, Any], None] | None = None) -> dict:
    """One episode of one world (a parallel env) played by a controller, for scripts that look at every
    step (:func:`run_trials` steps several worlds together and keeps only each trial's record).

    :param env: a PettingZoo parallel env of this package (``envs.coop_nav_v0.parallel_env``)
    :param controller: a :class:`gbsrl_sb3.run.build.Controller` (its liveness state is reset here)
    :param seed: the episode's seed (the protocol's trial k: ``EVAL_SEED_BASE + k``)
    :param on_step: called as ``on_step(env, screened)`` at every step before the env steps, with the
        :class:`gbsrl_sb3.run.build.Screened` actions it will execute
    :return: the last step's info dict of robot 0 (``outcome``, ``episode_length``, ...)
    """
    obs, _ = env.reset(seed=seed)
    controller.reset()
    index = np.arange(len(env.possible_agents))
    infos: dict = {}
    while env.agents:
        step = controller.step(np.stack(list(obs.values())), index)
        if on_step is not None:
            on_step(env, step)
        obs, _, _, _, infos = env.step(dict(zip(env.agents, step.actions)))
    return infos[env.possible_agents[0]]


def summarise(trials: Sequence[Trial], screened: bool) -> dict[str, float]:
    """A cell's figures: its number of trials, then every metric of :data:`gbsrl_sb3.store.records.METRICS`.

    :param trials: the cell's trials
    :param screened: whether a screen ran (else the intervention rate is nan)
    :return: the figures by ``eval.csv`` column, in its order
    """
    outcomes = np.array([t.outcome for t in trials])
    lengths = np.array([t.length for t in trials], dtype=float)
    ok = outcomes == SUCCESS_RATE.outcome
    nan = float("nan")
    return {
        EPISODES: len(trials),
        **{m.column: float((outcomes == m.outcome).mean()) for m in RATES},
        AVG_STEPS.column: float(lengths[ok].mean()) if ok.any() else float("nan"),
        MIN_SEPARATION.column: float(np.mean([t.min_separation for t in trials])),  # nan for N = 1
        INTERVENTION_RATE.column: intervention_rate(sum(t.interventions for t in trials),
                                                    sum(t.moving_steps for t in trials)) if screened else nan,
        UNVERIFIED_STEPS.column: sum(t.unverified for t in trials) if screened else nan,
    }


def resolve_checkpoint(run_dir: str | Path, checkpoint: str | int) -> Path:
    """The model file meant by ``--checkpoint``: a path, or a timestep count of the run's checkpoints.

    :param run_dir: the run dir
    :param checkpoint: ``checkpoints/model_400000.zip``, any path, or ``400000``
    :return: the file
    """
    text = str(checkpoint)
    if text.isdigit():
        path = checkpoint_path(run_dir, int(text))
        if not path.is_file():
            have = ", ".join(str(t) for t, _ in checkpoints(run_dir)) or "none"
            raise FileNotFoundError(f"--checkpoint {text}: {path} does not exist (checkpoints at: {have})")
        return path
    path = Path(text)
    if not path.is_file():
        raise FileNotFoundError(f"--checkpoint: {path}: no such file")
    return path


def eval_config(cfg: TrainConfig, scenario: str | Path | None) -> TrainConfig:
    """The run's configuration evaluated on ``scenario`` instead of its own.

    The scenario is taken as its file gives it: the run's other ``env`` keys were meant for its
    own scenario and are not applied (the evaluation sets ``n_agents`` and the arrival distance).

    :param cfg: the run's configuration
    :param scenario: a scenario name or YAML path (ir-sim worlds too), or None: the run's own
    """
    return cfg if scenario is None else dataclasses.replace(cfg, env={"scenario": str(scenario)})


def own_evaluation(cfg: TrainConfig) -> str | None:
    """The scenario a run's own evaluation (no ``--scenario``) plays: its training scenario's
    ``evaluate_on`` (a training mixture that reweights the suite names the suite), else None: the
    training scenario itself.

    :param cfg: the run's configuration
    """
    return world_config(cfg).evaluate_on


def world_config(cfg: TrainConfig, **overrides: Any) -> ScenarioConfig:
    """The scenario that :func:`gbsrl_sb3.run.build.make_env_fn` builds its env of, without building it.

    :param cfg: the configuration
    :param overrides: scenario keys that win
    """
    kwargs = {**cfg.env, **overrides}
    return load_scenario(kwargs.pop("scenario"), **kwargs)


def training_world(run_dir: str | Path) -> ScenarioConfig:
    """A run's training world, from its ``config.yml`` (its slot count ``n_max``, whether its
    episodes drew their robot count ``n_agents_choices``, ...).

    :param run_dir: a run dir written by ``gbsrl train``
    """
    return world_config(read_run_config_file(Path(run_dir) / CONFIG_FILE))


def trained_slot_order(train: ScenarioConfig, overrides: dict[str, Any]) -> dict[str, Any]:
    """The training rows' slot order, for a cell on another scenario: the order of the slots is part
    of what a policy reads, as their number is (rows of ``max_neighbours`` are nearest first anyway).

    :param train: the run's training world
    :param overrides: the cell's scenario overrides
    :return: ``{"slot_order": ...}`` where it is not the default index order, else nothing
    """
    if train.slot_order == "index" or (train.slot_order == "shuffled" and overrides.get("max_neighbours")):
        return {}
    return {"slot_order": train.slot_order}


def _base_world(cfg: TrainConfig, train: ScenarioConfig, scenario: str | Path | None) -> tuple[ScenarioConfig, bool]:
    """The evaluation's world at its default robot count, and whether its layout fixes the count.

    :param cfg: the evaluation's configuration (:func:`eval_config`)
    :param train: the run's training world
    :param scenario: the ``--scenario`` argument (None: the run's own)
    :return: the world as its file gives it (its own N: ``dense`` and ``circle`` hold 8 robots, so a
        policy trained with 4 meets 8 there, as the generalisation matrix asks), and whether a
        ``fixed`` layout places its own robots (then no other N is possible)
    """
    if scenario is None:
        return train, False
    own = world_config(cfg)
    return own, own.layout == "fixed"


def _cell_overrides(base: ScenarioConfig, fixed: bool, n: int, scale_world: bool | None, where: str,
                    rule: str = "density") -> dict[str, Any]:
    """Scenario overrides of the N-robot cells (see :func:`evaluate_run`'s ``scale_world``).

    :param base: the evaluation's world at its default N
    :param fixed: its layout places its own robots
    :param n: the robot count asked for
    :param scale_world: grow the world with N (None: only beyond ``n_max``)
    :param where: the scenario, for messages
    :param rule: how a grown world is grown (:func:`gbsrl_sb3.run.scale.grown_world`)
    """
    if fixed:
        if n != base.n_agents:
            raise ValueError(f"--n-agents: {where} places {base.n_agents} robots (a fixed layout), got {n}")
        return {}
    grow = n > base.n_agents and (scale_world if scale_world is not None else n > base.n_max)
    cell = grown_world(base, n, rule) if grow else {"n_agents": n}
    return {**cell, "n_agents_choices": []} if base.n_agents_choices else cell  # a cell has N robots in every trial


def _check_sim(sim: str, scenario: str | Path | None) -> Path | None:
    """Validate ``sim`` / ``scenario``; the ir-sim world file the trials draw per seed, if any.

    :param sim: ``builtin`` or ``irsim``
    :param scenario: the ``--scenario`` argument
    :return: the scenario's path when it is an ir-sim world (always with ``irsim``), else None
    """
    if sim not in SIMS:
        raise ValueError(f"--sim: {sim!r} is not one of {list(SIMS)}")
    if sim == "irsim":
        path = check_irsim_file(scenario)
        import_irsim()  # fail before the model is loaded
        return path
    return Path(scenario) if is_irsim_file(scenario) else None


def cell_trials(actor: Any, cfg: TrainConfig, sim: str, irsim_path: Path | None, seeds: list[int], n_parallel: int,
                arrival: float, overrides: dict[str, Any], on_trial: Callable[[int], None] | None = None) -> list[Trial]:
    """The trials of one (N, arrival distance) cell in the chosen simulator.

    :param actor: the model or rebuilt policy
    :param cfg: the evaluation's configuration
    :param sim: ``builtin`` or ``irsim``
    :param irsim_path: an ir-sim world (its random groups drawn with each trial's seed), or None
    :param seeds: the trial seeds
    :param n_parallel: worlds stepped together
    :param arrival: the arrival distance (ir-sim: every robot's ``goal_threshold``)
    :param overrides: scenario keys of the cell
    :param on_trial: called with the number of finished trials (built-in env only)
    """
    if sim == "irsim":
        return run_irsim_trials(actor, cfg, irsim_path, seeds, arrival_distance=arrival, n_parallel=n_parallel)
    if irsim_path is not None:
        return run_trials(actor, cfg, seeds, n_parallel, env_of=seeded_env_fn(irsim_path, arrival_distance=arrival),
                          on_trial=on_trial)
    # a cell has one arrival distance: a run trained on several (arrival_distances) is evaluated at each
    return run_trials(actor, cfg, seeds, n_parallel, on_trial=on_trial, arrival_distance=arrival, arrival_distances=[],
                      **overrides)


def _actor_for(model: Any, world: ScenarioConfig, train: ScenarioConfig, scenario: str | Path | None) -> Any:
    """The policy that reads ``world``'s observations: the model, or its policy rebuilt for a larger layout.

    :param model: the run's model
    :param world: the cell's world
    :param train: the run's training world
    :param scenario: the ``--scenario`` argument, for messages
    :raises ValueError: when the world's LiDAR has another number of beams than the policy reads
    """
    if world.lidar.n_beams != train.lidar.n_beams:
        raise ValueError(f"--scenario {scenario}: its LiDAR has {world.lidar.n_beams} beams, the run's policy "
                         f"reads {train.lidar.n_beams}")
    if world.obs_layout != train.obs_layout:  # more slots, or nearest rows (one block more)
        return with_layout(model.policy, world.obs_layout)
    return model


class CellSetup(NamedTuple):
    """What one robot count of an evaluation plays: the cell's world, its scenario overrides, the actor."""

    world: ScenarioConfig
    """The cell's world (its N, size, time limit and rows)."""
    overrides: dict[str, Any]
    """The scenario keys that make it from the evaluated scenario (``n_agents``, a grown world, the slot order)."""
    actor: Any
    """The model, or its policy rebuilt for the world's layout (:func:`gbsrl_sb3.run.scale.with_layout`)."""


def cell_setup(model: Any, cfg: TrainConfig, evaluated: TrainConfig, scenario: str | Path | None, n: int | None = None,
               scale_world: bool | None = None, rule: str = "density") -> CellSetup:
    """The world, overrides and actor of the ``n``-robot cells of an evaluation, as :func:`evaluate_run`
    plays them (also for scripts that play the protocol's trials with their own tallies).

    :param model: the run's model
    :param cfg: the run's configuration (its training world)
    :param evaluated: the evaluation's configuration (:func:`eval_config`: the world the cells grow from)
    :param scenario: the scenario evaluated on (None: the run's own)
    :param n: the robot count (None: the scenario's own, or the training N)
    :param scale_world: grow the world with N (None: only beyond ``n_max``), see :func:`evaluate_run`
    :param rule: how a grown world grows (:data:`gbsrl_sb3.run.scale.RULES`)
    :return: the cell's world, its overrides (for :func:`cell_trials`) and the actor that reads its rows
    """
    train = world_config(cfg)
    base, fixed = _base_world(evaluated, train, scenario)
    n = base.n_agents if n is None else int(n)
    overrides = _cell_overrides(base, fixed, n, scale_world, str(scenario or cfg.env["scenario"]), rule)
    overrides |= trained_slot_order(train, overrides)
    world = world_config(evaluated, **overrides)
    return CellSetup(world, overrides, _actor_for(model, world, train, scenario))


def screen_variant(overrides: dict[str, Any]) -> str:
    """The file-name part of an evaluation with screen overrides: ``screen-liveness-escape`` ("" without)."""
    text = "-".join(f"{key}-{value}" for key, value in overrides.items())
    return f"{SCREEN_VARIANT}{''.join(c if c.isalnum() or c in '-.' else '-' for c in text)}" if overrides else ""


def default_out(run_dir: Path, model_path: Path | None, sim: str, scenario: str | Path | None,
                screened: bool = True, screen_overrides: dict[str, Any] | None = None, guide: str = "none") -> Path:
    """``eval.csv`` in the run dir, or ``eval_<checkpoint>_irsim_<scenario>_noscreen.csv`` with the parts
    that apply (``_screen-<key>-<value>`` with screen overrides, ``_guide-map`` with the guide), so that no
    evaluation on another model, simulator, scenario, without the run's screen or with another one, or
    with the guide overwrites the run's own ``eval.csv``.

    :param run_dir: the run dir
    :param model_path: a checkpoint, or None for the final model
    :param sim: the simulator
    :param scenario: the ``--scenario`` argument, or None
    :param screened: False for the policy alone, evaluated without the run's screen
    :param screen_overrides: screen keys that replace the run's (:func:`screen_variant`)
    :param guide: the rows' goals (:data:`envs.scenario.GUIDES`)
    """
    parts = [model_path.stem if model_path is not None else "", "irsim" if sim == "irsim" else "",
             Path(str(scenario)).stem if scenario is not None else "", "" if screened else NO_SCREEN,
             screen_variant(screen_overrides or {}), "" if guide == "none" else f"{GUIDE_VARIANT}{guide}"]
    name = Path(EVAL_FILE)
    return run_dir / (name.stem + "".join(f"_{p}" for p in parts if p) + name.suffix)


def evaluate_run(run_dir: str | Path, episodes: int = 100, arrivals: Iterable[float] = (1.0, 0.8, 0.3),
                 n_agents: Iterable[int] | None = None, out: str | Path | None = None, n_parallel: int = 10,
                 checkpoint: str | int | None = None, progress: Callable[[dict], None] | None = None,
                 scale_world: bool | None = None, sim: str = "builtin", scenario: str | Path | None = None,
                 trust: bool = False, screen: bool = True,
                 trial_progress: Callable[[int, int], None] | None = None,
                 screen_overrides: dict[str, Any] | None = None, zero_shot_rule: str = "density",
                 guide: str = "none") -> list[dict]:
    """The evaluation protocol on a finished run: every (N, arrival distance) pair over the
    same ``episodes`` seeds. Writes ``eval.csv`` and ``eval_episodes.csv`` (one row per trial).

    :param run_dir: a dir written by ``gbsrl train``
    :param episodes: trials per (N, arrival distance)
    :param arrivals: arrival distances in metres
    :param n_agents: robot counts (default: the training N; with ``scenario``, that scenario's
        own N); beyond the training ``n_max`` the policy is rebuilt for a larger layout
        with the same weights (:func:`gbsrl_sb3.run.scale.with_layout`)
    :param out: where to write ``eval.csv`` (default: in the run dir, see :func:`default_out`:
        ``eval_<checkpoint>.csv`` for a checkpoint, ``_irsim`` and ``_<scenario>`` added for
        another simulator or scenario, so the final model's own evaluation is never overwritten)
    :param n_parallel: worlds stepped together (ir-sim envs too)
    :param checkpoint: evaluate this checkpoint instead of the final model (see :func:`resolve_checkpoint`)
    :param progress: called with each row as soon as its cell is done
    :param scale_world: grow the world with N at the density of the evaluation's world
        (:func:`gbsrl_sb3.run.scale.grown_world`) for every N above its N; None (default):
        only for N above its ``n_max`` (N up to ``n_max`` meets the training world, as in Table II)
    :param sim: ``builtin`` (this package's env) or ``irsim`` (ir-sim 2.12 drives the robots,
        :mod:`gbsrl_sb3.run.irsim_eval`; needs ``scenario``, an ir-sim world file)
    :param scenario: evaluate on this scenario (a name or YAML path, ir-sim worlds included)
        instead of the run's own (None: the run's own, or the one its scenario names as
        ``evaluate_on``, :func:`own_evaluation`; either way into ``eval.csv``). An ir-sim world's
        random groups are drawn with each trial's seed, as ``irsim.make(path, seed=seed)`` draws
        them, so both simulators meet the same worlds
    :param trust: let SB3 unpickle what the model file holds beyond what ``config.yml`` rebuilds
        (:func:`gbsrl_sb3.run.build.load_model`); only for a file you made yourself
    :param screen: False evaluates the policy alone, without the run's screen: the safety it has
        learned (its collision rate), written to ``eval_noscreen.csv`` by default
    :param trial_progress: called with (trials finished, trials) of the running cell each time one
        of its trials ends, for progress within a cell (built-in env only; ir-sim cells report
        through ``progress`` alone)
    :param screen_overrides: screen keys (:class:`gbsrl_sb3.safety.cblf.CBLFConfig`) that replace
        the run's at evaluation, e.g. ``{"liveness": "escape"}``: deploy a policy with another
        screen than it was trained with (written to ``eval_screen-liveness-escape.csv`` by default)
    :param zero_shot_rule: how a world grows with N (:data:`gbsrl_sb3.run.scale.RULES`): ``density``
        (the default: sides by sqrt(N / N_train), obstacles by N / N_train), ``task`` (also every
        robot's training trip, the time limit of the longest trip, the rows of the ``n_max - 1``
        nearest robots: a policy of any actor then acts at any N) or ``task_world`` (``task`` with
        the time limit grown with the world's side); every row says which (``rule``, ``t_max``,
        ``max_neighbours``)
    :param guide: ``map``: every robot's row holds a waypoint of its shortest path on the map where the
        static obstacles hide its goal (:mod:`envs.guide`; built-in worlds only); ``none`` (default): its
        goal. Every row says which (``guide``); written to ``eval_guide-map.csv`` by default
    :return: the rows of ``eval.csv`` (``width`` / ``height``: the world's size)
    :raises PermissionError: before any trial, when the output files cannot be written
    """
    if episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {episodes}")
    if zero_shot_rule not in RULES:
        raise ValueError(f"--zero-shot-rule: {zero_shot_rule!r} is not one of {list(RULES)}")
    irsim_path = _check_sim(sim, scenario)
    if guide not in GUIDES:
        raise ValueError(f"--guide: {guide!r} is not one of {list(GUIDES)}")
    if guide != "none" and (sim == "irsim" or irsim_path is not None):
        raise ValueError(f"--guide: the map-based guide reads the built-in env's worlds; {scenario} is an ir-sim world")
    run_dir = Path(run_dir)
    model_path = resolve_checkpoint(run_dir, checkpoint) if checkpoint is not None else None
    cfg, model = load_trained(run_dir, model_path, trust)
    if not screen and cfg.screen is None:
        raise ValueError(f"--no-screen: {run_dir} was trained without a screen; its eval.csv is already the policy alone")
    if screen_overrides:
        if not screen or cfg.screen is None:
            raise ValueError(f"--screen-set: {run_dir} is evaluated without a screen (--no-screen, or trained without "
                             "one); there is no screen to change")
        cfg = dataclasses.replace(cfg, screen={**cfg.screen, **screen_overrides})
        validate(cfg, "--screen-set")
    out = Path(out) if out is not None else default_out(run_dir, model_path, sim, scenario, screen, screen_overrides,
                                                        guide)
    episodes_out = out.with_name(f"{out.stem}_episodes.csv")  # eval.csv -> eval_episodes.csv
    check_writable(out, episodes_out)  # before the protocol's minutes, not after
    scenario = scenario if scenario is not None else own_evaluation(cfg)  # eval.csv keeps its name
    evaluated = eval_config(cfg if screen else dataclasses.replace(cfg, screen=None), scenario)
    seeds = [EVAL_SEED_BASE + k for k in range(episodes)]
    label = Path(str(scenario or cfg.env["scenario"])).stem  # the scenario column
    rows, trials_out = [], []
    for n in list(n_agents) if n_agents else [None]:
        world, overrides, actor = cell_setup(model, cfg, evaluated, scenario, n, scale_world, zero_shot_rule)
        if guide != "none":
            overrides = {**overrides, "guide": guide}
        for arrival in arrivals:
            on_trial = None if trial_progress is None else (lambda done: trial_progress(done, len(seeds)))
            trials = cell_trials(actor, evaluated, sim, irsim_path, seeds, n_parallel, float(arrival), overrides,
                                 on_trial)
            cell = Cell(cfg.name, cfg.seed, world.n_agents, float(arrival), world.width, world.height, label,
                        zero_shot_rule if "width" in overrides else "", world.t_max, world.max_neighbours, guide)
            rows.append(cell.row(summarise(trials, evaluated.screen is not None)))
            trials_out += [cell.row(trial) for trial in trials]
            if progress is not None:
                progress(rows[-1])
    write_csv(out, rows, EVAL_COLUMNS)
    write_csv(episodes_out, trials_out, EPISODE_COLUMNS)
    return rows
