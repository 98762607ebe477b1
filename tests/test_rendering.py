"""Frames and GIFs of envs.rendering: legend, title, scale, the collided and screened robots, GIF size.

The figure's artists are inspected (texts, gids, colours), not pixels.
"""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from PIL import Image

from envs import coop_nav_v0, rendering
from envs.rendering import END_HOLD_MS, GIF_COLORS, draw, episode_gif

GIF_BYTES_PER_FRAME = 2_000_000 / 201
"""The target, 2 MB for a default ``gbsrl render`` of a 400-step episode (201 frames), per frame."""
STAND = np.array([-1.0, 0.0], np.float32)  # v = v_min = 0, w = 0: the robot stays where it is


def by_gid(fig, gid: str) -> list:
    return fig.findobj(lambda a: a.get_gid() == gid)


@pytest.fixture
def env():
    env = coop_nav_v0.parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    yield env
    env.close()


def test_legend_explains_every_symbol(env):
    frame, fig = draw(env)
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert texts == [
        "robot k (line: heading)",
        "goal",
        "arrival circle (r = 0.3 m)",
        "arrived robot (stopped)",
        "screened: action replaced",
        "collided (label: what it hit)",
        "comm. edge (within R_c = 2 m)",
        "LiDAR hit point (range 3.5 m)",
        "obstacle / wall",
    ]
    assert len(fig.legends[0].legend_handles) == len(texts)
    width, height = np.round(fig.get_size_inches() * fig.dpi).astype(int)
    assert frame.shape == (height, width, 3) and frame.dtype == np.uint8
    assert width % 2 == 0 and height % 2 == 0


@pytest.mark.parametrize(("lidar", "entry"), [("rays", "LiDAR ray (range 3.5 m)"), ("none", None)])
def test_legend_follows_the_lidar_mode(env, lidar, entry):
    _, fig = draw(env, lidar=lidar)
    lidar_texts = [t.get_text() for t in fig.legends[0].get_texts() if "LiDAR" in t.get_text()]
    assert lidar_texts == ([entry] if entry else [])


def test_bad_lidar_mode(env):
    with pytest.raises(ValueError, match="lidar"):
        draw(env, lidar="beams")


def test_title_names_scenario_step_and_robots(env):
    for _ in range(3):
        env.step(dict.fromkeys(env.agents, STAND))
    _, fig = draw(env, caption="policy: runs/ours/seed0")
    first, second = fig.axes[0].get_title(loc="left").splitlines()
    assert first == "scenario: random · step 3 / 400 · 4 robots"
    assert second == "policy: runs/ours/seed0 · 0 / 4 arrived"


def test_env_render_uses_the_same_frame(env):
    frame = env.render()
    assert env._fig.axes[0].get_title(loc="left").startswith("scenario: random · step 0 / 400")
    assert env._fig.legends and frame.shape == draw(env)[0].shape


def test_scale_bar_and_ticks_in_metres(env):
    _, fig = draw(env)
    ax = fig.axes[0]
    (bar,) = by_gid(fig, "scale_bar")
    (label,) = by_gid(fig, "scale_bar_label")
    x, y = bar.get_xdata(), bar.get_ydata()
    assert x[-1] - x[0] == pytest.approx(1.0) and label.get_text() == "1 m"
    assert ax.get_ylim()[0] < y[0] < 0  # in the strip under the world, not over robots
    np.testing.assert_allclose(ax.get_xticks(), np.arange(7))
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    # the same metre on screen along x and y (aspect equal), as long as the bar
    (x0, y0), (x1, y1) = ax.transData.transform([(0, 0), (1, 1)])
    assert x1 - x0 == pytest.approx(y1 - y0)


def test_collided_robots_are_marked_with_what_they_hit(env):
    env.pose[0, :2] = env.pose[1, :2] + [0.15, 0.0]  # robots 0 and 1 overlap (radius 0.105)
    env.pose[2, :2] = [0.05, 3.0]  # robot 2 touches the left wall
    _, _, _, _, infos = env.step(dict.fromkeys(env.agents, STAND))
    assert infos["robot_0"]["outcome"] == "collision"
    assert [infos[f"robot_{i}"]["collided_with"] for i in range(4)] == ["robot_1", "robot_0", "wall", ""]
    _, fig = draw(env)
    stars = by_gid(fig, "collision")
    np.testing.assert_allclose(sorted((s.get_xdata()[0], s.get_ydata()[0]) for s in stars),
                               sorted(map(tuple, env.pose[:3, :2])))
    assert sorted(t.get_text() for t in by_gid(fig, "collision_label")) == ["robot_0 hit robot_1", "robot_2 hit wall"]
    status = fig.axes[0].get_title(loc="left").splitlines()[1]
    assert status == "0 / 4 arrived · collision: robot_0 hit robot_1; robot_2 hit wall"


def test_no_collision_no_marker(env):
    _, fig = draw(env)
    assert not by_gid(fig, "collision") and not by_gid(fig, "collision_label")


def test_screened_and_arrived_robots(env):
    env.screen_flags = np.array([False, True, False, False])
    env.arrived[2] = True
    _, fig = draw(env)
    disks = [by_gid(fig, f"robot_{i}")[0] for i in range(4)]
    assert [d.get_edgecolor() for d in disks] == [to_rgba("k"), to_rgba("red"), to_rgba("k"), to_rgba("k")]
    assert disks[1].get_linewidth() > disks[0].get_linewidth()
    assert disks[2].get_facecolor() == to_rgba(rendering.ARRIVED_COLOR)
    assert disks[0].get_facecolor() != to_rgba(rendering.ARRIVED_COLOR)


def test_comm_edges_are_the_pairs_within_range(env):
    _, fig = draw(env)
    dashed = [c for c in fig.axes[0].collections if c.get_linestyle()[0][1] is not None]  # a dash pattern
    pairs = int(np.triu(env.dists <= env.config.comm_range, 1).sum())
    assert sum(len(c.get_segments()) for c in dashed) == pairs


def test_gif_is_small_and_holds_the_last_frame(tmp_path, monkeypatch):
    captions = []
    real_draw = rendering.draw
    monkeypatch.setattr(rendering, "draw", lambda *a, **k: (captions.append(k.get("caption")), real_draw(*a, **k))[1])
    env = coop_nav_v0.parallel_env(render_mode="rgb_array", t_max=20)
    out = tmp_path / "ep.gif"
    info = episode_gif(env, out, seed=0, every=1, strip=tmp_path / "strip.png", strip_frames=3)  # random actions
    assert info["outcome"] == "timeout" and info["episode_length"] == 20
    assert set(captions) == {"actions: uniformly random"}
    with Image.open(out) as gif:
        frames = gif.n_frames
        durations = []
        for k in range(frames):
            gif.seek(k)
            durations.append(gif.info["duration"])
        width = gif.size[0]
    assert frames == 21  # t = 0 .. 20, none identical (the step counter changes)
    assert out.stat().st_size < GIF_BYTES_PER_FRAME * frames
    assert durations == [100] * 20 + [END_HOLD_MS]
    with Image.open(tmp_path / "strip.png") as strip:
        assert 2 * width < strip.size[0] < 3 * width  # the legend is drawn once, on the last frame
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.gif", "strip.png"]  # no temporary file left


def test_gif_frames_share_a_small_palette_and_are_reproducible(tmp_path):
    env = coop_nav_v0.parallel_env(render_mode="rgb_array", t_max=4)
    a, b = tmp_path / "a.gif", tmp_path / "b.gif"
    episode_gif(env, a, seed=3, every=2)
    episode_gif(env, b, seed=3, every=2)
    assert a.read_bytes() == b.read_bytes()  # the random actions are seeded too
    with Image.open(a) as gif:
        assert gif.n_frames == 3
        for k in range(gif.n_frames):
            gif.seek(k)
            assert len(gif.convert("RGB").getcolors(GIF_COLORS + 1) or ()) <= GIF_COLORS


def test_policy_frames_have_no_random_caption(tmp_path, monkeypatch):
    captions = []
    real_draw = rendering.draw
    monkeypatch.setattr(rendering, "draw", lambda *a, **k: (captions.append(k.get("caption")), real_draw(*a, **k))[1])
    env = coop_nav_v0.parallel_env(render_mode="rgb_array", t_max=2)
    episode_gif(env, tmp_path / "p.gif", policy=lambda obs: dict.fromkeys(obs, STAND), every=1)
    episode_gif(env, tmp_path / "q.gif", policy=lambda obs: dict.fromkeys(obs, STAND), every=1, caption="policy: x")
    assert captions == [None] * 3 + ["policy: x"] * 3


@pytest.mark.parametrize("every", [0, 1.5, True])
def test_bad_every(tmp_path, every):
    env = coop_nav_v0.parallel_env(render_mode="rgb_array", t_max=2)
    with pytest.raises(ValueError, match="every"):
        episode_gif(env, tmp_path / "x.gif", every=every)
