"""Goal-conditioned environments: the batched point-mass Maze, dm-control tasks, the street views of real cities
(:class:`StreetEnv`, the ``[street]`` extra) and any goal-conditioned gymnasium env (:class:`GoalGymEnv`, OGBench's
mazes with the ``[ogbench]`` extra); collectors: :mod:`uvpn_rl.collectors`.

Importing this package registers the gymnasium ids ``uvpn_rl/PointMaze-v0`` and ``uvpn_rl/StreetNav-v0``.
"""

from .geodesic import GeodesicOracle
from .layout import Layout, available_layouts, load_layout
from .gym_maze import GYM_ID, STREET_GYM_ID, PointMazeGymEnv, StreetGymEnv, register as _register_gym
from .dmc import GoalDMControlEnv, make_dmc_env
from .factory import ActionMode, EnvConfig, EnvFactory, EnvKind, ObsMode, make_env
from .maze import MazeEnv
from .street import StreetEnv
from .gym_goal import GoalGymEnv

_register_gym()

__all__ = ["MazeEnv", "StreetEnv", "GoalGymEnv", "PointMazeGymEnv", "StreetGymEnv", "GYM_ID",
           "STREET_GYM_ID", "GoalDMControlEnv", "make_dmc_env", "EnvConfig", "EnvFactory", "make_env", "EnvKind",
           "ObsMode", "ActionMode", "Layout", "load_layout", "available_layouts", "GeodesicOracle"]
