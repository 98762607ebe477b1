"""Robot and LiDAR specifications: :mod:`gbsrl_sb3.spec`, the contract module the envs and the
screen share, under the envs' own name."""

from gbsrl_sb3.spec import LidarSpec, RobotSpec

__all__ = ["LidarSpec", "RobotSpec"]
