# TEMPORARY during the move to gbsrl_sb3.store.rundir (removed before this work lands)
from gbsrl_sb3.store.rundir import *  # noqa: F403
from gbsrl_sb3.store.rundir import _parse_float  # noqa: F401
