"""Compiled priority search on the episodic memory graph (paper figure 5).

One best-first search kernel, the priority picked by name:

============ ===================== ==========================================
name         priority              exact?
============ ===================== ==========================================
``bfs``      hops S                yes (fewest hops)
``dijkstra`` length D              yes (shortest length)
``greedy``   heuristic H           no (valid path)
``astar``    D + w * H             yes for an admissible H and w = 1
``uvpn``     learned value V       no (same kernel as greedy)
``uvpn_star`` D + w * V            as astar
============ ===================== ==========================================

Counters: ``nodes_expanded`` = nodes popped from the frontier and expanded (the goal's pop is not counted),
``nodes_generated`` = distinct nodes pushed on the frontier (the start included).

Goal tests (:class:`GoalTest`): ``pop`` (default) stops when the goal is popped from the frontier, which keeps
Dijkstra and A* exact; ``generate`` stops as soon as the goal is among the neighbours of the node being expanded
(the paper's Fig. 5, step 4), which saves the expansions between the goal's generation and its pop.
"""

from __future__ import annotations

import threading

import numpy as np
import torch
from tensordict import TensorDict

from .._config import Choice
from . import kernels as K
from .indices import as_index
from .priorities import PRIORITIES, Priority

__all__ = ["PRIORITIES", "Priority", "GoalTest", "plan", "shortest_lengths_from"]


class GoalTest(Choice):
    """When the search stops (``goal_test``): the goal popped (exact) or generated (the paper's Fig. 5)."""

    pop = "pop"
    generate = "generate"

    @property
    def code(self) -> int:
        return K.G_POP if self is GoalTest.pop else K.G_GENERATE


def plan(graph, start, goal, priority: Priority | str = "dijkstra", heuristic=None, heuristic_weight: float = 1.0,
         mask_id=None, max_expansions: int | None = None, path_capacity: int = 256,
         goal_test: GoalTest | str = GoalTest.pop, record: bool = False) -> TensorDict:
    """Batched planning on ``graph`` (an :class:`~uvpn_rl.graph.EpisodicMemoryGraph`).

    Args:
        start, goal: int64 vertex indices ``[Q]`` (or scalars).
        priority: a :class:`Priority` or its name (one of :data:`PRIORITIES`); unknown names raise ``ValueError``.
        heuristic: float ``[N]`` or ``[Q, N]`` (``N`` = capacity): per-vertex estimate toward each query's goal.
            Required by greedy/astar/uvpn/uvpn_star.
        heuristic_weight: ``w`` in ``D + w * H`` (weighted A*).
        mask_id: ``None`` (no visited-edge mask), an int, or ``[Q]`` ints: visited edges of that mask are skipped.
        max_expansions: stop a query (unreachable) after this many expansions.
        goal_test: ``"pop"`` (stop when the goal is popped) or ``"generate"`` (when it is generated).
        record: also return ``"search_state"`` int8 ``[Q, N]``: 2 for expanded, 1 for generated-only vertices.

    Returns:
        TensorDict with batch ``[Q]``: ``"path"`` int64 ``[Q, Lmax]`` (-1 padded), ``"path_hops"`` int64,
        ``"path_length"`` float64 (sum of weights; inf when unreachable), ``"reachable"`` bool,
        ``"nodes_expanded"`` and ``"nodes_generated"`` int64.
    """
    prio = Priority.parse(priority, "priority")
    gt = GoalTest.parse(goal_test, "goal_test").code
    N = graph.capacity
    s = as_index(start, "start")
    g = as_index(goal, "goal")
    if s.shape != g.shape:
        raise ValueError(f"start and goal must have the same number of queries, got {s.shape[0]} and {g.shape[0]}")
    graph.check_live(s, "start")
    graph.check_live(g, "goal")
    Q = s.shape[0]
    hw = float(heuristic_weight)
    if not np.isfinite(hw) or hw < 0:
        raise ValueError(f"heuristic_weight must be finite and >= 0, got {heuristic_weight!r}")
    if prio.needs_heuristic:
        if heuristic is None:
            raise ValueError(f"priority {prio.value!r} needs a heuristic of shape [N] or [Q, N]")
        h = heuristic.detach().cpu().numpy() if isinstance(heuristic, torch.Tensor) else np.asarray(heuristic)
        if h.dtype.kind != "f":
            raise TypeError(f"heuristic must be a float array, got dtype {h.dtype}")
        if h.ndim == 1:
            h = h[None]
        if h.ndim != 2 or h.shape[1] != N or h.shape[0] not in (1, Q):
            raise ValueError(f"heuristic must have shape [{N}] or [{Q}, {N}], got {tuple(h.shape)}")
        if np.isnan(h.sum()) and np.isnan(h).any():  # a sum is NaN if any entry is (the full test only then)
            raise ValueError("heuristic contains NaN")
        h = np.ascontiguousarray(h, dtype=np.float64)
    else:
        h = np.zeros((1, 1), np.float64)
    if mask_id is None:
        m = np.full(Q, -1, np.int64)
    else:
        m = as_index(mask_id, "mask_id")
        if m.shape[0] == 1:
            m = np.repeat(m, Q)
        if m.shape[0] != Q:
            raise ValueError(f"mask_id must be an int or have {Q} entries, got {m.shape[0]}")
        if ((m < 0) | (m >= graph.num_masks)).any():
            raise ValueError(f"mask_id {m[(m < 0) | (m >= graph.num_masks)][0]} out of range [0, {graph.num_masks})")
    me = -1 if max_expansions is None else int(max_expansions)
    if max_expansions is not None and me < 0:
        raise ValueError(f"max_expansions must be >= 0, got {max_expansions!r}")
    lcap = max(2, min(int(path_capacity), N))
    rec = np.zeros((Q, N) if record else (0, 0), np.int8)
    paths, lengths, res = _run(graph, s, g, prio.code, h, hw, me, m, lcap, gt, rec)
    over = np.nonzero(res[:, 4])[0]
    if over.size:  # rerun the queries whose path did not fit
        rec2 = np.zeros((over.size, N) if record else (0, 0), np.int8)
        p2, l2, r2 = _run(graph, s[over], g[over], prio.code, h[over] if h.shape[0] == Q and Q > 1 else h,
                          hw, me, m[over], N, gt, rec2)
        if record:
            rec[over] = rec2
        paths = np.concatenate([paths, np.full((Q, N - lcap), -1, np.int64)], 1)
        paths[over] = p2
        lengths[over] = l2
        res[over] = r2
    hops = res[:, 1]
    lmax = int(max(hops.max(initial=-1) + 1, 1))
    extra = {"search_state": torch.from_numpy(rec)} if record else {}
    return TensorDict(
        **extra,
        path=torch.from_numpy(np.ascontiguousarray(paths[:, :lmax])),
        path_hops=torch.from_numpy(hops.copy()),
        path_length=torch.from_numpy(lengths),
        reachable=torch.from_numpy(res[:, 0] == 1),
        nodes_expanded=torch.from_numpy(res[:, 2].copy()),
        nodes_generated=torch.from_numpy(res[:, 3].copy()),
        batch_size=[Q],
    )


def _run(graph, s, g, code, h, hw, me, m, lcap, goal_test, rec):
    Q = s.shape[0]
    paths = np.full((Q, lcap), -1, np.int64)
    lengths = np.empty(Q, np.float64)
    res = np.zeros((Q, 5), np.int64)
    a = graph.edge_arrays()
    args = (a["nbr"], a["wgt"], a["dis"], a["visited"], m, a["live"], s, g, code, h, hw, me, goal_test, rec, paths,
            lengths, res)
    if Q <= 2:  # no thread launch for single queries; per-vertex arrays reused, reset where the search went
        K.search_serial(*args, *_workspace(*a["nbr"].shape))
    else:
        K.search_batch(*args)
    return paths, lengths, res


_local = threading.local()


def _workspace(n: int, k: int) -> tuple:
    """This thread's clean search workspaces for ``n`` slots of ``k`` edges
    (:func:`~uvpn_rl.graph.kernels.search.new_workspace`), made once per thread and shape: the kernels leave them
    clean, and threads never share one."""
    ws = getattr(_local, "ws", None)
    if ws is None or ws[0] != (n, k):
        ws = _local.ws = ((n, k), K.new_workspace(n, k))
    return ws[1]


def shortest_lengths_from(graph, sources):
    """Full single-source Dijkstra from each source (batched, parallel).

    Returns ``(dist, hops, parent)`` numpy arrays ``[S, N]`` (float64 inf / -1 where unreachable); ties in
    length are broken toward fewer hops."""
    src = as_index(sources, "sources")
    graph.check_live(src, "sources")
    N = graph.capacity
    dist = np.empty((src.shape[0], N), np.float64)
    hops = np.empty((src.shape[0], N), np.int64)
    par = np.empty((src.shape[0], N), np.int64)
    a = graph.edge_arrays()
    K.sssp_batch(a["nbr"], a["wgt"], a["dis"], a["live"], src, dist, hops, par)
    return dist, hops, par
