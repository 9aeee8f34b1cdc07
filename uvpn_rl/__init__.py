"""uvpn_rl: planning and learning on an episodic memory graph, TorchRL-native.

Sub-packages: ``envs`` (goal-conditioned Maze, dm-control), ``collectors`` (TorchRL collectors from a config
slice), ``graph`` (episodic memory graph storage/writer/sampler and compiled search), ``planners`` (planning, plan
following, planner-driven collection), ``modules``, ``objectives``, ``trainers`` (configs, parts, the loop,
evaluation), ``experiments`` (adaptation, exploration); the Hydra configs are package data in ``conf``.
"""

import os as _os
import sys as _sys

# numba's default OpenMP threading layer leaves its threads spinning after a parallel search, which made the
# learner's torch steps 20x slower on 2 cores (measured: 19 ms -> 434 ms per UVPN step). The workqueue layer
# blocks idle threads. An explicit NUMBA_THREADING_LAYER set by the user wins.
_os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")
if "numba" in _sys.modules:  # imported before us: set the config directly (read at the first parallel launch)
    _sys.modules["numba"].config.THREADING_LAYER = _os.environ["NUMBA_THREADING_LAYER"]

__version__ = "0.1.0"
