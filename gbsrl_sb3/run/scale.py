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
(``position_scale``), so relative goals and poses read as in training.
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


def grown_world(train: ScenarioConfig, n_agents: int) -> dict[str, Any]:
    """Scenario overrides for ``n_agents`` robots at the robot and obstacle density of ``train``.

    :param train: the training scenario
    :param n_agents: robots in the grown world (more than ``train.n_agents``)
    :return: overrides for :func:`envs.scenario.load_scenario`: ``n_agents``, ``n_max``,
        ``width``, ``height``, ``position_scale``, and for the random layout the obstacle counts
    """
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


__all__ = ["grown_world", "with_layout"]
