"""Learning-curve plots from fake run dirs: grouping by config, smoothing, the common grid, the
safety panels (collision and screen intervention rates), the seed band (a 95% bootstrap interval
of the mean over seeds), errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from matplotlib.collections import PolyCollection
from PIL import Image

from gbsrl_sb3.report.plots import (
    SPREAD,
    curves_figure,
    learning_curves,
    plot_learning_curves,
    rolling_mean,
)
from gbsrl_sb3.report.stats import seed_band
from gbsrl_sb3.store.rundir import read_monitor

HEADER = "timesteps,r,l,t,outcome,min_separation,intervention_rate"


def write_run(root: Path, dirname: str, name: str, seed: int, timesteps, returns, outcomes=None, n_agents: int = 4,
              interventions=None) -> Path:
    """A run dir with config.yml and monitor.csv in the `gbsrl train` format (no screen: empty intervention_rate)."""
    run = root / dirname
    run.mkdir(parents=True)
    (run / "config.yml").write_text(yaml.safe_dump({"name": name, "seed": seed, "env": {"n_agents": n_agents}}))
    outcomes = outcomes or ["timeout"] * len(timesteps)
    interventions = [""] * len(timesteps) if interventions is None else interventions
    lines = ["#" + json.dumps({"t_start": 1700000000.0, "n_worlds": 2, "n_agents": n_agents}), HEADER]
    for k, (ts, r, outcome, rate) in enumerate(zip(timesteps, returns, outcomes, interventions)):
        lines.append(f"{ts},{r},{ts // (2 * n_agents)},{0.1 * k:.3f},{outcome},{'inf' if k == 0 else 0.5},{rate}")
    (run / "monitor.csv").write_text("\n".join(lines) + "\n")
    return run


@pytest.fixture
def runs(tmp_path):
    """Two configs: `ours` with three seeds of different lengths, `mappo` with one."""
    rng = np.random.default_rng(0)
    out = []
    for seed, n in zip((1, 2, 3), (60, 80, 100)):
        ts = np.arange(1, n + 1) * 400
        out.append(write_run(tmp_path, f"ours_s{seed}", "ours", seed, ts, np.linspace(-5, 5, n) + rng.normal(0, 1, n),
                             rng.choice(["success", "collision", "timeout"], n).tolist()))
    out.append(write_run(tmp_path, "mappo_s1", "mappo", 1, np.arange(1, 51) * 500, rng.normal(0, 1, 50)))
    return out


def test_png_written_and_decodable(runs, tmp_path):
    out = plot_learning_curves(runs, tmp_path / "plots" / "curves.png", smooth=5, title="Fig. 2a")
    assert out == tmp_path / "plots" / "curves.png" and out.stat().st_size > 0
    with Image.open(out) as image:
        image.verify()
    with Image.open(out) as image:
        assert image.format == "PNG" and image.size[0] > image.size[1] > 0  # two panels side by side
    assert [p.name for p in out.parent.iterdir()] == ["curves.png"]  # no temporary file left


def test_single_panel_needs_no_outcome(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yml").write_text("name: ours\nseed: 0\nenv: {n_agents: 2}\n")
    (run / "monitor.csv").write_text("#{}\ntimesteps,r,l,t\n10,1.0,5,0.1\n20,2.0,5,0.2\n")
    out = plot_learning_curves([run], tmp_path / "one.png", success_panel=False)
    with Image.open(out) as image:
        image.verify()
    with pytest.raises(ValueError, match=r"missing column.*'outcome'"):
        plot_learning_curves([run], tmp_path / "two.png")


def test_mean_of_two_seeds_on_common_grid(tmp_path):
    a = write_run(tmp_path, "a", "ours", 0, [10, 20, 30, 40], [0.0, 1.0, 2.0, 3.0])
    b = write_run(tmp_path, "b", "ours", 1, [10, 20, 30], [2.0, 3.0, 4.0])
    c = write_run(tmp_path, "c", "mappo", 0, [10, 20], [7.0, 9.0])
    curves = learning_curves([a, b, c], smooth=1, x_points=3)
    assert list(curves) == ["ours", "mappo"]
    ours = curves["ours"]
    assert ours.n_seeds == 2 and ours.seeds == [0, 1] and ours.run_dirs == [a, b]
    np.testing.assert_allclose(ours.timesteps, [10, 20, 30])  # up to the shortest run
    np.testing.assert_allclose(ours.values, [[0, 1, 2], [2, 3, 4]])
    np.testing.assert_allclose(ours.mean, [1, 2, 3])
    np.testing.assert_allclose(ours.low, [0, 1, 2])  # the bootstrap of two seeds spans their range
    np.testing.assert_allclose(ours.high, [2, 3, 4])
    np.testing.assert_allclose(ours.std, [1, 1, 1])
    assert ours.has_band and not curves["mappo"].has_band
    assert np.isnan(curves["mappo"].low).all() and np.isnan(curves["mappo"].high).all()
    np.testing.assert_allclose(curves["mappo"].timesteps, [10, 15, 20])
    np.testing.assert_allclose(curves["mappo"].mean, [7, 8, 9])  # linear interpolation


def test_smoothing_before_averaging(tmp_path):
    a = write_run(tmp_path, "a", "ours", 0, [10, 20, 30, 40], [0.0, 2.0, 4.0, 6.0])
    curve = learning_curves([a], smooth=2, x_points=4)["ours"]
    np.testing.assert_allclose(curve.mean, [0, 1, 3, 5])


def test_success_rate_curve(tmp_path):
    a = write_run(tmp_path, "a", "ours", 0, [10, 20, 30, 40], [0] * 4, ["success", "collision", "success", "success"])
    curve = learning_curves([a], smooth=2, x_points=4, metric="success")["ours"]
    np.testing.assert_allclose(curve.mean, [1.0, 0.5, 0.5, 1.0])


def test_rolling_mean_hand_computed():
    np.testing.assert_allclose(rolling_mean(np.array([3.0, 1.0, 2.0, 6.0]), 3), [3.0, 2.0, 2.0, 3.0])
    np.testing.assert_allclose(rolling_mean(np.array([3.0, 1.0]), 10), [3.0, 2.0])


def test_read_monitor_sorts_and_keeps_metadata(tmp_path):
    run = write_run(tmp_path, "a", "ours", 0, [30, 10, 20], [3.0, 1.0, 2.0])
    monitor = read_monitor(run)
    assert monitor.metadata["n_worlds"] == 2 and len(monitor) == 3
    np.testing.assert_array_equal(monitor.columns["timesteps"], [10, 20, 30])
    np.testing.assert_array_equal(monitor.columns["r"], [1, 2, 3])


def test_incomplete_last_row_is_dropped_with_warning(tmp_path):
    run = write_run(tmp_path, "a", "ours", 0, [10, 20], [1.0, 2.0])
    with (run / "monitor.csv").open("a") as f:
        f.write("30,3.")
    with pytest.warns(UserWarning, match="incomplete last row"):
        monitor = read_monitor(run)
    assert len(monitor) == 2


def test_duplicate_seed_warns(tmp_path):
    a = write_run(tmp_path, "a", "ours", 0, [10, 20], [1.0, 2.0])
    b = write_run(tmp_path, "b", "ours", 0, [10, 20], [1.0, 2.0])
    with pytest.warns(UserWarning, match="share a seed"):
        learning_curves([a, b])


@pytest.mark.parametrize(
    ("content", "error", "match"),
    [
        (None, FileNotFoundError, r"run_x: no monitor\.csv"),
        ("", ValueError, "empty monitor"),
        ('#{"t_start": 0}\n', ValueError, "empty monitor"),
        ('#{"t_start": 0}\n' + HEADER + "\n", ValueError, "no episodes"),
        ("#{}\ntimesteps,l,t,outcome\n10,5,0.1,success\n", ValueError, r"run_x/monitor\.csv: missing column.*'r'"),
        ("#{}\ntimesteps,r,outcome\n10,abc,success\n20,1,success\n", ValueError, "data row 1"),
        ("#{}\ntimesteps,r,outcome\n10,nan,success\n20,1,success\n", ValueError, "'r' must be a finite"),
    ],
)
def test_bad_monitor_errors(tmp_path, content, error, match):
    run = tmp_path / "run_x"
    run.mkdir()
    (run / "config.yml").write_text("name: ours\nseed: 0\nenv: {n_agents: 2}\n")
    if content is not None:
        (run / "monitor.csv").write_text(content)
    with pytest.raises(error, match=match):
        plot_learning_curves([run], tmp_path / "out.png")
    assert not (tmp_path / "out.png").exists()


def test_missing_config_and_run_dir(tmp_path, runs):
    (runs[0] / "config.yml").unlink()
    with pytest.raises(FileNotFoundError, match=r"ours_s1: no config\.yml"):
        learning_curves(runs)
    with pytest.raises(FileNotFoundError, match="no such run dir"):
        learning_curves([tmp_path / "nowhere"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"smooth": 0}, "smooth"), ({"x_points": 1}, "x_points"), ({"out": "curves.xyz"}, "unknown image format"),
     ({"reps": 0}, "reps: must be an integer >= 1")],
)
def test_bad_settings(runs, tmp_path, kwargs, match):
    kwargs = {"out": tmp_path / "c.png", **kwargs}
    with pytest.raises(ValueError, match=match):
        plot_learning_curves(runs, **kwargs)


def test_no_run_dirs(tmp_path):
    with pytest.raises(ValueError, match="no run dirs"):
        plot_learning_curves([], tmp_path / "c.png")


# --- the safety panels and the seed band -------------------------------------------------------
def panels(fig) -> dict:
    return {ax.get_gid().removeprefix("panel:"): ax for ax in fig.axes}


def line(ax, name: str):
    (found,) = [ln for ln in ax.get_lines() if ln.get_gid() == f"mean:{name}"]
    return found


def bands(fig) -> list[str]:
    return sorted(c.get_gid() for ax in fig.axes for c in ax.collections if (c.get_gid() or "").startswith("band:"))


def test_four_panels_with_the_smoothing_window(runs):
    fig = curves_figure(runs, smooth=5)
    assert list(panels(fig)) == ["return", "success", "collision", "intervention"]
    for ax in fig.axes:
        assert "rolling mean over 5 world episodes" in ax.get_ylabel()
    assert [ax.get_title() for ax in fig.axes] == ["team episode return", "success rate", "collision rate",
                                                   "screen intervention rate"]


def test_collision_rate_curve_is_the_rolling_share_of_collisions(tmp_path):
    outcomes = ["collision", "success", "collision", "collision", "timeout"]
    run = write_run(tmp_path, "a", "ours", 0, [10, 20, 30, 40, 50], [0.0] * 5, outcomes)
    expected = [1.0, 0.5, 0.5, 1.0, 0.5]  # rolling mean over 2 of [1, 0, 1, 1, 0]
    np.testing.assert_allclose(learning_curves([run], smooth=2, x_points=5, metric="collision")["ours"].mean, expected)
    ax = panels(curves_figure([run], smooth=2, x_points=5))["collision"]
    np.testing.assert_allclose(line(ax, "ours").get_xdata(), [10, 20, 30, 40, 50])
    np.testing.assert_allclose(line(ax, "ours").get_ydata(), expected)
    np.testing.assert_allclose(line(panels(curves_figure([run], smooth=2, x_points=5))["success"], "ours").get_ydata(),
                               [0.0, 0.5, 0.5, 0.0, 0.0])


def test_intervention_rate_curve_skips_nan_episodes(tmp_path):
    run = write_run(tmp_path, "a", "ours", 0, [10, 20, 30, 40], [0.0] * 4, interventions=["0.1", "nan", "0.3", "0.5"])
    ax = panels(curves_figure([run], smooth=2, x_points=4))["intervention"]
    np.testing.assert_allclose(line(ax, "ours").get_ydata(), [0.1, 0.1, 0.3, 0.4])
    assert not [t for t in ax.texts if t.get_gid() == "missing"]


def test_config_without_screen_gets_no_intervention_line(tmp_path):
    ours = write_run(tmp_path, "a", "ours", 0, [10, 20], [0.0, 1.0], interventions=["0.2", "0.4"])
    mappo = write_run(tmp_path, "b", "mappo", 0, [10, 20], [0.0, 1.0])  # empty column: no screen
    old = tmp_path / "c"  # a monitor.csv from before the column existed
    old.mkdir()
    (old / "config.yml").write_text("name: old\nseed: 0\nenv: {n_agents: 2}\n")
    (old / "monitor.csv").write_text("#{}\ntimesteps,r,l,t,outcome\n10,1.0,5,0.1,success\n20,2.0,5,0.2,collision\n")
    axes = panels(curves_figure([ours, mappo, old], smooth=1))
    assert [ln.get_gid() for ln in axes["intervention"].get_lines()] == ["mean:ours"]
    assert [t.get_text() for t in axes["intervention"].texts] == ["no safety screen: mappo, old"]
    assert [ln.get_gid() for ln in axes["collision"].get_lines()] == ["mean:ours", "mean:mappo", "mean:old"]
    np.testing.assert_allclose(line(axes["collision"], "old").get_ydata()[[0, -1]], [0.0, 1.0])


def test_one_seed_draws_no_band_and_says_so(tmp_path):
    a = write_run(tmp_path, "a", "ours", 0, [10, 20, 30], [0.0, 1.0, 2.0])
    b = write_run(tmp_path, "b", "mappo", 0, [10, 20, 30], [1.0, 1.0, 1.0])
    fig = curves_figure([a, b], smooth=1)
    assert bands(fig) == []
    (legend,) = fig.legends
    assert legend.get_title().get_text() == "config (seeds)"
    assert [t.get_text() for t in legend.get_texts()] == ["ours (1 seed)", "mappo (1 seed)"]
    assert "min" not in legend.get_title().get_text()


def test_band_only_for_configs_with_several_seeds(runs):
    fig = curves_figure(runs, smooth=5, metrics=["return", "success"])
    assert bands(fig) == ["band:ours", "band:ours"]  # mappo has one seed
    (legend,) = fig.legends
    assert legend.get_title().get_text() == f"config (seeds); shaded: {SPREAD}"
    assert [t.get_text() for t in legend.get_texts()] == ["ours (3 seeds)", "mappo (1 seed)"]


def test_runs_of_one_name_must_be_seeds_of_one_config(tmp_path):
    a = write_run(tmp_path, "a", "ours", 0, [10, 20], [1.0, 2.0], n_agents=4)
    b = write_run(tmp_path, "b", "ours", 1, [10, 20], [1.0, 2.0], n_agents=6)
    with pytest.raises(ValueError, match=r"not seeds of one configuration: env.n_agents \(4 vs 6\)"):
        plot_learning_curves([a, b], tmp_path / "c.png")
    assert not (tmp_path / "c.png").exists()


def test_rolling_mean_leaves_out_nan():
    np.testing.assert_allclose(rolling_mean(np.array([np.nan, 2.0, np.nan, 4.0]), 2), [np.nan, 2.0, 2.0, 4.0])


def test_bad_metric(runs, tmp_path):
    with pytest.raises(ValueError, match="metric"):
        plot_learning_curves(runs, tmp_path / "c.png", metrics=["safety"])


# --- the interval band over seeds --------------------------------------------------------------
def band_collections(ax) -> dict:
    return {c.get_gid(): c for c in ax.collections if (c.get_gid() or "").startswith("band:")}


def seeds_of(root: Path, name: str, levels, ts=(10, 20, 30, 40)) -> list[Path]:
    """One run per level: constant return ``level`` at every episode."""
    return [write_run(root, f"{name}_{k}", name, k, list(ts), [level] * len(ts)) for k, level in enumerate(levels)]


def test_band_is_a_bootstrap_interval_of_the_mean(tmp_path):
    runs = seeds_of(tmp_path, "ours", [0.0, 1.0, 2.0, 3.0, 4.0])
    curve = learning_curves(runs, smooth=1, x_points=4, reps=300)["ours"]
    np.testing.assert_allclose(curve.mean, 2.0)
    assert (curve.low < 2.0).all() and (curve.high > 2.0).all()  # contains the mean
    assert (curve.low > 0.0).all() and (curve.high < 4.0).all()  # narrower than the seeds' range
    assert curve.low[0] == pytest.approx(2.0 - 1.96 * np.sqrt(2 / 5), abs=0.4)  # about mean - 1.96 sd / sqrt(n)


def test_band_shrinks_with_agreeing_seeds_and_vanishes_for_identical_ones(tmp_path):
    few = learning_curves(seeds_of(tmp_path, "few", [1.0, 2.0, 3.0]), smooth=1, x_points=4, reps=300)["few"]
    many = learning_curves(seeds_of(tmp_path, "many", [1.0, 2.0, 3.0, 2.0, 2.0, 2.0, 2.0]), smooth=1, x_points=4,
                           reps=300)["many"]
    assert ((many.high - many.low) < (few.high - few.low)).all()
    same = learning_curves(seeds_of(tmp_path, "same", [1.5, 1.5, 1.5]), smooth=1, x_points=4, reps=300)["same"]
    np.testing.assert_allclose(same.low, 1.5)
    np.testing.assert_allclose(same.high, 1.5)


def test_figure_draws_the_band_as_a_fill_between(tmp_path):
    runs = seeds_of(tmp_path, "ours", [0.0, 1.0, 2.0, 3.0]) + seeds_of(tmp_path, "solo", [5.0])
    fig = curves_figure(runs, smooth=1, x_points=4, metrics=["return"], reps=300)
    (ax,) = fig.axes
    found = band_collections(ax)
    assert list(found) == ["band:ours"]  # one seed: the line, no band
    assert isinstance(found["band:ours"], PolyCollection)
    curve = learning_curves(runs, smooth=1, x_points=4, reps=300)["ours"]
    ys = found["band:ours"].get_paths()[0].vertices[:, 1]
    assert ys.min() == pytest.approx(curve.low.min()) and ys.max() == pytest.approx(curve.high.max())
    assert curve.low.min() > 0.0 and curve.high.max() < 3.0  # not the seeds' range
    assert "95% bootstrap interval of the mean over seeds" in fig.legends[0].get_title().get_text()


def test_band_skips_grid_points_where_a_seed_has_no_figure():
    values = np.array([[0.1, np.nan, 0.3], [0.3, 0.2, 0.5]])
    low, high = seed_band(values, reps=200)
    assert np.isnan(low[1]) and np.isnan(high[1])
    np.testing.assert_allclose(low[[0, 2]], [0.1, 0.3])
    np.testing.assert_allclose(high[[0, 2]], [0.3, 0.5])
    assert np.isnan(seed_band(values[:1], reps=200)[0]).all()  # one seed: no band


def test_the_legend_is_below_the_panels_and_coinciding_lines_stay_apart(tmp_path):
    """Three screened configs with no collision draw three lines on y = 0: each its own style,
    markers at different points; one legend for the figure, covering no panel."""
    names = ("ours", "ours_no_gat", "ours_no_attention")
    runs = [write_run(tmp_path, name, name, 0, list(range(10, 1010, 10)), [1.0] * 100, ["success"] * 100)
            for name in names]
    fig = curves_figure(runs, smooth=5)
    assert all(ax.get_legend() is None for ax in fig.axes)
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == [f"{n} (1 seed)" for n in names]
    fig.canvas.draw()
    box = legend.get_window_extent()
    assert all(not box.overlaps(ax.get_window_extent()) for ax in fig.axes)
    lines = [line(panels(fig)["collision"], n) for n in names]
    assert all((ln.get_ydata() == 0).all() for ln in lines)  # the lines coincide...
    assert len({(ln.get_linestyle(), ln.get_marker()) for ln in lines}) == 3  # ...but are drawn apart
    starts = [ln.get_markevery()[0] for ln in lines]
    assert len(set(starts)) == 3  # and their markers sit at different timesteps
    assert len({ln.get_color() for ln in lines}) == 3
