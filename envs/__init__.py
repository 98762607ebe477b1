"""The cooperative-navigation env, PettingZoo style (``from envs import coop_nav_v0``), and its
one-robot version registered with gymnasium::

    import gymnasium as gym
    env = gym.make("envs:gbsrl/CoopNavSingle-v0", scenario="swap")   # "envs:" imports this package first

Keyword arguments of ``gym.make`` are those of :func:`envs.coop_nav_v0.single_robot_env`. The env
ends its episodes itself (``t_max``), so no ``TimeLimit`` is added.
"""

import gymnasium as _gym

SINGLE_ROBOT_ID = "gbsrl/CoopNavSingle-v0"
"""gymnasium id of :class:`envs.single_robot.SingleRobotEnv`."""

if SINGLE_ROBOT_ID not in _gym.registry:
    _gym.register(id=SINGLE_ROBOT_ID, entry_point="envs.single_robot:SingleRobotEnv")
