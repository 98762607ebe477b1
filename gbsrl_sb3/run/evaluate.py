"""The evaluation protocol (``docs/evaluation.md``): fixed seeds shared by every method.

Trial k of every (configuration, arrival distance, N) resets its world with seed
``EVAL_SEED_BASE + k``, so all methods meet identical scenarios; the seeds lie far from the
training seeds (``seed .. seed + n_worlds``). The policy acts deterministically; a
configuration with a screen is evaluated with the same screen (its controller,
:func:`gbsrl_sb3.run.build.make_controller`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gbsrl_sb3.layout import ObsLayout
from gbsrl_sb3.run.build import load_trained, make_controller, make_env_fn
from gbsrl_sb3.run.config import TrainConfig
from gbsrl_sb3.run.monitor import count_interventions, intervention_rate
from gbsrl_sb3.run.rundir import EPISODE_COLUMNS, EVAL_COLUMNS, EVAL_FILE, checkpoint_path, checkpoints, write_csv
from gbsrl_sb3.run.scale import grown_world, with_layout

EVAL_SEED_BASE = 1_000_000
"""Seed of trial 0; trial k uses EVAL_SEED_BASE + k."""


def run_trials(model: Any, cfg: TrainConfig, seeds: Sequence[int], n_parallel: int = 10, deterministic: bool = True,
               **env_overrides: Any) -> list[dict]:
    """Play one episode per seed, ``n_parallel`` worlds at a time, one policy call per step.

    :param model: an SB3 model or policy (``predict``)
    :param cfg: its configuration (env and screen)
    :param seeds: reset seed of each trial
    :param n_parallel: worlds stepped together
    :param deterministic: act with the policy's mean action (else sample it, with SB3's global RNG)
    :param env_overrides: scenario keys (``n_agents``, ``arrival_distance`` ...)
    :return: one record per trial, in seed order
    """
    env_fn = make_env_fn(cfg, **env_overrides)
    envs = [env_fn() for _ in range(min(n_parallel, len(seeds)))]
    act = make_controller(model, cfg, envs[0], deterministic)
    screened = cfg.screen is not None
    pending = list(enumerate(seeds))[::-1]
    active: dict[int, dict] = {}  # env index -> trial state
    results: dict[int, dict] = {}

    def start(i: int) -> None:
        trial, seed = pending.pop()
        obs, _ = envs[i].reset(seed=int(seed))
        active[i] = {"trial": trial, "seed": int(seed), "obs": obs, "interventions": 0, "moving_steps": 0}

    for i in range(len(envs)):
        start(i)
    while active:
        order = sorted(active)
        rows = np.concatenate([np.stack(list(active[i]["obs"].values())) for i in order])
        actions, intervened = act(rows)
        k = 0
        for i in order:
            env, state = envs[i], active[i]
            n = len(env.agents)
            if screened:
                hits, moving = count_interventions(intervened[k : k + n], env.arrived)
                state["interventions"] += int(hits)
                state["moving_steps"] += int(moving)
            obs, _, _, _, infos = env.step(dict(zip(env.agents, actions[k : k + n])))
            k += n
            state["obs"] = obs
            if not env.agents:
                last = infos[env.possible_agents[0]]
                results[state["trial"]] = {"env_seed": state["seed"], "trial": state["trial"], "outcome": last["outcome"],
                                           "length": last["episode_length"], "team_return": last["team_return"],
                                           "min_separation": last["min_separation"], "interventions": state["interventions"],
                                           "moving_steps": state["moving_steps"]}
                del active[i]
                if pending:
                    start(i)
    return [results[t] for t in range(len(seeds))]


def summarise(trials: list[dict], screened: bool) -> dict[str, float]:
    """Rates and means of a list of trial records (see ``EVAL_COLUMNS``)."""
    outcomes = np.array([t["outcome"] for t in trials])
    lengths = np.array([t["length"] for t in trials], dtype=float)
    ok = outcomes == "success"
    return {
        "episodes": len(trials),
        "success_rate": float(ok.mean()),
        "collision_rate": float((outcomes == "collision").mean()),
        "timeout_rate": float((outcomes == "timeout").mean()),
        "avg_steps": float(lengths[ok].mean()) if ok.any() else float("nan"),
        "min_separation": float(np.mean([t["min_separation"] for t in trials])),  # nan for N = 1
        "intervention_rate": intervention_rate(sum(t["interventions"] for t in trials), sum(t["moving_steps"] for t in trials))
        if screened else float("nan"),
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


def evaluate_run(run_dir: str | Path, episodes: int = 100, arrivals: Iterable[float] = (1.0, 0.8, 0.3),
                 n_agents: Iterable[int] | None = None, out: str | Path | None = None, n_parallel: int = 10,
                 checkpoint: str | int | None = None, progress: Callable[[dict], None] | None = None,
                 scale_world: bool | None = None) -> list[dict]:
    """The evaluation protocol on a finished run: every (N, arrival distance) pair over the
    same ``episodes`` seeds. Writes ``eval.csv`` and ``eval_episodes.csv`` (one row per trial).

    :param run_dir: a dir written by ``gbsrl train``
    :param episodes: trials per (N, arrival distance)
    :param arrivals: arrival distances in metres
    :param n_agents: robot counts (default: the training N); beyond the training ``n_max`` the
        policy is rebuilt for a larger layout with the same weights (:func:`gbsrl_sb3.run.scale.with_layout`)
    :param out: where to write ``eval.csv`` (default: in the run dir; ``eval_<checkpoint>.csv``
        for a checkpoint, so the final model's evaluation is never overwritten by a checkpoint's)
    :param n_parallel: worlds stepped together
    :param checkpoint: evaluate this checkpoint instead of the final model (see :func:`resolve_checkpoint`)
    :param progress: called with each row as soon as its cell is done
    :param scale_world: grow the world with N at the training density
        (:func:`gbsrl_sb3.run.scale.grown_world`) for every N above the training N; None (default):
        only for N above the training ``n_max`` (N up to ``n_max`` meets the training world, as in Table II)
    :return: the rows of ``eval.csv`` (``width`` / ``height``: the world's size)
    """
    if episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {episodes}")
    run_dir = Path(run_dir)
    model_path = resolve_checkpoint(run_dir, checkpoint) if checkpoint is not None else None
    cfg, model = load_trained(run_dir, model_path)
    train = make_env_fn(cfg)().config
    seeds = [EVAL_SEED_BASE + k for k in range(episodes)]
    rows, trials_out = [], []
    for n in list(n_agents) if n_agents else [train.n_agents]:
        n = int(n)
        grow = n > train.n_agents and (scale_world if scale_world is not None else n > train.n_max)
        overrides = grown_world(train, n) if grow else {"n_agents": n}
        world = make_env_fn(cfg, **overrides)().config
        actor = model
        if world.n_max != train.n_max:
            actor = with_layout(model.policy, ObsLayout(world.n_max, world.lidar.n_beams))
        for arrival in arrivals:
            trials = run_trials(actor, cfg, seeds, n_parallel, arrival_distance=float(arrival), **overrides)
            head = {"config": cfg.name, "seed": cfg.seed, "n_agents": n, "arrival_distance": float(arrival)}
            size = {"width": world.width, "height": world.height}
            rows.append({**head, **summarise(trials, cfg.screen is not None), **size})
            trials_out += [{**head, **t, **size} for t in trials]
            if progress is not None:
                progress(rows[-1])
    if out is None:
        out = run_dir / (EVAL_FILE if model_path is None else f"eval_{model_path.stem}.csv")
    out = Path(out)
    write_csv(out, rows, EVAL_COLUMNS)
    write_csv(out.with_name(f"{out.stem}_episodes.csv"), trials_out, EPISODE_COLUMNS)  # eval.csv -> eval_episodes.csv
    return rows
