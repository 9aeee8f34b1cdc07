"""uvpn_rl: planning and learning on an episodic memory graph, TorchRL-native.

Sub-packages: ``envs`` (goal-conditioned Maze, dm-control, collectors), ``graph`` (episodic memory graph
storage/writer/sampler and compiled search), ``planners``, ``modules``, ``objectives``, ``trainers``.
"""

__version__ = "0.1.0"
