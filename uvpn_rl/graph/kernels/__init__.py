"""numba kernels of the episodic memory graph, by concern (every kernel ``cache=True``):

- :mod:`.edges`: link / unlink a slot, row density, add / remove vertices and edges, clear a slot region.
- :mod:`.insert`: candidate scans, sequential batch insertion, kNN linking, trajectory reweighing.
- :mod:`.heap`: indexed binary heap of the searches.
- :mod:`.search`: batched priority search (codes ``P_*``), single-source Dijkstra, paths from parents.

The numba threading layer (workqueue unless ``NUMBA_THREADING_LAYER`` is set) is chosen in
:mod:`uvpn_rl` itself, before numba launches any parallel kernel.

Edge layout (shared by every kernel), for a graph of ``N`` vertex slots and ``K`` edge slots per vertex:

- ``nbr[N, K]`` int64: destination of the out-edge in slot ``(u, k)``; ``-1`` = empty slot.
- ``wgt[N, K]`` float64: edge weight (a distance, ``>= 0``).
- ``act[N, K]`` int64: action that realised the edge, ``-1`` = none.
- ``kind[N, K]`` int8: 0 = metric, 1 = trajectory, 2 = user (``add_edges``).
- ``fail[N, K]`` int64: failure count (soft pruning); ``dis[N, K]`` bool: soft-disabled.
- ``visited[M, N, K]`` bool: visited-edge masks.
- reverse links: a doubly linked list of the slots pointing *into* each vertex,
  ``in_head[N]`` (first slot id ``u*K+k`` or ``-1``), ``in_next[N*K]``, ``in_prev[N*K]``.
  They make vertex removal O(degree).

Slots ``[0, n_metric)`` hold metric edges, ``[n_metric, K)`` trajectory / user edges, so a trajectory edge is
never dropped to make room for a metric one.

Density of vertex ``i``: ``w_i = sum_{metric out-edges i->j} 1 / max(e_ij, eps)^p`` (soft-disabled edges
included, since they still describe where ``i`` sits), recomputed from the row whenever the row changes, so it
never drifts: it equals :meth:`density_from_scratch` to rounding (numba's ``pow`` with a runtime ``p`` and numpy's
``** 2.0`` differ in the last bit for some weights; ``scripts/stress_graph.py`` compares to 1e-12).
"""

from .edges import (_link, _remove_vertex, _row_density, _unlink, add_edges_kernel, clear_region,
                    recompute_all_densities, remove_vertices)
from .insert import insert_batch, link_knn, reweigh_trajectory
from .search import (G_GENERATE, G_POP, P_ASTAR, P_BFS, P_DIJKSTRA, P_GREEDY, new_workspace, paths_from_parents,
                     search_batch, search_serial, sssp_batch)

__all__ = ["G_GENERATE", "G_POP", "P_ASTAR", "P_BFS", "P_DIJKSTRA", "P_GREEDY", "add_edges_kernel", "clear_region",
           "insert_batch", "link_knn", "new_workspace", "paths_from_parents", "recompute_all_densities",
           "remove_vertices",
           "reweigh_trajectory",
           "search_batch", "search_serial", "sssp_batch", "_link", "_remove_vertex", "_row_density", "_unlink",
           "row_density", "unlink_slot"]

#: public names of the two per-slot kernels the graph's Python code calls directly (the leading underscore marks
#: them as helpers of the other kernels)
row_density = _row_density
unlink_slot = _unlink
