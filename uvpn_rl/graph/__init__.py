"""uvpn_rl.graph: the episodic memory graph as TorchRL storage / writer / sampler, with compiled search.

- :class:`EpisodicMemoryGraph` (a ``LazyTensorStorage``): vertices + fixed-degree edge arrays.
- :class:`DensityEvictionWriter`, :class:`NoveltyWriter`: constant-space and novelty insertion.
- :class:`GoalPairSampler`: (start, goal, shortest-path length) pairs for value distillation;
  :class:`LiveSamplerWithoutReplacement`: live vertices without replacement.
- :func:`plan` / :class:`Priority` / :data:`PRIORITIES`: batched numba priority search (bfs, dijkstra, greedy,
  astar, uvpn, uvpn_star).
- :data:`KIND_METRIC`, :data:`KIND_TRAJECTORY`, :data:`KIND_USER`: edge kind codes.
- :class:`KnnIndex`: how insertion and rebuilds find nearest vertices (an exact scan, or an HNSW index).
"""

from .ann import KnnIndex
from .priorities import PRIORITIES, Priority
from .samplers import GoalPairSampler, LiveSamplerWithoutReplacement
from .search import plan, shortest_lengths_from
from .storage import KIND_METRIC, KIND_TRAJECTORY, KIND_USER, EpisodicMemoryGraph
from .writers import DensityEvictionWriter, NoveltyWriter, WriterKind

__all__ = ["EpisodicMemoryGraph", "DensityEvictionWriter", "NoveltyWriter", "WriterKind", "GoalPairSampler",
           "LiveSamplerWithoutReplacement", "PRIORITIES",
           "Priority", "plan", "shortest_lengths_from", "KIND_METRIC", "KIND_TRAJECTORY", "KIND_USER", "KnnIndex"]
