"""Table II beyond the training ``n_max``: success where each config's actor can act, and
"cannot run" where it cannot.

Reads every run's evaluation beyond n_max on one scenario, ``eval_<scenario>_beyond.csv`` (written by
``gbsrl evaluate RUN --scenario random --n-agents 4 8 12 16 32 -o RUN/eval_random_beyond.csv``) at
one arrival distance, and gives one
row per (config, N) for every N that any config was evaluated at: the mean over seeds with its
95% stratified-bootstrap interval (:func:`gbsrl_sb3.report.stats.seed_estimates`) of the
success, collision and timeout rates and of the steps of the successful episodes. A config whose
actor's weights depend on the slot count (:data:`SLOT_BOUND_ACTORS`: the MLP actor reads the
flattened slots) has ``status`` ``cannot run`` at every N above its training ``n_max`` instead
of a cell that silently vanishes; an N it could run but was not evaluated at is ``not evaluated``.

A world grown by another rule than ``density`` (``gbsrl evaluate --zero-shot-rule task``: the rows of
the K nearest robots, with which an MLP actor acts at any N) has its own file and table:
``eval_<scenario>_<rule>_beyond.csv`` into ``beyond_nmax_<rule>.csv`` / ``.md``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.report.stats import BOOTSTRAP_REPS, BOOTSTRAP_SEED, MISSING, seed_estimates
from gbsrl_sb3.store.runconfig import read_run_config, unique_run_dirs
from gbsrl_sb3.store.rundir import BEYOND, read_eval_file

SLOT_BOUND_ACTORS = ("mlp",)
"""Actors (``policy_kwargs.actor``) whose weights depend on ``n_max``: they cannot act on more slots."""
FIGURES = ("success_rate", "collision_rate", "timeout_rate", "avg_steps")
"""The eval.csv columns of the table, in order."""
COLUMNS = ["config", "scenario", "rule", "n_agents", "arrival_distance", "n_seeds", "status"] + [
    f"{f}{s}" for f in FIGURES for s in ("", "_lo", "_hi")]
"""Columns of ``beyond_nmax.csv``."""
FILES = {"csv": "beyond_nmax.csv", "markdown": "beyond_nmax.md"}
"""What :func:`build_beyond` writes into the output folder (``beyond_nmax_<rule>.*`` for another rule)."""


def beyond_file(scenario: str, rule: str = "density") -> str:
    """The name of a run's evaluation beyond n_max: ``eval_random_beyond.csv``, ``eval_random_task_beyond.csv``."""
    return f"eval_{scenario}{'' if rule == 'density' else '_' + rule}_{BEYOND}.csv"


def actor_of(config: Mapping[str, Any]) -> str:
    """The actor a run's ``config.yml`` builds (``policy_kwargs.actor``; the graph policies' default ``attention``)."""
    return str((config.get("policy_kwargs") or {}).get("actor", "attention"))


def beyond_rows(run_dirs: Iterable[str | Path], n_max: Mapping[Path, int], scenario: str = "random",
                arrival: float = 1.0, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED,
                rule: str = "density") -> list[dict[str, Any]]:
    """The rows of the table (see the module docstring).

    :param run_dirs: run dirs (configs in order of first appearance)
    :param n_max: every run dir's training slot count (the layout its policy was built for); a run
        missing here is never ``cannot run``
    :param scenario: the scenario column of the evaluations read
    :param arrival: the arrival distance read (metres)
    :param reps: bootstrap resamples
    :param seed: seed of the bootstrap
    :param rule: the growth rule whose file is read (:func:`beyond_file`)
    :return: one row per (config, N), N ascending, for the configs evaluated on ``scenario`` by ``rule``
        (the task rules' nearest rows keep the trained slot count: nothing is ``cannot run`` there)
    """
    configs: dict[str, dict[str, Any]] = {}  # name -> {"cells": {n: {figure: [per seed]}}, "actor", "n_max"}
    for run_dir in unique_run_dirs(run_dirs):
        config = read_run_config(run_dir)
        entry = configs.setdefault(config["name"], {"cells": {}, "actor": actor_of(config),
                                                    "n_max": n_max.get(Path(run_dir), math.inf)})
        own = Path(run_dir) / beyond_file(scenario, rule)
        for row in read_eval_file(own) if own.is_file() else []:
            if row.scenario == scenario and abs(row.arrival_distance - arrival) < 1e-9:
                cell = entry["cells"].setdefault(row.n_agents, {f: [] for f in FIGURES})
                for f in FIGURES:
                    cell[f].append(row.metrics[f])
    counts = sorted({n for entry in configs.values() for n in entry["cells"]})
    rows = []
    for name, entry in configs.items():
        if not entry["cells"]:
            continue  # a config never evaluated on this scenario by this rule has no row
        samples = {(f, n): entry["cells"][n][f] for n in entry["cells"] for f in FIGURES}
        estimates = seed_estimates(samples, reps, seed) if samples else {}
        for n in counts:
            row: dict[str, Any] = {"config": name, "scenario": scenario, "rule": rule, "n_agents": n,
                                   "arrival_distance": arrival}
            if n in entry["cells"]:
                row |= {"n_seeds": len(entry["cells"][n]["success_rate"]), "status": "ok"}
                for f in FIGURES:
                    e = estimates.get((f, n), MISSING)
                    row |= {f: e.mean, f"{f}_lo": e.lo, f"{f}_hi": e.hi}
            else:
                bound = rule == "density" and entry["actor"] in SLOT_BOUND_ACTORS and n > entry["n_max"]
                row |= {"n_seeds": 0, "status": "cannot run" if bound else "not evaluated"}
            rows.append(row)
    return rows


def _cell(row: dict[str, Any], figure: str, percent: bool) -> str:
    if row["status"] != "ok":
        return row["status"]
    mean, lo, hi = row[figure], row[f"{figure}_lo"], row[f"{figure}_hi"]
    scale, unit = (100.0, "%") if percent else (1.0, "")
    if mean != mean:  # nan: no successful episode
        return "-"
    text = f"{scale * mean:.0f}{unit}"
    return text if lo != lo else f"{text} [{scale * lo:.0f}, {scale * hi:.0f}]"


def beyond_markdown(rows: list[dict[str, Any]]) -> str:
    """The table as Markdown: success with its interval per (config, N), collisions and steps."""
    if not rows:
        return ""
    scenario, arrival, rule = rows[0]["scenario"], rows[0]["arrival_distance"], rows[0]["rule"]
    counts = sorted({row["n_agents"] for row in rows})
    names = list(dict.fromkeys(row["config"] for row in rows))
    at = {(row["config"], row["n_agents"]): row for row in rows}
    lines = [f"## Beyond the training n_max: `{scenario}`, arrival {arrival:g} m, the {rule} rule", "",
             "Mean over seeds [95% bootstrap interval]; seeds per cell in brackets after the config.", ""]
    for title, figure, percent in (("success", "success_rate", True), ("collisions", "collision_rate", True),
                                   ("steps of successful episodes", "avg_steps", False)):
        lines += [f"**{title}**", "", "| config | " + " | ".join(f"N = {n}" for n in counts) + " |",
                  "|---|" + "---|" * len(counts)]
        for name in names:
            seeds = max(at[name, n]["n_seeds"] for n in counts)
            lines.append(f"| {name} ({seeds}) | " + " | ".join(_cell(at[name, n], figure, percent) for n in counts) + " |")
        lines.append("")
    return "\n".join(lines)


def _csv(rows: list[dict[str, Any]]) -> str:
    out = [",".join(COLUMNS)]
    for row in rows:
        out.append(",".join("" if row.get(c) is None or row.get(c) != row.get(c) else str(row.get(c, "")) for c in COLUMNS))
    return "\n".join(out) + "\n"


def build_beyond(run_dirs: Iterable[str | Path], out_dir: str | Path, n_max: Mapping[Path, int],
                 scenario: str = "random", arrival: float = 1.0, reps: int = BOOTSTRAP_REPS,
                 seed: int = BOOTSTRAP_SEED, rules: Iterable[str] = ("density", "task", "task_world")) -> dict[str, Path]:
    """Write ``beyond_nmax.csv`` and ``beyond_nmax.md`` (see :func:`beyond_rows`), and
    ``beyond_nmax_<rule>.*`` for every other rule some run was evaluated by; nothing for a rule no
    run was evaluated by on ``scenario`` at ``arrival``.

    :return: the written paths, keyed ``csv`` and ``markdown`` (``csv_<rule>``, ``markdown_<rule>``)
    """
    run_dirs = list(run_dirs)
    out, written = Path(out_dir), {}
    for rule in rules:
        rows = beyond_rows(run_dirs, n_max, scenario, arrival, reps, seed, rule)
        if not any(row["status"] == "ok" for row in rows):
            continue
        tail = "" if rule == "density" else f"_{rule}"
        for key, text in (("csv", _csv(rows)), ("markdown", beyond_markdown(rows) + "\n")):
            name = FILES[key].replace(".", f"{tail}.", 1)
            written[key + tail] = atomic_write(out / name, text)
    return written


__all__ = ["COLUMNS", "FILES", "SLOT_BOUND_ACTORS", "actor_of", "beyond_file", "beyond_markdown", "beyond_rows",
           "build_beyond"]
