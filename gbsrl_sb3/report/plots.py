"""Learning curves from run dirs' ``monitor.csv``, in the style of the paper's Fig. 2, with its safety figures.

``plot_learning_curves(run_dirs, "results/curves.png")`` draws one PNG with four panels (2 x 2),
all against ``timesteps`` (SB3's ``num_timesteps`` when the world episode ended, i.e. agent-steps):

- **return**: mean team episode return (``r``: per step the mean reward over the world's robots,
  summed over the episode);
- **success rate**: share of world episodes with ``outcome == "success"``;
- **collision rate**: share of world episodes with ``outcome == "collision"``;
- **screen intervention rate**: the safety screen's share of moving robot-steps whose action it
  replaced (column ``intervention_rate``, one figure per world episode; nan, and no line, for a
  run without a screen, or whose ``monitor.csv`` has no such column).

Runs are grouped by the ``name`` in their ``config.yml``; one line per config, in the same colour
in every panel. Only seeds of one configuration are grouped (runs of one name whose configs
differ in anything but the seed are refused, see :func:`gbsrl_sb3.store.runconfig.check_seed_group`).
Each run is smoothed with a trailing rolling mean over ``smooth`` *world* episodes (shorter
windows at the start; episodes with a nan figure are left out of the mean), then linearly
interpolated onto a grid of ``x_points`` timesteps that spans the part of training every run of
the group covers (up to the shortest run). The line is the mean over seeds; the shaded band is
the **95% stratified-bootstrap interval of that mean over seeds** at every grid point
(:func:`gbsrl_sb3.report.stats.seed_band`: rliable's ``get_interval_estimates`` on the
``[seeds x grid points]`` matrix, each grid point a task, so each point's seeds are resampled on
their own: a pointwise interval; ``reps`` resamples, seeded with
:data:`gbsrl_sb3.report.stats.BOOTSTRAP_SEED`, so the same runs give the same figure). It is
drawn only for a config with two or more runs (one seed: the line alone), and the legend only
mentions a band when one is drawn. The legend, one for the figure below the panels (where it
covers no data), shows each config's name and number of seeds; the y labels the smoothing window.
Each config has its own colour, line style and marker (markers staggered along the line, a
different start per config), so that lines that coincide, such as the zero collision rate of
every screened config, stay told apart. With few seeds the bootstrap interval is narrow (two
seeds: about their range); read it with the number of seeds.

The screen's figure is read from ``monitor.csv`` (per world episode, like the other panels), not
from ``progress.csv``'s ``screen/intervention_rate`` (per rollout of SB3's logger).

:func:`learning_curves` returns those curves without drawing, for tests and other plots.
Drawing uses matplotlib's Agg canvas directly (no display, no change to the global backend);
the file is written atomically (temporary file, then rename).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.report.stats import BOOTSTRAP_REPS, CONFIDENCE, check_reps, seed_band, seeds_label
from gbsrl_sb3.store.runconfig import check_seed_group, read_run_config, unique_run_dirs
from gbsrl_sb3.store.rundir import MONITOR_FILE, Monitor, read_monitor

#: the monitor columns each metric needs
METRIC_COLUMNS = {
    "return": ("timesteps", "r"),
    "success": ("timesteps", "outcome"),
    "collision": ("timesteps", "outcome"),
    "intervention": ("timesteps", "intervention_rate"),
}
METRICS = tuple(METRIC_COLUMNS)
"""The panels of :func:`plot_learning_curves`, in order."""
OPTIONAL_COLUMNS = frozenset({"intervention_rate"})
"""Columns a run's ``monitor.csv`` may lack: its metric is then nan (no line)."""
PANEL_TITLES = {
    "return": "team episode return",
    "success": "success rate",
    "collision": "collision rate",
    "intervention": "screen intervention rate",
}
AXIS_LABELS = {
    "return": "team episode return",
    "success": "share of episodes ending in success",
    "collision": "share of episodes ending in a collision",
    "intervention": "share of moving robot-steps screened",
}
RATES = frozenset({"success", "collision", "intervention"})
X_LABEL = "timesteps (agent-steps)"
SPREAD = f"{CONFIDENCE:.0%} bootstrap interval of the mean over seeds"
LINE_STYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 2)), (0, (8, 2)), (0, (3, 1, 3, 1, 1, 1)))
"""One per config in turn (with :data:`MARKERS` and the colour), so that coinciding lines stay apart."""
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*")
"""One per config in turn, drawn every :data:`MARKER_EVERY` grid points, each config starting elsewhere."""
MARKER_EVERY = 20
"""Grid points between two markers of a line."""


def smoothing_label(smooth: int) -> str:
    """What the curves are: ``"rolling mean over 20 world episodes"``."""
    return f"rolling mean over {smooth} world episode{'s' if smooth != 1 else ''}"


@dataclass
class Curve:
    """One config's learning curve: every seed on a common timestep grid."""

    name: str
    """config name (``name`` in ``config.yml``)"""
    metric: str
    """one of :data:`METRICS`"""
    run_dirs: list[Path]
    """the runs of this config"""
    seeds: list[Any]
    """``seed`` of each run's ``config.yml`` (None where absent)"""
    timesteps: np.ndarray
    """the grid ``[X]``, agent-steps"""
    values: np.ndarray
    """smoothed, interpolated value of each run ``[R, X]`` (nan where a run has no figure, e.g. no screen)"""
    low: np.ndarray
    """lower edge of the 95% bootstrap interval of the mean over seeds ``[X]`` (nan with one seed, or where a
    seed has no figure)"""
    high: np.ndarray
    """upper edge of that interval ``[X]``"""

    @property
    def n_seeds(self) -> int:
        """Number of runs of this config."""
        return len(self.run_dirs)

    @property
    def has_band(self) -> bool:
        """Whether an interval band is drawn: two or more runs with figures."""
        return self.n_seeds > 1 and bool(np.isfinite(self.low).any())

    @property
    def has_data(self) -> bool:
        """Whether any run has a figure for this metric (False: e.g. no run has a screen)."""
        return bool(np.isfinite(self.values).any())

    @property
    def mean(self) -> np.ndarray:
        """Mean over seeds ``[X]``."""
        return self.values.mean(axis=0)

    @property
    def std(self) -> np.ndarray:
        """Standard deviation over seeds ``[X]`` (population, ``ddof=0``)."""
        return self.values.std(axis=0)


# --- curves ------------------------------------------------------------------------------------
def rolling_mean(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing rolling mean; the first ``window - 1`` entries average what is there so far.
    Non-finite entries are left out of the means; a window without a finite entry gives nan.

    :param y: values ``[E]``
    :param window: number of entries per mean (>= 1)
    :return: smoothed values ``[E]``
    """
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(y)
    csum = np.concatenate([[0.0], np.cumsum(np.where(ok, y, 0.0))])  # [E + 1]
    count = np.concatenate([[0], np.cumsum(ok)])  # [E + 1]
    hi = np.arange(1, len(y) + 1)
    lo = np.maximum(hi - window, 0)
    n = count[hi] - count[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (csum[hi] - csum[lo]) / np.maximum(n, 1), np.nan)


def _metric_values(monitor: Monitor, metric: str) -> np.ndarray:
    """Per-episode values of a metric ``[E]`` (nan throughout when the run lacks an optional column)."""
    if metric == "return":
        return monitor.columns["r"]
    if metric == "intervention":
        return monitor.columns.get("intervention_rate", np.full(len(monitor), np.nan))
    return (monitor.columns["outcome"] == metric).astype(np.float64)


def _check_args(smooth: int, x_points: int, metrics: Sequence[str], reps: int = BOOTSTRAP_REPS) -> None:
    """ValueError for bad curve settings."""
    check_reps(reps)
    if isinstance(smooth, bool) or not isinstance(smooth, (int, np.integer)) or smooth < 1:
        raise ValueError(f"smooth: must be an integer >= 1 (episodes per rolling mean), got {smooth!r}")
    if isinstance(x_points, bool) or not isinstance(x_points, (int, np.integer)) or x_points < 2:
        raise ValueError(f"x_points: must be an integer >= 2 (points of the timestep grid), got {x_points!r}")
    bad = [m for m in metrics if m not in METRIC_COLUMNS]
    if bad or not metrics:
        raise ValueError(f"metric: must be one of {sorted(METRIC_COLUMNS)}, got {bad[0] if bad else 'none'!r}")


def _group_curve(name: str, runs: list[tuple[Path, dict, Monitor]], metric: str, smooth: int, x_points: int,
                 reps: int = BOOTSTRAP_REPS) -> Curve:
    """Smooth each run, interpolate onto the grid the whole group covers, stack, bootstrap the band."""
    starts = [m.columns["timesteps"][0] for _, _, m in runs]
    end = min(m.columns["timesteps"][-1] for _, _, m in runs)  # the shortest run
    grid = np.linspace(min(max(starts), end), end, x_points)  # [X]
    values = np.stack([
        np.interp(grid, m.columns["timesteps"], rolling_mean(_metric_values(m, metric), smooth)) for _, _, m in runs
    ])  # [R, X]
    low, high = seed_band(values, reps)
    return Curve(name, metric, [d for d, _, _ in runs], [c.get("seed") for _, c, _ in runs], grid, values, low, high)


def _monitor_header(run_dir: Path) -> list[str]:
    """The column names of a run's ``monitor.csv`` (empty when the file is missing or has none)."""
    try:
        with (run_dir / MONITOR_FILE).open() as f:
            for line in f:
                if not line.startswith("#"):
                    return [c.strip() for c in line.strip().split(",")]
    except OSError:
        pass
    return []


def _columns(metrics: Sequence[str]) -> tuple[str, ...]:
    """The monitor columns the metrics need, in a fixed order."""
    return tuple(dict.fromkeys(c for m in metrics for c in METRIC_COLUMNS[m]))


def _load_groups(run_dirs: list[Path], columns: tuple[str, ...]) -> dict[str, list[tuple[Path, dict, Monitor]]]:
    """Read every run and group by config name (first appearance first); only seeds of one
    configuration form a group; a repeated seed is warned about."""
    groups: dict[str, list[tuple[Path, dict, Monitor]]] = {}
    for run_dir in run_dirs:
        config = read_run_config(run_dir)
        header = _monitor_header(run_dir)
        need = tuple(c for c in columns if c not in OPTIONAL_COLUMNS or c in header)
        groups.setdefault(config["name"], []).append((run_dir, config, read_monitor(run_dir, need)))
    for name, runs in groups.items():
        check_seed_group([(d, c) for d, c, _ in runs])
        seeds = [c.get("seed") for _, c, _ in runs if c.get("seed") is not None]
        if len(set(seeds)) < len(seeds):
            warnings.warn(f"config {name!r}: several runs share a seed ({seeds}); are they copies of one run?")
    return groups


def learning_curves(
    run_dirs: list[str | Path], smooth: int = 20, x_points: int = 200, metric: str = "return",
    reps: int = BOOTSTRAP_REPS,
) -> dict[str, Curve]:
    """One curve per config: each run smoothed over ``smooth`` episodes, on a common timestep grid.

    :param run_dirs: run dirs with ``config.yml`` and ``monitor.csv``
    :param smooth: world episodes per trailing rolling mean
    :param x_points: points of the timestep grid, which runs from the latest first episode of the
        group's runs to the end of its shortest run
    :param metric: ``"return"`` (column ``r``), ``"success"`` / ``"collision"`` (share of episodes
        with that ``outcome``) or ``"intervention"`` (column ``intervention_rate``)
    :param reps: bootstrap resamples of the interval band
    :return: curves by config name, in order of first appearance
    """
    _check_args(smooth, x_points, [metric], reps)
    groups = _load_groups(unique_run_dirs(run_dirs), METRIC_COLUMNS[metric])
    return {name: _group_curve(name, runs, metric, smooth, x_points, reps) for name, runs in groups.items()}


# --- drawing -----------------------------------------------------------------------------------
def line_style(k: int, n_configs: int, x_points: int) -> dict[str, Any]:
    """How config ``k`` (in order of appearance) is drawn in every panel: colour, line style and
    markers, the markers of the ``n_configs`` configs staggered so that they do not sit on each other.

    :param k: the config's index
    :param n_configs: configs in the figure
    :param x_points: points of each line
    :return: keyword arguments of ``Axes.plot``
    """
    every = max(1, min(MARKER_EVERY, x_points // 4))
    start = (k * every) // max(n_configs, 1)
    return {"color": f"C{k % 10}", "ls": LINE_STYLES[k % len(LINE_STYLES)], "marker": MARKERS[k % len(MARKERS)],
            "markevery": (start, every), "ms": 4.5, "mew": 0.8, "mfc": "white"}


def _draw(ax: Any, curves: dict[str, Curve], metric: str, smooth: int) -> None:
    """Mean lines (and interval bands of configs with several seeds) on one axis; colour, line
    style and markers fixed by config order (:func:`line_style`)."""
    missing = []
    for k, curve in enumerate(curves.values()):
        if not curve.has_data:
            missing.append(curve.name)
            continue
        style = line_style(k, len(curves), len(curve.timesteps))
        color = style["color"]
        ax.plot(curve.timesteps, curve.mean, lw=1.6, label=f"{curve.name} ({seeds_label(curve.n_seeds)})",
                gid=f"mean:{curve.name}", **style)
        if curve.has_band:
            ax.fill_between(curve.timesteps, curve.low, curve.high, color=color, alpha=0.2, lw=0,
                            gid=f"band:{curve.name}")
    ax.set_title(PANEL_TITLES[metric], fontsize="medium")
    ax.set_xlabel(X_LABEL)
    ax.set_ylabel(f"{AXIS_LABELS[metric]}\n({smoothing_label(smooth)})", fontsize="small")
    ax.grid(True, alpha=0.3)
    if metric in ("success", "collision"):
        ax.set_ylim(-0.02, 1.02)
    elif metric == "intervention":
        ax.set_ylim(bottom=0)
    if missing:
        what = "no safety screen" if metric == "intervention" else "no data"
        ax.text(0.98, 0.97, f"{what}: {', '.join(missing)}", transform=ax.transAxes, ha="right", va="top",
                color="0.3", fontsize="small", gid="missing", bbox={"fc": "white", "ec": "0.8", "lw": 0.5})


def curves_figure(
    run_dirs: list[str | Path],
    smooth: int = 20,
    x_points: int = 200,
    title: str | None = None,
    metrics: Sequence[str] = METRICS,
    reps: int = BOOTSTRAP_REPS,
) -> Any:
    """The figure of :func:`plot_learning_curves`, not written (an Agg ``Figure``, for tests and notebooks).

    Each panel's axes has the gid ``"panel:<metric>"``; its lines ``"mean:<config>"``, its bands
    ``"band:<config>"`` and a note on configs without figures (no screen) ``"missing"``. The legend
    is the figure's (``fig.legends[0]``), below the panels.

    :param run_dirs: run dirs with ``config.yml`` (``name``, ``seed``) and ``monitor.csv``
    :param smooth: world episodes per trailing rolling mean, applied to each run before averaging
    :param x_points: points of the common timestep grid
    :param title: figure title (none when None)
    :param metrics: the panels, a subset of :data:`METRICS` in any order (more than one are laid
        out in two columns)
    :param reps: bootstrap resamples of the interval bands
    :return: the figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    metrics = list(metrics)
    _check_args(smooth, x_points, metrics, reps)
    groups = _load_groups(unique_run_dirs(run_dirs), _columns(metrics))
    cols = 1 if len(metrics) == 1 else 2
    rows = -(-len(metrics) // cols)
    legend_rows = -(-len(groups) // 4)  # the figure's legend, below the panels, 4 configs a row
    fig = Figure(figsize=(6.0 if cols == 1 else 11.0, 4.2 * rows + 0.25 * legend_rows + 0.45), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    band = False
    handles: dict[str, Any] = {}
    for ax, metric in zip(axes, metrics):
        curves = {name: _group_curve(name, runs, metric, smooth, x_points, reps) for name, runs in groups.items()}
        _draw(ax, curves, metric, smooth)
        ax.set_gid(f"panel:{metric}")
        band = band or any(curve.has_band for curve in curves.values())
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)  # every config once, whichever panel has its line
    for ax in axes[len(metrics):]:
        ax.remove()
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncols=min(4, len(handles)),
                   title=f"config (seeds){'; shaded: ' + SPREAD if band else ''}", fontsize="small",
                   title_fontsize="small")
    if title:
        fig.suptitle(title)
    return fig


def plot_learning_curves(
    run_dirs: list[str | Path],
    out: str | Path,
    smooth: int = 20,
    x_points: int = 200,
    title: str | None = None,
    success_panel: bool = True,
    dpi: int = 150,
    metrics: Sequence[str] | None = None,
    reps: int = BOOTSTRAP_REPS,
) -> Path:
    """Plot learning curves (paper Fig. 2 and the safety figures) against timesteps, one line per config.

    :param run_dirs: run dirs with ``config.yml`` (``name``, ``seed``) and ``monitor.csv``
    :param out: image file; the format follows the suffix (``.png``, ``.pdf``, ``.svg``, ...)
    :param smooth: world episodes per trailing rolling mean, applied to each run before averaging
    :param x_points: points of the common timestep grid
    :param title: figure title (none when None)
    :param success_panel: False: only the return panel (needs no ``outcome`` column); ignored
        when ``metrics`` is given
    :param dpi: resolution of raster formats
    :param metrics: the panels, a subset of :data:`METRICS` (default: all four, 2 x 2)
    :param reps: bootstrap resamples of the interval bands (95% over seeds)
    :return: ``out``
    :raises FileNotFoundError: when a run dir, its ``config.yml`` or ``monitor.csv`` is missing
    :raises ValueError: for an empty monitor, a missing column, bad settings, runs of one name that
        are not seeds of one configuration, or an unknown image format
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    out = Path(out)
    fmt = out.suffix.lstrip(".").lower() or "png"
    supported = FigureCanvasAgg.get_supported_filetypes()
    if fmt not in supported:
        raise ValueError(f"output {out}: unknown image format {fmt!r}; use one of {sorted(supported)}")
    metrics = list(metrics) if metrics is not None else (list(METRICS) if success_panel else ["return"])
    fig = curves_figure(run_dirs, smooth=smooth, x_points=x_points, title=title, metrics=metrics, reps=reps)
    return atomic_write(out, lambda f: fig.savefig(f, format=fmt, dpi=dpi), mode="wb")
