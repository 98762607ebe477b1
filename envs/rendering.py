"""Matplotlib rendering of a :class:`envs.coop_nav.CoopNavEnv` and small GIFs of whole episodes.

A frame shows the world in metres (axis ticks and a scale bar), a title that names the scenario,
the step and the robot count, a status line (robots arrived, the outcome on the last frame,
what the actions come from when the caller says so) and a legend that explains every symbol:

- a robot is a disk in its own colour with a heading line and its index next to it;
- its goal is a cross of the same colour inside the dotted arrival circle;
- grey fill: the robot has arrived (it stopped and stays as an obstacle);
- red outline: a safety screen replaced the robot's action this step (``env.screen_flags``);
- gold star and a "hit ..." label: the robot collided, with what (``env.collided_with``);
- dashed blue line: communication edge, two robots within R_c of each other;
- dots of the robot's colour: where its LiDAR rays hit something (``lidar="hits"``, the
  default), or thin lines up to the hit points (``lidar="rays"``), or nothing (``"none"``);
- dark grey: obstacles and walls.

:func:`episode_gif` plays one episode and writes it as a GIF with one fixed colour palette and
Pillow's delta frames (only the pixels that changed are stored, the others transparent), and
draws the LiDAR as hit points by default: a 400-step episode (201 frames with ``every=2``) takes
well under a megabyte. ``lidar="rays"`` makes GIFs of moving robots several times larger.
Drawing uses matplotlib's Agg canvas directly (no display, no change of the global backend)
unless the frame is shown in a window (``render_mode="human"``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

FRAME_DPI = 80
"""Resolution of frames (a 6 m x 6 m world gives a 566 x 430 pixel frame)."""
GIF_COLORS = 64
"""Colours of the palette that every GIF frame shares."""
END_HOLD_MS = 1500
"""How long a GIF shows its last frame (the outcome) before it loops."""

OBSTACLE_COLOR = "0.35"
ARRIVED_COLOR = "0.7"
SCREENED_COLOR = "red"
COLLISION_COLOR = "gold"
EDGE_COLOR = "tab:blue"
ROBOT_CMAP = "tab10"
LIDAR_MODES = ("hits", "rays", "none")
LIDAR = "hits"
"""How frames show the LiDAR (see :func:`draw`): dots at the hit points keep GIFs small."""
RAY_LIGHTEN = 0.7
"""LiDAR rays are the robot's colour mixed with this share of white."""

# layout of a frame, inches
_AXES_MAX = 4.4  # the world's longer side
_LEFT, _BOTTOM, _TOP, _GAP, _LEGEND_W, _RIGHT = 0.5, 0.42, 0.55, 0.15, 2.25, 0.05
_LEGEND_H = 1.8  # room the legend needs (9 entries)
_MARGIN = 0.1  # metres of white around the world
_STRIP = 0.5  # metres below the world that hold the scale bar


def _scene(env: Any) -> Any:
    """The episode's scenario: a mixture's drawn component (``env.scene``), else ``env.config``."""
    return getattr(env, "scene", env.config)


def _arrival(env: Any) -> float:
    """The episode's arrival distance (drawn per episode with ``arrival_distances``)."""
    return getattr(env, "arrival_distance", _scene(env).arrival_distance)


def legend_labels(env: Any, lidar: str = LIDAR) -> list[str]:
    """The legend's entries for an env, in order (what tests look for)."""
    cfg = _scene(env)
    labels = [
        "robot k (line: heading)",
        "goal",
        f"arrival circle (r = {_arrival(env):g} m)",
        "arrived robot (stopped)",
        "screened: action replaced",
        "collided (label: what it hit)",
        f"comm. edge (within R_c = {cfg.comm_range:g} m)",
    ]
    if lidar != "none":
        labels.append(f"LiDAR {'hit point' if lidar == 'hits' else 'ray'} (range {env.lidar.r_max:g} m)")
    return [*labels, "obstacle / wall"]


def frame_title(env: Any) -> str:
    """First title line: what the picture is (scenario, step of T_max, robot count)."""
    cfg = _scene(env)
    return f"scenario: {cfg.name} · step {env.t} / {cfg.t_max} · {cfg.n_agents} robots"


def collision_parts(env: Any) -> list[tuple[int, str]]:
    """``[(i, "robot_i hit wall"), ...]`` for the robots colliding now (``env.collided_with``);
    a robot-robot contact is named once, by the robot of lower index."""
    hits = getattr(env, "collided_with", None) or []
    names = list(getattr(env, "possible_agents", None) or [f"robot_{i}" for i in range(len(hits))])
    parts, seen = [], set()
    for i, what in enumerate(hits):
        others = [o for o in what.split(", ") if o and (o, names[i]) not in seen]
        seen.update((names[i], o) for o in others)
        if others:
            parts.append((i, f"{names[i]} hit {', '.join(others)}"))
    return parts


def collision_text(env: Any) -> str:
    """``"robot_0 hit wall; robot_1 hit robot_2"`` for the robots colliding now ("" when none)."""
    return "; ".join(text for _, text in collision_parts(env))


def status_text(env: Any, caption: str | None = None) -> str:
    """Second title line: the caption (e.g. where the actions come from), robots arrived, the outcome."""
    n = env.scene.n_agents if hasattr(env, "scene") else env.config.n_agents  # the episode's robots
    parts = [caption] if caption else []
    parts.append(f"{int(np.sum(env.arrived[:n]))} / {n} arrived")
    hit = collision_text(env)
    if hit:
        parts.append(f"collision: {hit}")
    elif bool(np.all(env.arrived)):
        parts.append("success")
    elif env.t >= _scene(env).t_max:
        parts.append("timeout")
    return " · ".join(parts)


def _layout(cfg: Any) -> tuple[tuple[float, float], tuple[float, float, float, float], tuple[float, float]]:
    """Figure size, axes rectangle (figure fractions) and legend anchor for a world."""
    span_x, span_y = cfg.width + 2 * _MARGIN, cfg.height + _MARGIN + _STRIP
    scale = _AXES_MAX / max(span_x, span_y)  # inches per metre
    ax_w, ax_h = span_x * scale, span_y * scale
    body = max(ax_h, _LEGEND_H)
    fig_w, fig_h = _LEFT + ax_w + _GAP + _LEGEND_W + _RIGHT, _BOTTOM + body + _TOP
    rect = (_LEFT / fig_w, (_BOTTOM + (body - ax_h) / 2) / fig_h, ax_w / fig_w, ax_h / fig_h)
    return (fig_w, fig_h), rect, ((_LEFT + ax_w + _GAP) / fig_w, (_BOTTOM + body / 2) / fig_h)


def _figure(fig: Any, size: tuple[float, float], dpi: int, show: bool) -> Any:
    """Reuse ``fig`` (resized) or make one: an Agg figure, or a pyplot window when shown.
    The size is rounded to an even number of pixels each way (what video encoders want)."""
    size = tuple(2 * round(v * dpi / 2) / dpi for v in size)
    if fig is None:
        if show:
            import matplotlib.pyplot as plt

            fig = plt.figure(figsize=size, dpi=dpi)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            fig = Figure(figsize=size, dpi=dpi)
            FigureCanvasAgg(fig)
    fig.clf()
    if tuple(fig.get_size_inches()) != size or fig.dpi != dpi:
        fig.set_dpi(dpi)
        fig.set_size_inches(*size)
    return fig


def _legend_handles(lidar: str) -> list[Any]:
    """Proxy artists of the legend, one per entry of :func:`legend_labels`."""
    from matplotlib.colors import to_rgb
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    disc = {"marker": "o", "ls": "none", "ms": 8, "mec": "k", "mew": 0.8}
    handles = [
        Line2D([], [], mfc="tab:blue", **disc),
        Line2D([], [], marker="x", ls="none", color="k", ms=6),
        Line2D([], [], marker="o", ls="none", ms=11, mfc="none", mec="k", mew=0.8),
        Line2D([], [], **{**disc, "mfc": ARRIVED_COLOR}),
        Line2D([], [], **{**disc, "mfc": "white", "mec": SCREENED_COLOR, "mew": 2}),
        Line2D([], [], marker="*", ls="none", ms=13, mfc=COLLISION_COLOR, mec="k", mew=0.8),
        Line2D([], [], ls="--", lw=1, color=EDGE_COLOR),
    ]
    if lidar == "hits":
        handles.append(Line2D([], [], marker="o", ls="none", ms=2.5, mew=0, color="tab:blue"))
    elif lidar == "rays":
        handles.append(Line2D([], [], lw=0.8, color=np.asarray(to_rgb("tab:blue")) * (1 - RAY_LIGHTEN) + RAY_LIGHTEN))
    return [*handles, Patch(color=OBSTACLE_COLOR)]


def draw(env: Any, fig: Any = None, show: bool = False, caption: str | None = None,
         dpi: int = FRAME_DPI, lidar: str = LIDAR) -> tuple[np.ndarray, Any]:
    """Draw the env's current state (see the module docstring for what the symbols mean).

    Artists that tests look for carry a ``gid``: ``"robot_<i>"`` (disk), ``"collision"`` (star
    of a collided robot), ``"collision_label"`` ("hit ..." text), ``"scale_bar"`` and
    ``"scale_bar_label"``; the legend is ``fig.legends[0]``, the title ``ax.get_title("left")``.

    :param env: the (unwrapped) env, after ``reset``
    :param fig: a figure to reuse (from a previous call) or None
    :param show: show the figure in a window ("human" mode)
    :param caption: put first on the status line, e.g. ``"actions: uniformly random"``
    :param dpi: frame resolution
    :param lidar: ``"hits"`` (a dot where a ray hit something), ``"rays"`` (every ray up to its
        hit point; GIFs of moving robots get several times larger) or ``"none"``
    :return: ``([H, W, 3]`` uint8 frame, the figure)
    """
    if lidar not in LIDAR_MODES:
        raise ValueError(f"lidar: must be one of {LIDAR_MODES}, got {lidar!r}")
    import matplotlib
    from matplotlib.collections import LineCollection
    from matplotlib.colors import to_rgb
    from matplotlib.patches import Circle, Polygon

    cfg, world = _scene(env), env.world
    size, rect, legend_at = _layout(cfg)
    fig = _figure(fig, size, dpi, show)
    ax = fig.add_axes(rect)
    ax.set_xlim(-_MARGIN, cfg.width + _MARGIN)
    ax.set_ylim(-_STRIP, cfg.height + _MARGIN)
    ax.set_aspect("equal")
    step = 1 if max(cfg.width, cfg.height) <= 8 else 2
    ax.set_xticks(np.arange(0, cfg.width + 1e-9, step))
    ax.set_yticks(np.arange(0, cfg.height + 1e-9, step))
    ax.tick_params(labelsize=7, length=2, pad=1)
    ax.set_xlabel("x [m]", fontsize=7, labelpad=1)
    ax.set_ylabel("y [m]", fontsize=7, labelpad=1)

    # scale bar in the strip under the world
    bar = 1.0 if cfg.width >= 3 else 0.5
    y_bar = -0.6 * _STRIP
    ax.plot([0, bar], [y_bar, y_bar], color="k", lw=2.5, solid_capstyle="butt", gid="scale_bar")
    ax.text(bar + 0.1, y_bar, f"{bar:g} m", fontsize=7, va="center", gid="scale_bar_label")

    for x, y, r in world.circles:
        ax.add_patch(Circle((x, y), r, color=OBSTACLE_COLOR))
    for poly in world.polygons:
        ax.add_patch(Polygon(poly, closed=True, color=OBSTACLE_COLOR))
    for line in world.lines:
        ax.plot(line[:, 0], line[:, 1], color=OBSTACLE_COLOR, lw=2)

    n, r_robot = cfg.n_agents, env.robot.radius
    colors = np.asarray([to_rgb(c) for c in matplotlib.colormaps[ROBOT_CMAP](np.arange(n) % 10)])  # [N, 3]
    pos, th, ranges = env.pose[:n, :2], env.pose[:n, 2], env.ranges[:n]  # the episode's robots (the rest are absent)
    edges = [pos[[i, j]] for i, j in zip(*np.nonzero(np.triu(env.dists[:n, :n] <= cfg.comm_range, 1)))]
    if edges:
        ax.add_collection(LineCollection(edges, colors=EDGE_COLOR, linestyles="--", linewidths=1, alpha=0.8))
    angles = th[:, None] + env.lidar.angles  # [N, B]
    hits = pos[:, None, :] + ranges[..., None] * np.stack([np.cos(angles), np.sin(angles)], -1)  # [N, B, 2]
    if lidar == "rays":
        rays = np.stack([np.broadcast_to(pos[:, None, :], hits.shape), hits], axis=2).reshape(-1, 2, 2)  # [N B, 2, 2]
        light = colors * (1 - RAY_LIGHTEN) + RAY_LIGHTEN  # [N, 3]
        ax.add_collection(LineCollection(rays, colors=np.repeat(light, hits.shape[1], axis=0), linewidths=0.5,
                                         antialiaseds=False))
    elif lidar == "hits":
        seen = ranges < env.lidar.r_max - 1e-6  # [N, B] rays that hit something
        ax.scatter(hits[seen][:, 0], hits[seen][:, 1], s=6, c=np.repeat(colors, seen.sum(1), axis=0), linewidths=0,
                   zorder=3)
    flags = env.screen_flags if getattr(env, "screen_flags", None) is not None else np.zeros(n, dtype=bool)
    hit_with = list(getattr(env, "collided_with", None) or [""] * n)
    ax.scatter(world.goals[:n, 0], world.goals[:n, 1], marker="x", c=colors, s=30, linewidths=1.2, zorder=3)
    tips = pos + 1.6 * r_robot * np.stack([np.cos(th), np.sin(th)], -1)  # [N, 2]
    ax.add_collection(LineCollection(np.stack([pos, tips], 1), colors="k", linewidths=1, zorder=5))
    for i in range(n):
        arrival = _arrival(env)
        ax.add_patch(Circle(world.goals[i], arrival, fill=False, ls=":", color=colors[i], zorder=3))
        face = ARRIVED_COLOR if env.arrived[i] else colors[i]
        edge, lw = (SCREENED_COLOR, 2.0) if flags[i] else ("k", 0.8)
        ax.add_patch(Circle(pos[i], r_robot, facecolor=face, edgecolor=edge, lw=lw, zorder=4, gid=f"robot_{i}"))
        ax.text(pos[i, 0] + 1.1 * r_robot, pos[i, 1] + 1.1 * r_robot, str(i), fontsize=6, zorder=6)
        if hit_with[i]:  # a burst behind the disk
            ax.plot(*pos[i], marker="*", ms=24, mfc=COLLISION_COLOR, mec="k", mew=0.8, ls="none", zorder=3.5,
                    gid="collision")
    for i, text in collision_parts(env):  # under the robot, kept inside the world near its sides
        x = pos[i, 0] / cfg.width
        ha = "left" if x < 0.25 else "right" if x > 0.75 else "center"
        ax.text(pos[i, 0], pos[i, 1] - 2.8 * r_robot, text, fontsize=7, ha=ha, va="top", zorder=8,
                gid="collision_label", bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "k", "lw": 0.5})

    ax.set_title(f"{frame_title(env)}\n{status_text(env, caption)}", loc="left", fontsize=8.5, pad=4)
    fig.legend(_legend_handles(lidar), legend_labels(env, lidar), loc="center left", bbox_to_anchor=legend_at, frameon=False,
               fontsize=7.5, handlelength=1.6, borderaxespad=0, labelspacing=0.7)
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    if show:
        import matplotlib.pyplot as plt

        plt.pause(1.0 / env.metadata["render_fps"])
    return frame, fig


# --- GIF -----------------------------------------------------------------------------------
def _known_colors() -> list[tuple[int, int, int]]:
    """Colours the frames are drawn with, so that the shared palette holds them exactly."""
    import matplotlib
    from matplotlib.colors import to_rgb

    robots = [to_rgb(c) for c in matplotlib.colormaps[ROBOT_CMAP](np.arange(10))]
    base = ["white", "black", OBSTACLE_COLOR, ARRIVED_COLOR, SCREENED_COLOR, COLLISION_COLOR, EDGE_COLOR]
    rgb = [to_rgb(c) for c in base] + robots + [tuple(np.asarray(c) * (1 - RAY_LIGHTEN) + RAY_LIGHTEN) for c in robots]
    return list(dict.fromkeys(tuple(round(255 * float(v)) for v in c) for c in rgb))


def gif_palette(frame: np.ndarray, colors: int = GIF_COLORS) -> Any:
    """A ``P`` image whose palette is the drawing colours plus the commonest others of ``frame``
    (the blends of anti-aliasing), ``colors`` in all."""
    from PIL import Image

    known = _known_colors()
    if colors < len(known) + 2:
        raise ValueError(f"colors: must be >= {len(known) + 2} (the drawing colours and some blends), got {colors}")
    extra = Image.fromarray(frame).quantize(colors - len(known), method=Image.Quantize.MEDIANCUT,
                                            dither=Image.Dither.NONE)
    flat = [v for c in known for v in c] + extra.getpalette()[: 3 * (colors - len(known))]
    palette = Image.new("P", (1, 1))
    palette.putpalette(flat)
    return palette


def episode_gif(
    env: Any,
    path: str | Path,
    policy: Callable[[dict], dict] | None = None,
    seed: int = 0,
    max_steps: int | None = None,
    every: int = 2,
    strip: str | Path | None = None,
    strip_frames: int = 5,
    caption: str | None = None,
    dpi: int = FRAME_DPI,
    colors: int = GIF_COLORS,
    lidar: str = LIDAR,
) -> dict:
    """Run one episode and write it as a small GIF.

    Every frame is mapped (no dithering) onto one palette: the drawing colours plus the commonest
    anti-aliasing blends of the first frame; Pillow then stores each frame as the rectangle that
    changed, unchanged pixels transparent. The last frame stays :data:`END_HOLD_MS` on screen.

    :param env: a ``coop_nav_v0.parallel_env(...)`` (or a wrapper of it); its render mode does not matter
    :param path: output ``.gif`` file
    :param policy: maps the observation dict to an action dict; None = uniformly random
    :param seed: reset seed
    :param max_steps: stop early after this many steps
    :param every: keep one frame in ``every`` (the first and last are always kept)
    :param strip: also write a PNG strip of ``strip_frames`` evenly spaced frames (first and last
        included; only the last keeps the legend)
    :param strip_frames: frames in the strip
    :param caption: first item of each frame's status line, e.g. ``"policy: runs/ours/seed0"``;
        default ``"actions: uniformly random"`` without a policy, none with one
    :param dpi: frame resolution
    :param colors: palette size (at most 255: one index is left for transparency)
    :param lidar: how the LiDAR is drawn, see :func:`draw`
    :return: the last step's info of the first robot (outcome, length, ...)
    """
    from PIL import Image

    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ValueError(f"every: must be an integer >= 1 (keep one frame in every), got {every!r}")
    if not 2 <= colors <= 255:
        raise ValueError(f"colors: must be in [2, 255], got {colors}")
    if caption is None and policy is None:
        caption = "actions: uniformly random"
    base = getattr(env, "unwrapped", env)
    for space in {id(s): s for s in map(env.action_space, env.possible_agents)}.values():
        space.seed(seed)  # reproducible random actions
    obs, info = env.reset(seed=seed)
    fig = None
    rgb: list[np.ndarray] = []  # kept only for a strip
    images: list[Any] = []
    palette = None

    def grab() -> None:
        nonlocal fig, palette
        frame, fig = draw(base, fig, caption=caption, dpi=dpi, lidar=lidar)
        if palette is None:
            palette = gif_palette(frame, colors)
        images.append(Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE))
        if strip is not None:
            rgb.append(frame)

    grab()
    first = env.possible_agents[0]
    last: dict = info[first]
    t = 0
    while env.agents and (max_steps is None or t < max_steps):
        actions = policy(obs) if policy else {a: env.action_space(a).sample() for a in env.agents}
        obs, _, _, _, infos = env.step(actions)
        last = infos[first]
        t += 1
        if t % every == 0 or not env.agents or (max_steps is not None and t >= max_steps):
            grab()
    step_ms = int(1000 * every / env.metadata["render_fps"])
    durations = [step_ms] * (len(images) - 1) + [max(step_ms, END_HOLD_MS)]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.gif")
    images[0].save(tmp, save_all=True, append_images=images[1:], duration=durations, loop=0, optimize=True)
    tmp.replace(path)
    if strip is not None:
        picks = np.linspace(0, len(rgb) - 1, min(strip_frames, len(rgb))).round().astype(int)
        cut = int(_layout(base.config)[2][0] * rgb[0].shape[1])  # where the legend starts: only the last frame keeps it
        row = np.concatenate([rgb[k][:, :cut] for k in picks[:-1]] + [rgb[picks[-1]]], axis=1)  # [H, W', 3]
        from gbsrl_sb3.atomic import atomic_write

        atomic_write(strip, lambda f: Image.fromarray(row).save(f, format="PNG", optimize=True), mode="wb")
    return last
