"""Goal-conditioned environments: the batched point-mass Maze and dm-control tasks (collectors: :mod:`uvpn_rl.collectors`).

Importing this package registers the gymnasium id ``uvpn_rl/PointMaze-v0``.
"""

from .geodesic import GeodesicOracle
from .layout import Layout, available_layouts, load_layout
from .gym_maze import GYM_ID, PointMazeGymEnv, register as _register_gym
from .dmc import GoalDMControlEnv, make_dmc_env
from .factory import ActionMode, EnvConfig, EnvFactory, EnvKind, ObsMode, make_env
from .maze import MazeEnv

_register_gym()

__all__ = ["MazeEnv", "PointMazeGymEnv", "GYM_ID", "GoalDMControlEnv", "make_dmc_env", "EnvConfig", "EnvFactory",
           "make_env", "EnvKind", "ObsMode", "ActionMode", "Layout", "load_layout", "available_layouts", "GeodesicOracle"]
