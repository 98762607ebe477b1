"""Zero-shot to more robots than a policy was built for: a larger layout, a larger world.

The weights of the attention actor and the GAT critic do not depend on N_max (every slot is
read by the same layers), so a policy trained with ``n_max = 8`` runs on ``n_max = 32`` rows
once it is rebuilt for them (:func:`with_layout`). The MLP ablations flatten the slots: an MLP
actor cannot (a clear error); an MLP critic is not needed to act, so its weights are left out
with a warning (the rebuilt policy acts as trained; its value estimates are meaningless).

:func:`grown_world` gives the scenario keys of a world with N robots at the *training density*:
both sides grow by ``sqrt(N / N_train)`` and the random layout's obstacle counts by
``N / N_train``, so robots and obstacles per square metre stay those of training; goal distances,
LiDAR and R_c are unchanged, and the observation keeps the training world's position scale
(``position_scale``), so relative goals and poses read as in training. That is the ``density``
rule, the default. The ``task`` rule (:data:`RULES`) keeps, besides the density, the training
task of every robot (``docs/evaluation.md``, "Zero-shot to many robots"):

- **the world** is a grid of training-sized tiles (``random.tile``, ``round(sqrt(N / N_train))``
  per side), each drawn as a training world without its walls: its share of the obstacles, and
  robots ``t, t + T, ...``, their starts and goals inside it with the training margins, so every
  robot's start-goal distance follows the training distribution (2 - 5 m for ``random``); its
  own position reads about its tile's centre, in the training range;
- **the time limit** grows with the longest trip the world can hold relative to training:
  ``t_max = t_max_train * max(1, d_max(N) / d_max_train)``, which is ``t_max_train`` for the
  tiled random layout (``d_max = random.max_goal_distance``) and ``t_max_train * sqrt(N / N_train)``
  for the swap layout (``d_max = 2 * swap.radius``);
- **the rows** are the ego and its K nearest robots within R_c (``max_neighbours``, default
  ``n_max_train - 1``: the trained layout's own slot count), O(N) per step instead of O(N^3).

The ``task_world`` rule is the ``task`` rule with the time limit of the world instead of the trip,
``t_max = t_max_train * sqrt(N / N_train)`` (the world's side): a team succeeds only when its
slowest robot arrives, and the slowest of N robots that each wait in jams, or escape them
(``liveness: escape``), needs more than the training time limit though no trip is longer.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from gymnasium import spaces

from envs.scenario import ScenarioConfig
from gbsrl_sb3.layout import ObsLayout

CRITIC_PREFIXES = ("vf_features_extractor", "mlp_extractor.value_net", "value_net", "critic", "value_head")
"""State-dict keys of the value side of a policy, not needed to act."""
RULES = ("density", "task", "task_world")
"""Rules of :func:`grown_world`: the training density alone; the density and every robot's training
task; the same with the time limit grown with the world's side."""


def grown_world(train: ScenarioConfig, n_agents: int, rule: str = "density",
                max_neighbours: int | None = None) -> dict[str, Any]:
    """Scenario overrides for ``n_agents`` robots at the robot and obstacle density of ``train``.

    :param train: the training scenario
    :param n_agents: robots in the grown world (more than ``train.n_agents``)
    :param rule: ``density`` (today's protocol), ``task`` (also every robot's training task:
        tiles, the time limit of the longest trip, nearest rows; the module docstring) or
        ``task_world`` (``task`` with ``t_max`` grown with the world's side)
    :param max_neighbours: K of the nearest rows (``n_max = K + 1``); None: full rows with
        ``density``, ``train.n_max - 1`` with ``task``
    :return: overrides for :func:`envs.scenario.load_scenario`: ``n_agents``, ``n_max``,
        ``width``, ``height``, ``position_scale``, for the random layout the obstacle counts; with
        ``task`` or ``max_neighbours`` also ``max_neighbours``, with ``task`` ``t_max`` and ``random.tile``
    """
    if rule not in RULES:
        raise ValueError(f"rule: {rule!r} is not one of {list(RULES)}")
    out = _density_world(train, n_agents)
    k = max_neighbours if max_neighbours is not None or rule == "density" else max(train.n_max - 1, 1)
    if k is not None:
        out.update(max_neighbours=k, n_max=k + 1)
    if rule != "density":
        out.update(_task_keys(train, out))
    if rule == "task_world":
        out["t_max"] = max(out["t_max"], math.ceil(train.t_max * math.sqrt(n_agents / train.n_agents)))
    return out


def _task_keys(train: ScenarioConfig, grown: dict[str, Any]) -> dict[str, Any]:
    """The ``task`` rule's keys on top of a density-grown world: tiles and the time limit."""
    if train.layout == "random":
        if train.random.tile is not None:
            raise ValueError("rule: the task rule tiles the training world; a training world already tiled "
                             f"(random.tile={list(train.random.tile)}) grows with the density rule")
        return {"random": {**grown["random"], "tile": [train.width, train.height]}, "t_max": train.t_max}
    d_max = 2 * grown["swap"]["radius"]  # the swap: every trip is a diameter of the ring
    return {"t_max": math.ceil(train.t_max * max(1.0, d_max / (2 * train.swap.radius)))}


def trip_bounds(world: ScenarioConfig) -> tuple[float, float]:
    """The shortest and longest start-goal distance a world of the random or swap layout draws (metres).

    :param world: a scenario of the ``random`` or ``swap`` layout
    """
    if world.layout == "swap":
        return 2 * world.swap.radius, 2 * world.swap.radius
    return world.random.min_goal_distance, world.random.max_goal_distance


def _density_world(train: ScenarioConfig, n_agents: int) -> dict[str, Any]:
    """The density rule's overrides (see :func:`grown_world`)."""
    if n_agents <= train.n_agents:
        raise ValueError(f"n_agents: a grown world holds more robots than training ({train.n_agents}), got {n_agents}")
    if train.layout not in ("random", "swap"):
        raise ValueError(f"scale_world: the {train.layout!r} layout has a fixed geometry; only the random and swap "
                         "layouts grow with N (evaluate it at its own size, or on a layout that grows: "
                         "gbsrl evaluate RUN --scenario random --n-agents ...)")
    area = n_agents / train.n_agents
    side = math.sqrt(area)
    out: dict[str, Any] = {
        "n_agents": n_agents, "n_max": max(n_agents, train.n_max), "width": train.width * side,
        "height": train.height * side, "position_scale": train.position_scale or 0.5 * max(train.width, train.height),
    }
    if train.layout == "random":
        r = train.random
        total = round((r.n_circles + r.n_rectangles) * area)  # whole obstacles, in the training mix
        circles = round(total * r.n_circles / max(r.n_circles + r.n_rectangles, 1))
        out["random"] = {"n_circles": circles, "n_rectangles": total - circles,
                         "max_tries": max(r.max_tries, round(r.max_tries * area))}
    else:
        out["swap"] = {"radius": train.swap.radius * side}
    return out


def with_layout(policy: Any, layout: ObsLayout) -> Any:
    """The same policy, rebuilt for rows of another layout, with the same weights.

    :param policy: an SB3 policy whose constructor takes ``layout`` (the graph policies)
    :param layout: the new layout (same beams, any ``n_max``)
    :return: a new policy in eval mode on the same device
    :raises ValueError: when the policy has no layout or its weights depend on ``n_max``
    """
    old = getattr(policy, "layout", None)
    if old is None:
        raise ValueError(f"{type(policy).__name__} has no observation layout: only the graph policies "
                         "(GraphActorCriticPolicy, MATD3Policy, MASACPolicy) can be rebuilt for more robots")
    if layout.n_beams != old.n_beams:
        raise ValueError(f"layout: the policy reads {old.n_beams} beams, the new layout has {layout.n_beams}")
    if layout == old:
        return policy
    params = policy._get_constructor_parameters()
    params.update(observation_space=spaces.Box(-np.inf, np.inf, (layout.size,), np.float32), layout=layout)
    new = type(policy)(**params).to(policy.device)
    fresh, trained = new.state_dict(), policy.state_dict()
    bad = [k for k, v in trained.items() if k in fresh and fresh[k].shape != v.shape]
    acting = [k for k in bad if not k.startswith(CRITIC_PREFIXES)]
    if acting:
        raise ValueError(f"{type(policy).__name__}: the actor's weights ({acting[0]}, ...) depend on n_max={old.n_max} "
                         f"(an MLP actor flattens the slots), so it cannot act on {layout.n_max} slots; zero-shot to "
                         "more robots needs the attention actor")
    if bad:
        warnings.warn(f"{type(policy).__name__}: the critic's weights depend on n_max={old.n_max} (an MLP critic); "
                      f"they are left out: the policy acts as trained on {layout.n_max} slots, its values are untrained",
                      stacklevel=2)
    new.load_state_dict({k: v for k, v in trained.items() if k not in bad}, strict=not bad)
    new.set_training_mode(False)
    return new


__all__ = ["RULES", "grown_world", "trip_bounds", "with_layout"]
