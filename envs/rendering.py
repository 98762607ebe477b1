"""Matplotlib rendering of a :class:`envs.coop_nav.CoopNavEnv` and GIFs of whole episodes."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def draw(env: Any, fig: Any = None, show: bool = False) -> tuple[np.ndarray, Any]:
    """Draw the env's current state.

    Robots are disks with a heading line (red when a safety screen changed their action,
    grey once arrived), goals are crosses inside their arrival circle, LiDAR rays end at
    their hit points, dashed lines are communication edges (||p_i - p_j|| <= R_c).

    :param env: the (unwrapped) env, after ``reset``
    :param fig: a figure to reuse (from a previous call) or None
    :param show: show the figure in a window ("human" mode)
    :return: ``([H, W, 3]`` uint8 frame, the figure)
    """
    import matplotlib

    if not show:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    cfg, world = env.config, env.world
    if fig is None:
        fig = plt.figure(figsize=(5, 5 * cfg.height / cfg.width), dpi=100)
    fig.clf()
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.96))
    ax.set_xlim(-0.1, cfg.width + 0.1)
    ax.set_ylim(-0.1, cfg.height + 0.1)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for x, y, r in world.circles:
        ax.add_patch(Circle((x, y), r, color="0.35"))
    for poly in world.polygons:
        ax.add_patch(Polygon(poly, closed=True, color="0.35"))
    for line in world.lines:
        ax.plot(line[:, 0], line[:, 1], color="0.2", lw=2)
    n = cfg.n_agents
    colors = plt.get_cmap("tab10")(np.arange(n) % 10)
    pos, th = env.pose[:, :2], env.pose[:, 2]
    for i, j in zip(*np.nonzero(np.triu(env._dists <= cfg.comm_range, 1))):
        ax.plot(*pos[[i, j]].T, ls="--", lw=0.7, color="tab:blue", alpha=0.5)
    angles = th[:, None] + env.lidar.angles  # [N, B]
    hits = pos[:, None, :] + env._ranges[..., None] * np.stack([np.cos(angles), np.sin(angles)], -1)  # [N, B, 2]
    flags = env.screen_flags if env.screen_flags is not None else np.zeros(n, dtype=bool)
    for i in range(n):
        for p in hits[i]:
            ax.plot([pos[i, 0], p[0]], [pos[i, 1], p[1]], color=colors[i], lw=0.3, alpha=0.35)
        g = world.goals[i]
        ax.add_patch(Circle(g, cfg.arrival_distance, fill=False, ls=":", color=colors[i]))
        ax.plot(*g, marker="x", color=colors[i])
        face = "0.7" if env.arrived[i] else colors[i]
        ax.add_patch(Circle(pos[i], env.robot.radius, color=face, ec="red" if flags[i] else "k", lw=2 if flags[i] else 0.8))
        tip = pos[i] + 1.6 * env.robot.radius * np.array([np.cos(th[i]), np.sin(th[i])])
        ax.plot([pos[i, 0], tip[0]], [pos[i, 1], tip[1]], color="k", lw=1)
    ax.set_title(f"{cfg.name}  t={env.t}", fontsize=8, y=0.93)
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    if show:
        plt.pause(1.0 / env.metadata["render_fps"])
    return frame, fig


def episode_gif(
    env: Any,
    path: str | Path,
    policy: Callable[[dict], dict] | None = None,
    seed: int = 0,
    max_steps: int | None = None,
    every: int = 2,
    strip: str | Path | None = None,
    strip_frames: int = 5,
) -> dict:
    """Run one episode and write it as a GIF.

    :param env: a ``coop_nav_v0.parallel_env(render_mode="rgb_array")`` (or a wrapper of it)
    :param path: output ``.gif`` file
    :param policy: maps the observation dict to an action dict; None = uniformly random
    :param seed: reset seed
    :param max_steps: stop early after this many steps
    :param every: keep one frame in ``every``
    :param strip: also write a PNG strip of ``strip_frames`` evenly spaced frames (first and last included)
    :param strip_frames: frames in the strip
    :return: the last step's info of the first robot (outcome, length, ...)
    """
    from PIL import Image

    obs, info = env.reset(seed=seed)
    frames = [env.render()]
    first = env.possible_agents[0]
    last: dict = info[first]
    t = 0
    while env.agents and (max_steps is None or t < max_steps):
        actions = policy(obs) if policy else {a: env.action_space(a).sample() for a in env.agents}
        obs, _, _, _, infos = env.step(actions)
        last = infos[first]
        t += 1
        if t % every == 0 or not env.agents:
            frames.append(env.render())
    images = [Image.fromarray(f) for f in frames]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.gif")
    images[0].save(tmp, save_all=True, append_images=images[1:], duration=int(1000 * every / env.metadata["render_fps"]),
                   loop=0)
    tmp.replace(path)
    if strip is not None:
        picks = np.linspace(0, len(frames) - 1, min(strip_frames, len(frames))).round().astype(int)
        row = np.concatenate([frames[k] for k in picks], axis=1)  # [H, k W, 3]
        from gbsrl_sb3.atomic import atomic_write

        atomic_write(strip, lambda f: Image.fromarray(row).save(f, format="PNG"), mode="wb")
    return last
