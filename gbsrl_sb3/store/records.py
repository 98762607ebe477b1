"""What an evaluation writes, declared once: the record of one trial, the cell it was played in,
and every metric of ``eval.csv`` with its column, its name and header in the tables, and which
way is better.

Both trial loops return :class:`Trial` records (:func:`gbsrl_sb3.run.evaluate.run_trials` in this
package's env, :func:`gbsrl_sb3.run.irsim_eval.run_irsim_trials` in ir-sim);
:func:`gbsrl_sb3.run.evaluate.summarise` turns a cell's trials into the figures of
:data:`METRICS`, and the tables (:mod:`gbsrl_sb3.report.tables`) read the same declarations for
their columns and headers. The columns of ``eval.csv`` and ``eval_episodes.csv``
(:data:`EVAL_COLUMNS`, :data:`EPISODE_COLUMNS`) follow from them.

This module imports nothing from the rest of the package.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields
from typing import Any

OUTCOMES = ("success", "collision", "timeout")
"""How a trial ends: every robot arrived, a robot collided, or the step limit came first."""


@dataclass(frozen=True)
class Trial(Mapping):
    """One evaluation trial (one episode of one world), as both trial loops report it.

    It reads as a mapping of its fields too (``trial["outcome"]``, ``{**trial}``, a
    ``csv.DictWriter`` row), as the dicts it replaces did.
    """

    trial: int
    """index of the trial in its cell"""
    env_seed: int
    """the seed its world was reset (or, in ir-sim, built) with"""
    outcome: str
    """one of :data:`OUTCOMES`"""
    length: int
    """steps until the outcome"""
    team_return: float
    """the episode's team return (nan in ir-sim, which has no reward)"""
    min_separation: float
    """smallest centre distance between two robots over the trial, start included (nan with one robot)"""
    interventions: int
    """moving robot-steps whose action the screen replaced (0 without a screen)"""
    moving_steps: int
    """robot-steps of robots that had not arrived, counted with a screen only (0 without one)"""
    unverified: int = 0
    """moving robot-steps whose executed action the screen could not verify, not even its stop (h < 0;
    ``docs/screen.md``, "When the stop cannot be verified"; 0 without a screen)"""

    def __getitem__(self, key: str) -> Any:
        """The field ``key``.

        :param key: a field name (:data:`TRIAL_FIELDS`)
        :return: its value
        :raises KeyError: for any other key
        """
        if key not in TRIAL_FIELDS:
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        """The field names, in order."""
        return iter(TRIAL_FIELDS)

    def __len__(self) -> int:
        """The number of fields."""
        return len(TRIAL_FIELDS)


TRIAL_FIELDS = tuple(f.name for f in fields(Trial))
"""The fields of :class:`Trial`, in order (columns of ``eval_episodes.csv``)."""


@dataclass(frozen=True)
class Cell:
    """Where a cell's trials were played: the run, the robot count, the arrival distance and the world."""

    config: str
    """the run's config name"""
    seed: int | None
    """the run's training seed"""
    n_agents: int
    """robots in the world"""
    arrival_distance: float
    """arrival distance in metres"""
    width: float
    """the world's width in metres"""
    height: float
    """the world's height in metres"""
    scenario: str
    """the scenario evaluated on"""
    rule: str = ""
    """how the world was grown beyond the training N (``density``, ``task``, ``task_world``:
    :func:`gbsrl_sb3.run.scale.grown_world`); "" where it was not grown"""
    t_max: int | None = None
    """the episode's time limit in steps"""
    max_neighbours: int | None = None
    """K of the rows of the K nearest robots; None: every robot in every row"""
    guide: str = "none"
    """what the rows held as each robot's goal: ``none`` (its goal) or ``map`` (a waypoint of the map-based
    guide where the map hides the goal, ``envs.guide``)"""

    def row(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """A CSV row of this cell: its key columns, ``values``, then its world's columns.

        :param values: a trial (:class:`Trial`) or the cell's figures (``summarise``)
        :return: the row, in the columns' order (:data:`EVAL_COLUMNS`, :data:`EPISODE_COLUMNS`)
        """
        key = {name: getattr(self, name) for name in CELL_KEY}
        return {**key, **values, **{name: getattr(self, name) for name in WORLD_COLUMNS}}


CELL_KEY = ("config", "seed", "n_agents", "arrival_distance")
"""The columns that name a cell, first in both CSVs."""
WORLD_COLUMNS = ("width", "height", "scenario", "rule", "t_max", "max_neighbours", "guide")
"""The columns of a cell's world, last in both CSVs."""


@dataclass(frozen=True)
class Metric:
    """One figure of a cell of trials: a column of ``eval.csv``, a column and a header of the tables."""

    column: str
    """its ``eval.csv`` column"""
    name: str
    """its name in the tables' columns (``success``: ``success@1.0``, ``success_lo@1.0``, ...)"""
    header: str
    """its Markdown header, without the arrow"""
    higher_is_better: bool | None
    """which way is better (None: reported, not ranked)"""
    outcome: str | None = None
    """for a rate: the outcome (:data:`OUTCOMES`) whose share of the trials it is"""

    @property
    def title(self) -> str:
        """The header with the better direction: ``Success ↑``, ``Collisions ↓``."""
        if self.higher_is_better is None:
            return self.header
        return f"{self.header} {'↑' if self.higher_is_better else '↓'}"

    @property
    def is_rate(self) -> bool:
        """Whether it is the share of trials with one outcome (a fraction in [0, 1])."""
        return self.outcome is not None


SUCCESS_RATE = Metric("success_rate", "success", "Success", True, outcome="success")
COLLISION_RATE = Metric("collision_rate", "collisions", "Collisions", False, outcome="collision")
TIMEOUT_RATE = Metric("timeout_rate", "timeouts", "Timeouts", False, outcome="timeout")
AVG_STEPS = Metric("avg_steps", "steps", "Steps", False)
"""The mean length of the cell's successful trials (nan without a success)."""
MIN_SEPARATION = Metric("min_separation", "min_separation", "Min separation", None)
"""The mean over trials of :attr:`Trial.min_separation`."""
INTERVENTION_RATE = Metric("intervention_rate", "intervention_rate", "Intervention rate", None)
"""The screen's share of moving robot-steps over all trials (nan without a screen)."""
UNVERIFIED_STEPS = Metric("unverified_steps", "unverified", "Unverified steps", False)
"""Moving robot-steps over all trials whose executed action had h < 0 (:attr:`Trial.unverified`; nan without a screen)."""

SCREEN_NEED = Metric("intervention_rate", "interventions", "Interventions", False)
"""Table I's reading of the intervention rate: a policy that needs its screen less is a better policy."""
UNSCREENED_COLLISIONS = Metric("collision_rate", "collisions_unscreened", "Collisions without screen", False,
                               outcome="collision")
"""The collision rate of the policy alone (``gbsrl evaluate --no-screen``: ``eval_noscreen.csv``), its learned safety."""
LEARNED_SAFETY = (SCREEN_NEED, UNSCREENED_COLLISIONS)
"""The columns Table I adds for screened configs evaluated without their screen too."""

METRICS = (SUCCESS_RATE, COLLISION_RATE, TIMEOUT_RATE, AVG_STEPS, MIN_SEPARATION, INTERVENTION_RATE, UNVERIFIED_STEPS)
"""Every figure of ``eval.csv``, in its column order."""
RATES = tuple(m for m in METRICS if m.is_rate)
"""The outcome rates."""
TABLED = (SUCCESS_RATE, COLLISION_RATE, TIMEOUT_RATE, AVG_STEPS)
"""The figures Tables I and II estimate over seeds, so an ``eval.csv`` must have them."""
EPISODES = "episodes"
"""The ``eval.csv`` column of the trials per cell."""

RATE_COLUMNS = tuple(m.column for m in RATES)
"""The ``eval.csv`` columns that are fractions of the trials."""
EVAL_COLUMNS = (*CELL_KEY, EPISODES, *(m.column for m in METRICS), *WORLD_COLUMNS)
"""Columns of ``eval.csv``: one row per cell."""
EPISODE_COLUMNS = (*CELL_KEY, *TRIAL_FIELDS, *WORLD_COLUMNS)
"""Columns of ``eval_episodes.csv``: one row per trial."""
