"""Learning curves from run dirs' ``monitor.csv``, in the style of the paper's Fig. 2.

``plot_learning_curves(run_dirs, "results/curves.png")`` draws one PNG with two panels side by
side:

- left: mean team episode return (``r``: per step the mean reward over the world's robots,
  summed over the episode) against ``timesteps`` (SB3's ``num_timesteps`` when the episode
  ended, i.e. agent-steps);
- right: success rate over training (rolling share of episodes with ``outcome == "success"``).

Runs are grouped by the ``name`` in their ``config.yml``; one line per config. Each run is
smoothed with a trailing rolling mean over ``smooth`` *world* episodes (shorter windows at the
start), then linearly interpolated onto a grid of ``x_points`` timesteps that spans the part of
training every run of the group covers (up to the shortest run). The line is the mean over
seeds; the shaded band is the **min-max range over seeds** (drawn when a config has two or
more runs). The legend shows each config's name and number of seeds.

:func:`learning_curves` returns those curves without drawing, for tests and other plots.
Drawing uses matplotlib's Agg canvas directly (no display, no change to the global backend);
the file is written atomically (temporary file, then rename).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.run.rundir import Monitor, read_monitor, read_run_config, unique_run_dirs

#: the monitor columns each metric needs
METRIC_COLUMNS = {"return": ("timesteps", "r"), "success": ("timesteps", "outcome")}
AXIS_LABELS = {"return": "team episode return", "success": "success rate (rolling share of episodes)"}
X_LABEL = "timesteps (agent-steps)"
SPREAD = "min-max over seeds"


@dataclass
class Curve:
    """One config's learning curve: every seed on a common timestep grid."""

    name: str
    """config name (``name`` in ``config.yml``)"""
    metric: str
    """``"return"`` or ``"success"``"""
    run_dirs: list[Path]
    """the runs of this config"""
    seeds: list[Any]
    """``seed`` of each run's ``config.yml`` (None where absent)"""
    timesteps: np.ndarray
    """the grid ``[X]``, agent-steps"""
    values: np.ndarray
    """smoothed, interpolated value of each run ``[R, X]``"""

    @property
    def n_seeds(self) -> int:
        """Number of runs of this config."""
        return len(self.run_dirs)

    @property
    def mean(self) -> np.ndarray:
        """Mean over seeds ``[X]``."""
        return self.values.mean(axis=0)

    @property
    def low(self) -> np.ndarray:
        """Minimum over seeds ``[X]`` (lower edge of the shaded band)."""
        return self.values.min(axis=0)

    @property
    def high(self) -> np.ndarray:
        """Maximum over seeds ``[X]`` (upper edge of the shaded band)."""
        return self.values.max(axis=0)

    @property
    def std(self) -> np.ndarray:
        """Standard deviation over seeds ``[X]`` (population, ``ddof=0``)."""
        return self.values.std(axis=0)


# --- curves ------------------------------------------------------------------------------------
def rolling_mean(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing rolling mean; the first ``window - 1`` entries average what is there so far.

    :param y: values ``[E]``
    :param window: number of entries per mean (>= 1)
    :return: smoothed values ``[E]``
    """
    csum = np.concatenate([[0.0], np.cumsum(y, dtype=np.float64)])  # [E + 1]
    hi = np.arange(1, len(y) + 1)
    lo = np.maximum(hi - window, 0)
    return (csum[hi] - csum[lo]) / (hi - lo)


def _metric_values(monitor: Monitor, metric: str) -> np.ndarray:
    """Per-episode values of a metric ``[E]``."""
    if metric == "return":
        return monitor.columns["r"]
    return (monitor.columns["outcome"] == "success").astype(np.float64)


def _check_args(smooth: int, x_points: int, metric: str) -> None:
    """ValueError for bad curve settings."""
    if isinstance(smooth, bool) or not isinstance(smooth, (int, np.integer)) or smooth < 1:
        raise ValueError(f"smooth: must be an integer >= 1 (episodes per rolling mean), got {smooth!r}")
    if isinstance(x_points, bool) or not isinstance(x_points, (int, np.integer)) or x_points < 2:
        raise ValueError(f"x_points: must be an integer >= 2 (points of the timestep grid), got {x_points!r}")
    if metric not in METRIC_COLUMNS:
        raise ValueError(f"metric: must be one of {sorted(METRIC_COLUMNS)}, got {metric!r}")


def _group_curve(name: str, runs: list[tuple[Path, dict, Monitor]], metric: str, smooth: int, x_points: int) -> Curve:
    """Smooth each run, interpolate onto the grid the whole group covers, stack."""
    starts = [m.columns["timesteps"][0] for _, _, m in runs]
    end = min(m.columns["timesteps"][-1] for _, _, m in runs)  # the shortest run
    grid = np.linspace(min(max(starts), end), end, x_points)  # [X]
    values = np.stack([
        np.interp(grid, m.columns["timesteps"], rolling_mean(_metric_values(m, metric), smooth)) for _, _, m in runs
    ])  # [R, X]
    return Curve(name, metric, [d for d, _, _ in runs], [c.get("seed") for _, c, _ in runs], grid, values)


def _load_groups(run_dirs: list[Path], columns: tuple[str, ...]) -> dict[str, list[tuple[Path, dict, Monitor]]]:
    """Read every run and group by config name (first appearance first), warning about suspicious groups."""
    groups: dict[str, list[tuple[Path, dict, Monitor]]] = {}
    for run_dir in run_dirs:
        config = read_run_config(run_dir)
        groups.setdefault(config["name"], []).append((run_dir, config, read_monitor(run_dir, columns)))
    for name, runs in groups.items():
        seeds = [c.get("seed") for _, c, _ in runs if c.get("seed") is not None]
        if len(set(seeds)) < len(seeds):
            warnings.warn(f"config {name!r}: several runs share a seed ({seeds}); are they copies of one run?")
        n_agents = {(c.get("env") or {}).get("n_agents") for _, c, _ in runs}
        if len(n_agents) > 1:
            warnings.warn(f"config {name!r}: runs trained with different n_agents {sorted(map(str, n_agents))}")
    return groups


def learning_curves(
    run_dirs: list[str | Path], smooth: int = 20, x_points: int = 200, metric: str = "return"
) -> dict[str, Curve]:
    """One curve per config: each run smoothed over ``smooth`` episodes, on a common timestep grid.

    :param run_dirs: run dirs with ``config.yml`` and ``monitor.csv``
    :param smooth: episodes per trailing rolling mean
    :param x_points: points of the timestep grid, which runs from the latest first episode of the
        group's runs to the end of its shortest run
    :param metric: ``"return"`` (column ``r``) or ``"success"`` (share of ``outcome == "success"``)
    :return: curves by config name, in order of first appearance
    """
    _check_args(smooth, x_points, metric)
    groups = _load_groups(unique_run_dirs(run_dirs), METRIC_COLUMNS[metric])
    return {name: _group_curve(name, runs, metric, smooth, x_points) for name, runs in groups.items()}


# --- drawing -----------------------------------------------------------------------------------
def _draw(ax: Any, curves: dict[str, Curve], metric: str) -> None:
    """Mean lines and min-max bands of every config on one axis, colours fixed by config order."""
    for k, curve in enumerate(curves.values()):
        color = f"C{k % 10}"
        label = f"{curve.name} ({curve.n_seeds} seed{'s' if curve.n_seeds != 1 else ''})"
        ax.plot(curve.timesteps, curve.mean, color=color, lw=1.6, label=label)
        if curve.n_seeds > 1:
            ax.fill_between(curve.timesteps, curve.low, curve.high, color=color, alpha=0.2, lw=0)
    ax.set_xlabel(X_LABEL)
    ax.set_ylabel(AXIS_LABELS[metric])
    ax.grid(True, alpha=0.3)
    if metric == "success":
        ax.set_ylim(-0.02, 1.02)


def plot_learning_curves(
    run_dirs: list[str | Path],
    out: str | Path,
    smooth: int = 20,
    x_points: int = 200,
    title: str | None = None,
    success_panel: bool = True,
    dpi: int = 150,
) -> Path:
    """Plot learning curves (paper Fig. 2): mean team episode return against timesteps, one line per config.

    The shaded band is the min-max range over the seeds of a config.

    :param run_dirs: run dirs with ``config.yml`` (``name``, ``seed``) and ``monitor.csv``
    :param out: image file; the format follows the suffix (``.png``, ``.pdf``, ``.svg``, ...)
    :param smooth: episodes per trailing rolling mean, applied to each run before averaging
    :param x_points: points of the common timestep grid
    :param title: figure title (none when None)
    :param success_panel: add a second panel, the rolling success rate (needs column ``outcome``)
    :param dpi: resolution of raster formats
    :return: ``out``
    :raises FileNotFoundError: when a run dir, its ``config.yml`` or ``monitor.csv`` is missing
    :raises ValueError: for an empty monitor, a missing column, bad settings or an unknown image format
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(out)
    fmt = out.suffix.lstrip(".").lower() or "png"
    fig = Figure(figsize=(11.0 if success_panel else 6.0, 4.2), layout="constrained")
    canvas = FigureCanvasAgg(fig)
    if fmt not in canvas.get_supported_filetypes():
        raise ValueError(f"output {out}: unknown image format {fmt!r}; use one of {sorted(canvas.get_supported_filetypes())}")
    _check_args(smooth, x_points, "return")
    run_dirs = unique_run_dirs(run_dirs)
    columns = ("timesteps", "r", "outcome") if success_panel else ("timesteps", "r")
    groups = _load_groups(run_dirs, columns)
    metrics = ["return", "success"] if success_panel else ["return"]
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    for ax, metric in zip(axes, metrics):
        _draw(ax, {name: _group_curve(name, runs, metric, smooth, x_points) for name, runs in groups.items()}, metric)
    axes[0].legend(title=f"config (shaded: {SPREAD})", fontsize="small", title_fontsize="small")
    if title:
        fig.suptitle(title)
    return atomic_write(out, lambda f: fig.savefig(f, format=fmt, dpi=dpi), mode="wb")
