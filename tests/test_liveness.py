"""The screen in a jam (issues 31 and 27): a scripted jam of three robots in a corridor mouth,
built with envs.coop_nav_v0 on a fixed layout and screened by CBLFVecEnvWrapper."""

from __future__ import annotations

import numpy as np
import pytest

from envs import coop_nav_v0
from gbsrl_sb3.safety.cblf import CBLFConfig
from gbsrl_sb3.safety.wrappers import CBLFVecEnvWrapper
from gbsrl_sb3.vec_env import make_vec_env

CORRIDOR = [  # a wall across a 5 x 3 m world at x in [2, 3], with a corridor 0.8 m wide at y in [1.1, 1.9]
    {"shape": "rectangle", "name": "south", "center": [2.5, 0.55], "length": 1.0, "width": 1.1},
    {"shape": "rectangle", "name": "north", "center": [2.5, 2.45], "length": 1.0, "width": 1.1},
]
JAM = [  # one robot from the west, two from the east: they meet in the corridor's west mouth
    {"start": [1.2, 1.5, 0.0], "goal": [4.5, 1.5]},
    {"start": [3.8, 1.4, np.pi], "goal": [0.5, 1.3]},
    {"start": [4.3, 1.7, np.pi], "goal": [0.5, 1.8]},
]


def jam_env(t_max: int = 400):
    """The jam's world: fixed starts and goals, the corridor's walls, no boundary walls."""
    return coop_nav_v0.parallel_env("random", layout="fixed", n_agents=len(JAM), width=5.0, height=3.0,
                                    boundary_walls=False, fixed={"robots": JAM, "obstacles": CORRIDOR}, t_max=t_max,
                                    arrival_distance=0.3)


def goal_seeking(venv: CBLFVecEnvWrapper, obs: np.ndarray) -> np.ndarray:
    """The scripted policy: full speed, turning toward the goal (3 x its bearing, saturated); it
    never yields, as the trained policy in a jam."""
    world = venv.get_attr("layout", indices=[0])[0]
    bearing = world.split(obs).nodes[:, 0, world.goal_slice][:, 2].astype(np.float64) * np.pi  # [rows] robot frame
    return np.stack([np.ones_like(bearing), np.clip(3.0 * bearing / 2.84, -1.0, 1.0)], axis=-1).astype(np.float32)


def run_jam(steps: int = 400, **screen: object) -> tuple[CBLFVecEnvWrapper, list[dict], list[float]]:
    """The jam under the screen of ``zoo/ours.yml`` (horizon 5) and ``screen``, one episode.

    :return: the wrapper, the last infos, and for every unverified robot-step the shortest range
        of the scan the screen read
    """
    venv = CBLFVecEnvWrapper(make_vec_env(jam_env, 1, seed=0), CBLFConfig.from_env(jam_env(), horizon_steps=5, **screen))
    obs = venv.reset()
    near = []
    for _ in range(steps):
        scans = venv.scan_fn(obs, None)
        obs, _, dones, infos = venv.step(goal_seeking(venv, obs))
        for i, info in enumerate(infos):
            assert info["cblf_unverified"] == (info["cblf_h"] < 0.0)
            assert not info["collided"]
            if info["cblf_unverified"] and not info["arrived"]:
                near.append(float(scans[i].min()))
        if dones[0]:
            break
    return venv, infos, near


def test_the_paper_screen_cannot_verify_every_step_of_a_jam():
    """Issue 31, today's screen (``liveness="none"``): robots that squeeze past a robot the screen has
    stopped come nearer its centre than r_safe, so its stop is not verified (h < 0) for a few steps.
    The one-step reach of a neighbour (robot_radius + obstacle_speed dt) is never entered: no
    collision. The counter and the info key see every such step."""
    venv, infos, near = run_jam()
    assert infos[0]["outcome"] == "success"
    assert venv.n_unverified == len(near) > 0
    cfg = venv.config
    assert all(cfg.robot_radius + cfg.obstacle_speed * cfg.dt <= d < cfg.r_safe for d in near)


@pytest.mark.parametrize("steps", [1, 5])
def test_the_counters_start_at_zero_and_count_rows(steps):
    venv = CBLFVecEnvWrapper(make_vec_env(jam_env, 2, seed=0))
    assert venv.n_unverified == 0
    obs = venv.reset()
    for _ in range(steps):
        obs, _, _, infos = venv.step(goal_seeking(venv, obs))
    assert venv.n_steps == 6 * steps and 0 <= venv.n_unverified <= venv.n_steps
    assert all(isinstance(info["cblf_unverified"], bool) for info in infos)
