"""The graph's vertex and edge state: the fixed-degree numpy arrays, their kernel calls and their reads.

:class:`EdgeStateMixin` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph` owns the bookkeeping arrays (layout in
:mod:`uvpn_rl.graph.kernels`), the version counters, densities, edge edits (``add_edges``, ``remove_vertex``) and
the edge queries (``neighbors``, ``edge_list``, ``edge_usable``, ``edge_action``, ``path_edge_weights``).
"""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np
import torch

from . import kernels as K
from .indices import as_index
from .records import EdgeRecords

#: names of the bookkeeping arrays (``edge_arrays()``, ``state_dict()["graph"]``, ``dumps``)
ARRAY_NAMES = ("nbr", "wgt", "act", "kind", "fail", "dis", "visited", "in_head", "in_next", "in_prev", "live",
               "density", "free_stack", "free_top", "in_stack", "vert_action", "episode", "step", "vid")
# edge kind codes (``edge_list(return_kind=True)``, ``neighbors``): metric, trajectory, user (``add_edges``)
KIND_METRIC, KIND_TRAJECTORY, KIND_USER = 0, 1, 2
EDGE_KINDS = {"metric": KIND_METRIC, "trajectory": KIND_TRAJECTORY, "user": KIND_USER}


class EdgeStateMixin:
    """Vertex / edge bookkeeping of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`: ``self._arrays`` (allocated by
    ``_alloc``), the persistent-id counter, the ``(episode, step)`` index, densities and the edge queries. Expects
    the graph's configuration attributes (``capacity``, ``max_degree``, ``trajectory_degree``, ``num_masks``,
    ``density_p`` / ``density_eps``, ``trajectory_weight``) and ``check_live``."""

    def _alloc(self):
        N, Kt = self.capacity, self.max_degree + self.trajectory_degree
        a = {
            "nbr": np.full((N, Kt), -1, np.int64), "wgt": np.full((N, Kt), np.inf),
            "act": np.full((N, Kt), -1, np.int64),
            "kind": np.zeros((N, Kt), np.int8), "fail": np.zeros((N, Kt), np.int64), "dis": np.zeros((N, Kt), bool),
            "visited": np.zeros((self.num_masks, N, Kt), bool), "in_head": np.full(N, -1, np.int64),
            "in_next": np.full(N * Kt, -1, np.int64), "in_prev": np.full(N * Kt, -1, np.int64),
            "live": np.zeros(N, bool), "density": np.zeros(N, np.float64),
            "free_stack": np.arange(N - 1, -1, -1, dtype=np.int64), "free_top": np.array([N], np.int64),
            "in_stack": np.ones(N, bool), "vert_action": np.full(N, -1, np.int64),
            "episode": np.full(N, -1, np.int64), "step": np.full(N, -1, np.int64),
            "vid": np.full(N, -1, np.int64),
        }
        self._arrays = a
        self._traj_index = {}
        self.records = EdgeRecords()
        self._next_vid = 0
        self.pruned_events = 0  # edges made unusable by failures (cumulative)
        self.restored_events = 0  # blocked pairs unblocked by a success (cumulative)
        self._ann = None  # the HNSW index of knn_index="usearch" (ann.py), built on first use
        self._ann_synced = -1  # the vertex_data_version it holds

    def _new_vids(self, n: int) -> np.ndarray:
        v = np.arange(self._next_vid, self._next_vid + n, dtype=np.int64)
        self._next_vid += int(n)
        return v

    def _bump_edges(self):
        self.edge_version += 1

    def _bump_vertices(self, data: bool = True):
        self._vertex_version += 1
        if data:
            self._vertex_data_version += 1

    def _kargs(self):
        a = self._arrays
        return (a["nbr"], a["wgt"], a["act"], a["kind"], a["fail"], a["dis"], a["visited"], a["in_head"],
                a["in_next"], a["in_prev"])

    def _set_p(self, p):
        p = float(p)
        if not math.isfinite(p) or p <= 0:
            raise ValueError(f"density exponent p must be finite and > 0, got {p!r}")
        self.density_p = p

    def set_density_exponent(self, p: float) -> None:
        """Set the density exponent ``density_p`` (finite, > 0, else ``ValueError``) and recompute every live
        vertex's density with it. Package-internal: the writers set their ``p`` at registration."""
        self._set_p(p)
        a = self._arrays
        K.recompute_all_densities(a["nbr"], a["wgt"], self.max_degree, a["live"], a["density"], self.density_p,
                                  self.density_eps)

    def edge_arrays(self):
        """The graph's own edge and vertex bookkeeping arrays, by name (see :mod:`uvpn_rl.graph.kernels` for the
        layout), as a read-only mapping of the live numpy arrays (not copies): for the search kernels and the
        invariant checks of this package, which must not write into them. A load or emptying replaces them: do not
        keep the mapping across those. :meth:`snapshot_arrays` gives copies."""
        return MappingProxyType(self._arrays)

    def trajectory_index(self):
        """Read-only mapping ``(episode, step) -> slot`` through which insertion finds the previous step of an
        episode (entries may be stale: insertion checks them). Package-internal (invariant checks)."""
        return MappingProxyType(self._traj_index)

    @property
    def next_vertex_id(self) -> int:
        """The persistent id the next inserted vertex gets (ids ``[0, next_vertex_id)`` were given out)."""
        return self._next_vid

    def _fix_trajectory_weights(self) -> None:
        """Every trajectory edge at :attr:`trajectory_weight` (when set), after ``add_edges`` and a load (insertion
        sets it in the kernel; rebuilds leave trajectory slots alone)."""
        if self.trajectory_weight is None or not self.trajectory_degree:
            return
        M = self.max_degree
        nb, kd, w = self._arrays["nbr"][:, M:], self._arrays["kind"][:, M:], self._arrays["wgt"][:, M:]
        w[(nb >= 0) & (kd == KIND_TRAJECTORY)] = self.trajectory_weight

    @property
    def density(self) -> np.ndarray:
        """float64 ``[capacity]`` densities (0 for empty slots). Read-only view."""
        v = self._arrays["density"].view()
        v.flags.writeable = False
        return v

    def density_from_scratch(self) -> np.ndarray:
        """Densities recomputed from the edge arrays (reference for the incremental ones)."""
        a = self._arrays
        d = np.zeros(self.capacity)
        M = self.max_degree
        nb, w = a["nbr"][:, :M], a["wgt"][:, :M]
        e = np.maximum(np.where(nb >= 0, w, 1.0), self.density_eps)
        terms = np.where(nb >= 0, 1.0 / e ** self.density_p, 0.0)
        for k in range(M):  # same summation order as the kernel
            d += terms[:, k]
        return np.where(a["live"], d, 0.0)

    def remove_vertex(self, index) -> None:
        """Remove vertices (and every edge into / out of them) in O(degree); their slots become free."""
        idx = as_index(index, "index")
        self.check_live(idx, "index")
        a = self._arrays
        for s in idx:
            self._traj_index.pop((int(a["episode"][s]), int(a["step"][s])), None)
        K.remove_vertices(*self._kargs(), a["live"], a["density"], self.max_degree, self.density_p, self.density_eps,
                          a["free_stack"], a["free_top"], a["in_stack"], idx)
        a["episode"][idx] = -1
        a["step"][idx] = -1
        a["vid"][idx] = -1
        if self._ann is not None:
            self._ann.remove(idx)
        self._bump_vertices(data=False)  # the live slots' rows are unchanged
        self._bump_edges()

    def add_edges(self, src, dst, weight, action=None, kind: str = "user") -> torch.Tensor:
        """Add directed edges (``kind="user"`` / ``"trajectory"`` go to the reserved slots, ``"metric"`` to the
        metric slots). An existing edge ``src->dst`` in the same slot range is updated. A full row keeps its
        heaviest edge unless the new one is lighter. Returns bool ``[E]``: stored."""
        s = as_index(src, "src")
        d = as_index(dst, "dst")
        w = np.asarray(weight.detach().cpu() if isinstance(weight, torch.Tensor) else weight, np.float64).reshape(-1)
        if w.shape[0] == 1 and s.shape[0] > 1:
            w = np.repeat(w, s.shape[0])
        if not (s.shape == d.shape == w.shape):
            raise ValueError(f"src, dst and weight must have the same length, got {s.shape[0]}, {d.shape[0]}, "
                             f"{w.shape[0]}")
        if not np.isfinite(w).all() or (w < 0).any():
            bad = w[~np.isfinite(w) | (w < 0)][0]
            raise ValueError(f"edge weights must be finite and >= 0, got {bad!r}")
        self.check_live(s, "src")
        self.check_live(d, "dst")
        if (s == d).any():
            raise ValueError(f"self-loop {int(s[s == d][0])} -> {int(s[s == d][0])} not allowed")
        a_ = np.full(s.shape[0], -1, np.int64) if action is None else as_index(action, "action")
        if a_.shape[0] == 1 and s.shape[0] > 1:
            a_ = np.repeat(a_, s.shape[0])
        if a_.shape != s.shape:
            raise ValueError(f"action must have {s.shape[0]} entries, got {a_.shape[0]}")
        kinds = EDGE_KINDS
        if kind not in kinds:
            raise ValueError(f"unknown edge kind {kind!r}; expected one of {tuple(kinds)}")
        M, Kt = self.max_degree, self.max_degree + self.trajectory_degree
        lo, hi = (0, M) if kind == "metric" else (M, Kt)
        if hi <= lo:
            raise ValueError("trajectory_degree=0: no room for trajectory/user edges")
        a = self._arrays
        stored = K.add_edges_kernel(*self._kargs(), a["density"], M, self.density_p, self.density_eps,
                                    s, d, w, a_, kinds[kind], lo, hi)
        if kind == "trajectory":
            self._fix_trajectory_weights()
        self._bump_edges()
        return torch.from_numpy(stored)

    def _slots(self, i, j):
        i = as_index(i, "i")
        j = as_index(j, "j")
        if i.shape != j.shape:
            raise ValueError(f"i and j must have the same length, got {i.shape[0]} and {j.shape[0]}")
        self.check_live(i, "i")
        self.check_live(j, "j")
        return i, j

    def path_edge_weights(self, path) -> np.ndarray:
        """Weight of each edge ``path[k] -> path[k + 1]`` of a vertex path: the lightest enabled edge between the two
        (a metric and a trajectory edge may join the same pair), ``inf`` where none is left."""
        p = np.asarray(path, np.int64)
        if p.shape[0] < 2:
            return np.zeros(0)
        a = self._arrays
        m = (a["nbr"][p[:-1]] == p[1:, None]) & ~a["dis"][p[:-1]]
        return np.where(m, a["wgt"][p[:-1]], np.inf).min(-1)

    def neighbors(self, i, include_disabled: bool = False):
        """Out-edges of vertex ``i``: ``(dst, weight, action, kind)`` tensors."""
        i = as_index(i, "i")
        if i.shape[0] != 1:
            raise ValueError("neighbors() takes a single vertex")
        self.check_live(i, "i")
        a = self._arrays
        u = int(i[0])
        m = a["nbr"][u] >= 0
        if not include_disabled:
            m &= ~a["dis"][u]
        return (torch.from_numpy(a["nbr"][u][m]), torch.from_numpy(a["wgt"][u][m]),
                torch.from_numpy(a["act"][u][m]), torch.from_numpy(a["kind"][u][m]))

    def _edge_mask(self, include_disabled: bool, kind) -> np.ndarray:
        a = self._arrays
        m = a["nbr"] >= 0
        if not include_disabled:
            m &= ~a["dis"]
        if kind is not None:
            if kind not in EDGE_KINDS:
                raise ValueError(f"unknown edge kind {kind!r}; expected one of {tuple(EDGE_KINDS)}")
            m &= a["kind"] == EDGE_KINDS[kind]
        return m

    def num_edges(self, include_disabled: bool = True, kind: str | None = None) -> int:
        """Number of stored directed edges (soft-disabled ones included unless ``include_disabled=False``), of
        one ``kind`` (``"metric"``, ``"trajectory"``, ``"user"``) or all."""
        return int(self._edge_mask(include_disabled, kind).sum())

    def edge_list(self, include_disabled: bool = False, kind: str | None = None, return_kind: bool = False):
        """All edges (row-major slot order): ``(src, dst, weight, action)`` tensors, plus with ``return_kind`` a
        5th int8 tensor of kind codes (:data:`KIND_METRIC` = 0, :data:`KIND_TRAJECTORY` = 1, :data:`KIND_USER` =
        2). Disabled edges are left out unless ``include_disabled``; ``kind`` (``"metric"``, ``"trajectory"``,
        ``"user"``) keeps that kind only."""
        a = self._arrays
        u, k = np.nonzero(self._edge_mask(include_disabled, kind))
        out = (torch.from_numpy(u.astype(np.int64)), torch.from_numpy(a["nbr"][u, k]),
               torch.from_numpy(a["wgt"][u, k]), torch.from_numpy(a["act"][u, k]))
        return out + (torch.from_numpy(a["kind"][u, k]),) if return_kind else out

    def edge_usable(self, src, dst, mask_id: int | None = None) -> np.ndarray:
        """bool ``[E]`` per pair ``src[e] -> dst[e]``: such an edge is present, enabled (not soft-disabled), has a
        finite weight and, with ``mask_id`` (an int), is not visited in that mask. Cheap (meant per env step): the
        indices are range-checked (``IndexError``), not checked for being live (a dead slot has no edge)."""
        u = as_index(src, "src")
        v = as_index(dst, "dst")
        return self._usable_slots(u, v, mask_id).any(-1)

    def _usable_slots(self, u: np.ndarray, v: np.ndarray, mask_id) -> np.ndarray:
        """bool ``[E, slots]``: slot ``k`` of row ``u[e]`` holds a usable edge to ``v[e]`` (see :meth:`edge_usable`)."""
        if u.shape != v.shape:
            raise ValueError(f"src and dst must have the same length, got {u.shape[0]} and {v.shape[0]}")
        for name, x in (("src", u), ("dst", v)):
            bad = (x < 0) | (x >= self.capacity)
            if bad.any():
                raise IndexError(f"{name} {int(x[bad][0])} out of range [0, {self.capacity})")
        a = self._arrays
        rows = a["nbr"][u] == v[:, None]
        usable = rows & ~a["dis"][u] & np.isfinite(a["wgt"][u])
        if mask_id is not None:
            if isinstance(mask_id, bool) or not isinstance(mask_id, (int, np.integer)):
                raise TypeError(f"mask_id must be an int, got {mask_id!r}")
            if not 0 <= mask_id < self.num_masks:
                raise ValueError(f"mask_id {mask_id} out of range [0, {self.num_masks})")
            usable &= ~a["visited"][mask_id][u]
        return usable

    def edge_action(self, src, dst, mask_id: int | None = None) -> np.ndarray:
        """int64 ``[E]`` per pair ``src[e] -> dst[e]``: the action recorded on a usable edge between them (the
        action that walked it: a trajectory edge), or -1 where no usable edge carries one (metric edges, reverse
        proposals not yet walked, pruned or, with ``mask_id``, visited edges). The graph's tabular transition
        model, read per env step by plan following (episodic control); checked as :meth:`edge_usable`."""
        u = as_index(src, "src")
        v = as_index(dst, "dst")
        return np.where(self._usable_slots(u, v, mask_id), self._arrays["act"][u], -1).max(-1)  # >= 1 slot a row
