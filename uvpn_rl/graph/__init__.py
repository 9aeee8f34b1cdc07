"""uvpn_rl.graph: the episodic memory graph as TorchRL storage / writer / sampler, with compiled search.

- :class:`EpisodicMemoryGraph` (a ``LazyTensorStorage``): vertices + fixed-degree edge arrays.
- :class:`DensityEvictionWriter`, :class:`NoveltyWriter`: constant-space and novelty insertion.
- :class:`GoalPairSampler`: (start, goal, shortest-path length) pairs for value distillation.
- :func:`plan` / :data:`PRIORITIES`: batched numba priority search (bfs, dijkstra, greedy, astar, uvpn, uvpn_star).
"""

from .samplers import GoalPairSampler
from .search import PRIORITIES, plan, shortest_lengths_from
from .storage import EpisodicMemoryGraph
from .writers import DensityEvictionWriter, NoveltyWriter

__all__ = ["EpisodicMemoryGraph", "DensityEvictionWriter", "NoveltyWriter", "GoalPairSampler", "PRIORITIES", "plan",
           "shortest_lengths_from"]
