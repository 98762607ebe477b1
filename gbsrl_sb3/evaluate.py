"""The evaluation protocol (DESIGN.md): fixed seeds shared by every method.

Trial k of every (configuration, arrival distance, N) resets its world with seed
``EVAL_SEED_BASE + k``, so all methods meet identical scenarios; the seeds lie far from the
training seeds (``seed .. seed + n_envs``). The policy acts deterministically; a
configuration with a screen is evaluated with the same screen.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gbsrl_sb3.config import TrainConfig, import_path
from gbsrl_sb3.dataclass_io import from_dict, read_yaml_mapping
from gbsrl_sb3.results import write_csv
from gbsrl_sb3.train import make_env_fn, screen_config

EVAL_SEED_BASE = 1_000_000
"""Seed of trial 0; trial k uses EVAL_SEED_BASE + k."""
EVAL_COLUMNS = ("config", "seed", "n_agents", "arrival_distance", "episodes", "success_rate", "collision_rate",
                "timeout_rate", "avg_steps", "min_separation", "intervention_rate")
"""Columns of ``eval.csv``: rates are fractions of the trials, ``avg_steps`` is the mean length
of the successful trials, ``min_separation`` the mean over trials of the smallest centre distance
between two robots, ``intervention_rate`` the share of steps of robots not yet arrived whose
action the screen changed (nan without a screen)."""
EPISODE_COLUMNS = ("config", "seed", "n_agents", "arrival_distance", "trial", "env_seed", "outcome", "length",
                   "team_return", "min_separation", "interventions", "moving_steps")


def load_run(run_dir: str | Path) -> tuple[TrainConfig, Any]:
    """The configuration and the final model of a run dir.

    :param run_dir: a dir written by ``gbsrl train``
    :return: (config, model)
    """
    run_dir = Path(run_dir)
    for name in ("config.yml", "model.zip"):
        if not (run_dir / name).is_file():
            raise FileNotFoundError(f"{run_dir}: no {name}; is this a finished `gbsrl train` run dir?")
    cfg = from_dict(TrainConfig, read_yaml_mapping(run_dir / "config.yml"), where=str(run_dir / "config.yml"))
    model = import_path(cfg.algo, "algo").load(run_dir / "model.zip", device="cpu")
    return cfg, model


def make_actor(model: Any, cfg: TrainConfig, probe: Any, deterministic: bool = True):
    """The deployed controller of a run: the policy, then the configuration's screen.

    :param model: an SB3 model
    :param cfg: its configuration
    :param probe: one world of the env (for the screen's specs)
    :param deterministic: act with the policy's mean action (else sample it)
    :return: ``act(rows) -> (executed actions [R, 2], intervened [R] or None)``
    """
    screen_cfg = screen_config(cfg, probe)
    if screen_cfg is None:
        return lambda rows: (model.predict(rows, deterministic=deterministic)[0], None)
    from gbsrl_sb3.wrappers import coop_nav_defaults, screen_rows

    scan_fn, to_unicycle, from_unicycle = coop_nav_defaults(probe.layout, probe.robot, probe.lidar)

    def act(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        actions = model.predict(rows, deterministic=deterministic)[0]
        executed, intervened, _ = screen_rows(actions, scan_fn(rows, None), screen_cfg, to_unicycle, from_unicycle)
        return executed, intervened

    return act


def run_trials(model: Any, cfg: TrainConfig, seeds: Sequence[int], n_parallel: int = 10, deterministic: bool = True,
               **env_overrides: Any) -> list[dict]:
    """Play one episode per seed, ``n_parallel`` worlds at a time, one policy call per step.

    :param model: an SB3 model (``predict``)
    :param cfg: its configuration (env and screen)
    :param seeds: reset seed of each trial
    :param n_parallel: worlds stepped together
    :param deterministic: act with the policy's mean action (else sample it, with SB3's global RNG)
    :param env_overrides: scenario keys (``n_agents``, ``arrival_distance`` ...)
    :return: one record per trial, in seed order
    """
    env_fn = make_env_fn(cfg, **env_overrides)
    envs = [env_fn() for _ in range(min(n_parallel, len(seeds)))]
    act = make_actor(model, cfg, envs[0], deterministic)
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
                moving = ~env.arrived
                state["interventions"] += int((intervened[k : k + n] & moving).sum())
                state["moving_steps"] += int(moving.sum())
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
        "intervention_rate": float(sum(t["interventions"] for t in trials) / max(1, sum(t["moving_steps"] for t in trials)))
        if screened else float("nan"),
    }


def evaluate_run(run_dir: str | Path, episodes: int = 100, arrivals: Iterable[float] = (1.0, 0.8, 0.3),
                 n_agents: Iterable[int] | None = None, out: str | Path | None = None, n_parallel: int = 10) -> list[dict]:
    """The evaluation protocol on a finished run: every (N, arrival distance) pair over the
    same ``episodes`` seeds. Writes ``eval.csv`` and ``eval_episodes.csv`` (one row per trial).

    :param run_dir: a dir written by ``gbsrl train``
    :param episodes: trials per (N, arrival distance)
    :param arrivals: arrival distances in metres
    :param n_agents: robot counts (default: the training N)
    :param out: where to write ``eval.csv`` (default: in the run dir)
    :param n_parallel: worlds stepped together
    :return: the rows of ``eval.csv``
    """
    if episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {episodes}")
    run_dir = Path(run_dir)
    cfg, model = load_run(run_dir)
    train_n = int(make_env_fn(cfg)().config.n_agents)
    seeds = [EVAL_SEED_BASE + k for k in range(episodes)]
    rows, trials_out = [], []
    for n in list(n_agents) if n_agents else [train_n]:
        for arrival in arrivals:
            trials = run_trials(model, cfg, seeds, n_parallel, n_agents=int(n), arrival_distance=float(arrival))
            head = {"config": cfg.name, "seed": cfg.seed, "n_agents": int(n), "arrival_distance": float(arrival)}
            rows.append({**head, **summarise(trials, cfg.screen is not None)})
            trials_out += [{**head, **t} for t in trials]
    out = Path(out) if out else run_dir / "eval.csv"
    write_csv(out, rows, EVAL_COLUMNS)
    write_csv(out.with_name(out.stem + "_episodes.csv"), trials_out, EPISODE_COLUMNS)
    return rows
