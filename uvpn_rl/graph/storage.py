"""The episodic memory graph: a TorchRL tensor storage of vertices plus fixed-degree edge arrays.

:class:`EpisodicMemoryGraph` is the TorchRL storage protocol (lazy allocation, ``set`` / ``get``, the length
semantics with evicted slots, sampler checks) and the per-vertex data reads; its other jobs are mixins, one
module each:

- :mod:`.edge_state` (:class:`~.edge_state.EdgeStateMixin`): the edge / vertex arrays, densities, edge edits and
  queries;
- :mod:`.insertion` (:class:`~.insertion.InsertionMixin`): checks of the stored rows, ``insert_rows``,
  ``bulk_load``;
- :mod:`.metric_edges` (:class:`~.metric_edges.MetricEdgesMixin`): distances, ``nearest``, ``rebuild_metric_edges``;
- :mod:`.shortcuts` (:class:`~.shortcuts.ShortcutFilterMixin`): ``filter_shortcuts``;
- :mod:`.failures` (:class:`~.failures.FailureRecordsMixin`): pruning and the persistent failure records;
- :mod:`.visited` (:class:`~.visited.VisitedMasksMixin`): visited-edge masks;
- :mod:`.snapshots` (:class:`~.snapshots.SnapshotMixin`): ``state_dict`` / ``dumps`` / ``loads`` and planning
  snapshots.

Package-internal interface (what the writers, samplers, search and invariant checks of :mod:`uvpn_rl.graph` use
instead of the graph's private state): :meth:`~EpisodicMemoryGraph.insert_rows`,
:meth:`~EpisodicMemoryGraph.set_density_exponent`, :meth:`~EpisodicMemoryGraph.notify_written`,
:meth:`~EpisodicMemoryGraph.check_live`, :meth:`~EpisodicMemoryGraph.edge_arrays`,
:meth:`~EpisodicMemoryGraph.trajectory_index`, :attr:`~EpisodicMemoryGraph.next_vertex_id` and
:attr:`~EpisodicMemoryGraph.high_water_mark`.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage

from . import search as _search
from .ann import KnnIndex
from .edge_state import EDGE_KINDS, KIND_METRIC, KIND_TRAJECTORY, KIND_USER, EdgeStateMixin
from .failures import FailureRecordsMixin
from .indices import as_index
from .insertion import InsertionMixin
from .metric_edges import MetricEdgesMixin
from .priorities import Priority
from .shortcuts import ShortcutFilterMixin
from .snapshots import SnapshotMixin
from .visited import VisitedMasksMixin

__all__ = ["EpisodicMemoryGraph", "KIND_METRIC", "KIND_TRAJECTORY", "KIND_USER", "EDGE_KINDS"]


class EpisodicMemoryGraph(SnapshotMixin, InsertionMixin, MetricEdgesMixin, ShortcutFilterMixin, FailureRecordsMixin,
                          VisitedMasksMixin, EdgeStateMixin, LazyTensorStorage):
    """Episodic memory graph as a TorchRL storage (paper sections 2.3, 2.4).

    Vertices are rows of a lazily allocated TensorDict (any per-vertex keys: ``"observation"``,
    ``"embedding"`` (float32 ``[D]``, the cached local-metric embedding), optional ``"position"``, ``"episode"``,
    ``"step"``, ``"action"``). Edges are directed, kept in fixed-degree numpy arrays (see
    :mod:`uvpn_rl.graph.kernels`): ``max_degree`` metric slots plus ``trajectory_degree`` slots reserved for
    trajectory / user edges (so a trajectory edge is never dropped for a metric one), with reverse links so that
    removing a vertex costs O(its degree).

    Actions: the ``action_key`` entry of a row is the action taken from that vertex (trajectory edges carry it). It
    must be an integer index ``[N]`` (or ``[N, 1]``) or a one-hot ``[N, num_actions]`` (integer or bool, exactly one
    1 per row: TorchRL's ``OneHot`` spec), which the edges record as the index of its 1 (the vertex data keeps the
    one-hot as given). Any other action (a floating-point one, e.g. continuous; a bool index; a multi-column integer
    action that is not one-hot) makes ``extend`` / ``add`` / ``set`` / :meth:`bulk_load` raise ``ValueError``
    naming the key, shape and dtype, before anything is stored.

    Insertion (through :class:`DensityEvictionWriter` / :class:`NoveltyWriter`, or ``set``) links a new vertex
    ``s`` to at most ``max_degree`` nearest live vertices ``t`` with ``r_min < d(s, t) < r_max`` (edge ``s->t``,
    and ``t->s`` when ``t`` has a free metric slot or ``s`` is nearer than its farthest metric neighbour), and,
    with ``trajectory_edges``, adds ``prev->s`` where ``prev`` is the vertex of the same episode at step - 1 (if
    still in the graph), carrying ``prev``'s action.

    Density: ``density[i] = sum over metric out-edges i->j of 1 / max(e_ij, density_eps) ** density_p``
    (soft-disabled edges included), kept exact (recomputed from the row whenever it changes).

    TorchRL semantics with evicted slots: ``len(storage)`` (and so ``len(rb)``) is the number of live vertices
    (:attr:`num_vertices`) and ``contains(i)`` is False for an empty or evicted slot. TorchRL's own reads bound
    the storage by its internal ``_len``, which stays the *high-water mark* of written slots (``get`` /
    ``__getitem__`` / ``state_dict`` / ``dumps`` / ``shape`` read it, never ``len``); it never drops below the
    highest live slot + 1, whatever sets it (e.g. ``RoundRobinWriter.write_at`` sets it from ``len(storage)``).
    Samplers: :class:`~torchrl.data.RandomSampler` draws uniformly among the live slots (through
    ``_rand_given_ndim``); :class:`GoalPairSampler` and :class:`LiveSamplerWithoutReplacement` read the live
    slots themselves. TorchRL samplers that draw positions in ``range(len(storage))`` or track slots on their
    own (``SamplerWithoutReplacement`` and its slice variant, ``ConsumingSampler``, ``SliceSampler``,
    ``PrioritizedSampler``) cannot skip evicted slots and raise ``TypeError`` naming the sampler (when the
    buffer is built, or at the first read after ``rb.set_sampler``).

    Args:
        capacity: number of vertex slots (> 0).
        max_degree: metric out-edges per vertex.
        trajectory_degree: reserved trajectory / user out-edge slots per vertex.
        r_max, r_min: metric edges only for ``r_min < d < r_max``.
        metric: ``"l2"`` (exact L2 between embeddings; batched scans in matmul form) or a callable
            ``metric(a [B, D], b [N, D]) -> [B, N]`` distances (torch tensors).
        fail_threshold: soft pruning disables an edge after this many failures.
        num_masks: number of visited-edge masks (one per planning query / env).
        density_p, density_eps: density exponent (writers set ``density_p``) and the guard on ``e_ij = 0``.
        reverse_trajectory: each trajectory edge ``u -> v`` also proposes ``v -> u`` (trajectory kind, no action;
            one already walked keeps its action), pruned like any edge if the agent fails it: for worlds whose moves
            can mostly be undone (streets), where one walk along a street then links both ways.
        trajectory_weight: ``None`` (default): a trajectory edge weighs the local-metric distance between its ends,
            like a metric edge (recomputed at every rebuild). A number: every trajectory edge (and its reverse
            proposal) weighs that, the known cost of the one env step it records, in local-metric units (1.0 for a
            metric fit to step counts): plans along walked steps then add exact step counts, not the metric's errors.
            ``add_edges(kind="trajectory")`` and loaded graphs get it too; ``kind="user"`` edges keep their weight.
            With equal weights, a vertex whose trajectory slots are full keeps its first walked edges.
        shortcut_jaccard: ``> 0`` turns on the shortcut filter of :meth:`rebuild_metric_edges`
            (:meth:`filter_shortcuts`): a metric edge whose two ends share less than this Jaccard overlap of their
            neighbours is unlinked. Default 0 (off).
        shortcut_passes: how many times the filter recomputes the overlaps on the edges it kept (default 2).
        knn_index: how insertion and :meth:`rebuild_metric_edges` find the nearest live vertices
            (:class:`~uvpn_rl.graph.ann.KnnIndex`): ``"exact"`` (default) scans every live embedding; ``"usearch"``
            searches an HNSW index kept in step with the graph (the ``[ann]`` extra; ``metric="l2"``), for graphs of
            100k vertices and more, where the scan dominates. Candidates are checked as the exact ones are.
    """

    def __init__(self, capacity: int, *, max_degree: int = 16, trajectory_degree: int = 2, r_max: float = math.inf,
                 r_min: float = 0.0, metric: str | Callable = "l2", embedding_key="embedding", episode_key="episode",
                 step_key="step", action_key="action", trajectory_edges: bool = True, fail_threshold: int = 1,
                 num_masks: int = 1, density_p: float = 2.0, density_eps: float = 1e-6, persistent_pruning: bool = True,
                 reverse_trajectory: bool = False, trajectory_weight: float | None = None,
                 shortcut_jaccard: float = 0.0, shortcut_passes: int = 2, knn_index: KnnIndex | str = "exact",
                 device="cpu"):
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity <= 0:
            raise ValueError(f"capacity must be a positive int, got {capacity!r}")
        for name, v in (("max_degree", max_degree), ("num_masks", num_masks), ("fail_threshold", fail_threshold)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if isinstance(trajectory_degree, bool) or not isinstance(trajectory_degree, (int, np.integer)) \
                or trajectory_degree < 0:
            raise ValueError(f"trajectory_degree must be an int >= 0, got {trajectory_degree!r}")
        r_min, r_max = float(r_min), float(r_max)
        if math.isnan(r_min) or math.isnan(r_max) or r_min < 0:
            raise ValueError(f"r_min must be >= 0 and r_max a number, got r_min={r_min!r}, r_max={r_max!r}")
        if r_min > r_max:
            raise ValueError(f"r_min={r_min!r} > r_max={r_max!r}")
        if not (metric == "l2" or callable(metric)):
            raise ValueError(f"metric must be 'l2' or a callable, got {metric!r}")
        if trajectory_weight is not None and (isinstance(trajectory_weight, bool) or not isinstance(
                trajectory_weight, (int, float, np.integer, np.floating))
                or not 0 < float(trajectory_weight) < math.inf):
            raise ValueError(f"trajectory_weight must be None or a finite number > 0, got {trajectory_weight!r}")
        if isinstance(shortcut_jaccard, bool) \
                or not isinstance(shortcut_jaccard, (int, float, np.integer, np.floating)) \
                or not 0.0 <= float(shortcut_jaccard) < 1.0:
            raise ValueError(f"shortcut_jaccard must be a number in [0, 1), got {shortcut_jaccard!r}")
        if (isinstance(shortcut_passes, bool) or not isinstance(shortcut_passes, (int, np.integer))
                or shortcut_passes < 1):
            raise ValueError(f"shortcut_passes must be an int >= 1, got {shortcut_passes!r}")
        knn_index = KnnIndex.parse(knn_index, "knn_index")
        if knn_index is not KnnIndex.exact and metric != "l2":
            raise ValueError(f"knn_index={knn_index.value!r} searches L2 embeddings; metric must be 'l2', got "
                             f"{metric!r}")
        if torch.device(device).type != "cpu":
            raise ValueError(f"EpisodicMemoryGraph keeps its edges on the CPU; device must be 'cpu', got {device!r}")
        super().__init__(int(capacity), device=device)
        self.capacity = int(capacity)
        self.max_degree = int(max_degree)
        self.trajectory_degree = int(trajectory_degree)
        self.r_min, self.r_max = r_min, r_max
        self.metric = metric
        self.embedding_key, self.episode_key, self.step_key, self.action_key = (
            embedding_key, episode_key, step_key, action_key)
        self.trajectory_edges = bool(trajectory_edges)
        self.reverse_trajectory = bool(reverse_trajectory)
        self.trajectory_weight = None if trajectory_weight is None else float(trajectory_weight)
        self.shortcut_jaccard, self.shortcut_passes = float(shortcut_jaccard), int(shortcut_passes)
        self.shortcuts_filtered = 0  # metric edges the shortcut filter unlinked at the last rebuild
        self.fail_threshold = int(fail_threshold)
        self.num_masks = int(num_masks)
        self._set_p(density_p)
        self.density_eps = float(density_eps)
        self.edge_version = 0
        self._vertex_version = 0
        self._vertex_data_version = 0
        self.persistent_pruning = bool(persistent_pruning)
        self.knn_index = knn_index
        self._alloc()

    def notify_written(self, index) -> None:
        """Tell the entities attached to this storage (TorchRL's ``attach``: samplers that keep per-slot state)
        that the slots ``index`` were written. Package-internal: the writers call it after an insert."""
        for ent in self._attached_entities_iter():
            ent.mark_update(index)

    def _init(self, data) -> None:
        """TorchRL's lazy allocation, zero-filled: never-written slots hold zeros, not uninitialised memory
        (which may contain NaN and would make scans and snapshots of all slots non-deterministic)."""
        super()._init(data)
        if self._storage is not None:
            self._storage.apply_(lambda t: t.zero_())

    def check_live(self, idx: np.ndarray, name="index") -> None:
        """Raise ``IndexError`` naming ``name`` and the first offending entry unless every slot of ``idx`` (a flat
        int64 array) is in ``[0, capacity)`` and holds a live vertex. Package-internal (search, writers)."""
        live = self._arrays["live"]
        if idx.shape[0] == 1:  # one query: scalar checks (numpy's small-array ops cost more than the search)
            i = int(idx[0])
            if not 0 <= i < self.capacity:
                raise IndexError(f"{name} {i} out of range [0, {self.capacity})")
            if not live[i]:
                raise IndexError(f"{name} {i} is not a live vertex (empty or evicted slot)")
            return
        bad = (idx < 0) | (idx >= self.capacity)
        if bad.any():
            raise IndexError(f"{name} {int(idx[bad][0])} out of range [0, {self.capacity})")
        dead = ~live[idx]
        if dead.any():
            raise IndexError(f"{name} {int(idx[dead][0])} is not a live vertex (empty or evicted slot)")

    def set(self, cursor, data, *, set_cursor: bool = True):
        """Write ``data`` at ``cursor`` (replacing whatever vertex is there) and link it into the graph."""
        if isinstance(cursor, slice):
            cursor = torch.arange(self.capacity)[cursor]
        cursor = torch.as_tensor(cursor).reshape(-1)
        if set_cursor:
            self._set_last_cursor(cursor)
        self.insert_rows(data, slots=cursor, evict=False)

    def _empty(self):
        self._alloc()
        with self._free_len():
            super()._empty()
        self._bump_vertices()
        self._bump_edges()

    @property
    def _len(self) -> int:
        """TorchRL's internal length: the high-water mark of written slots (what TorchRL slices reads by)."""
        return LazyTensorStorage._len.fget(self)

    @_len.setter
    def _len(self, value) -> None:
        value = int(value)
        if not self.__dict__.get("_len_free", False) and value < LazyTensorStorage._len.fget(self):
            # a decrease (TorchRL code deriving it from len(storage), e.g. RoundRobinWriter.write_at) must not
            # cut off a live vertex from the reads
            a = self.__dict__.get("_arrays")
            if a is not None:
                nz = np.flatnonzero(a["live"])
                if nz.size:
                    value = max(value, int(nz[-1]) + 1)
        LazyTensorStorage._len.fset(self, value)

    def _free_len(self):
        """Context in which ``_len`` may be set below the highest live slot (emptying, loading a checkpoint)."""
        import contextlib

        @contextlib.contextmanager
        def ctx():
            prev = self.__dict__.get("_len_free", False)
            self.__dict__["_len_free"] = True
            try:
                yield
            finally:
                self.__dict__["_len_free"] = prev

        return ctx()

    def __len__(self) -> int:
        """Number of live vertices (``len(rb)`` too). TorchRL's reads use the high-water mark ``_len``."""
        a = self.__dict__.get("_arrays")
        return 0 if a is None else int(a["live"].sum())

    @property
    def high_water_mark(self) -> int:
        """TorchRL's internal length ``_len``: one past the highest slot ever written (never below the highest
        live slot + 1), by which TorchRL slices its reads; ``len(storage)`` is the live count."""
        return self._len

    @property
    def _len_along_dim0(self):
        # TensorStorage derives this from len(self); TorchRL slices reads by it (get, contains, flatten, shape):
        # keep it the high-water mark
        return self._len

    @property
    def _is_full(self):
        # every slot has been written (TorchRL then reads the whole buffer); not "no free slot"
        return self._len == self.max_size

    def contains(self, item):
        """Whether ``item`` names a live vertex slot: ``False`` for empty / evicted slots and out-of-range
        indices. An int (negative counts back from the high-water mark, as ``storage[-1]`` does) gives a
        ``bool``; a tensor, numpy array, list or tuple of ints gives a bool tensor of its shape. Other types
        raise ``TypeError``."""
        live = self._arrays["live"]
        if isinstance(item, (int, np.integer)) and not isinstance(item, bool):
            i = int(item)
            if i < 0:
                i += self._len
            return bool(0 <= i < self.capacity and live[i])
        if isinstance(item, (torch.Tensor, np.ndarray, list, tuple)):
            t = torch.as_tensor(item)
            if t.dtype == torch.bool or t.is_floating_point() or t.is_complex():
                raise TypeError(f"{type(self).__name__}.contains takes integer slot indices, got dtype {t.dtype}")
            i = t.to(torch.int64).cpu().numpy()
            i = np.where(i < 0, i + self._len, i)
            ok = (i >= 0) & (i < self.capacity)
            out = np.zeros(i.shape, bool)
            out[ok] = live[i[ok]]
            res = torch.from_numpy(out)
            return res.to(t.device) if isinstance(item, torch.Tensor) else res
        raise TypeError(f"{type(self).__name__}.contains takes an int or an integer tensor / array, "
                        f"got {type(item).__name__}")

    def __iter__(self):
        """The live vertices, in slot order."""
        for i in self.live_indices().tolist():
            yield self[i]

    def _rand_given_ndim(self, batch_size):
        # RandomSampler.sample -> here: uniform among the live slots (never an empty or evicted one)
        self._check_samplers()
        live = self.live_indices()
        if live.numel() == 0:
            raise RuntimeError("Cannot sample from an empty storage.")
        return live[torch.randint(live.numel(), (batch_size,), generator=self._rng)]

    def attach(self, buffer) -> None:
        from .samplers import check_graph_sampler  # samplers.py imports this module

        super().attach(buffer)
        check_graph_sampler(getattr(buffer, "_init_sampler", None))
        check_graph_sampler(getattr(buffer, "_sampler", None))

    def _check_samplers(self) -> None:
        from .samplers import check_graph_sampler

        for ent in self._attached_entities:
            check_graph_sampler(getattr(ent, "_sampler", None))

    def get(self, index):
        self._check_samplers()
        return super().get(index)

    @property
    def num_vertices(self) -> int:
        """Number of live vertices (= ``len(storage)``; TorchRL's high-water mark is the internal ``_len``)."""
        return int(self._arrays["live"].sum())

    def live_mask(self) -> torch.Tensor:
        """bool ``[capacity]``: live vertex slots (a copy)."""
        return torch.from_numpy(self._arrays["live"].copy())

    def live_indices(self) -> torch.Tensor:
        """int64 slots of the live vertices, ascending."""
        return torch.from_numpy(np.nonzero(self._arrays["live"])[0])

    def is_live(self, index) -> torch.Tensor:
        """bool per entry of ``index`` (an int, or an array / tensor of ints; the result has its shape): the
        slot holds a live vertex. Dead (empty or evicted) slots give ``False``; an index outside
        ``[0, capacity)`` raises ``IndexError`` naming it."""
        shape = tuple(index.shape) if isinstance(index, (torch.Tensor, np.ndarray)) else np.shape(index)
        idx = as_index(index, "index")
        bad = (idx < 0) | (idx >= self.capacity)
        if bad.any():
            raise IndexError(f"index {int(idx[bad][0])} out of range [0, {self.capacity})")
        return torch.from_numpy(self._arrays["live"][idx].reshape(shape))

    @property
    def vertex_version(self) -> int:
        """A counter bumped by every change of the vertex data: vertex writes (``set``, writer inserts and
        evictions, ``bulk_load``), ``remove_vertex``, ``update_embeddings``, ``rebuild_metric_edges`` with new
        embeddings, ``load_state_dict`` / ``loads`` and emptying. Key caches of per-vertex data on it (edge
        changes bump :attr:`edge_version` instead)."""
        return self._vertex_version

    @property
    def vertex_data_version(self) -> int:
        """Like :attr:`vertex_version`, but not bumped by ``remove_vertex``: a removal frees slots and leaves
        every live slot's rows as they were. Key caches of functions of the stored rows on it (e.g. value
        embeddings of every slot), where a dead slot's stale entry is never read."""
        return self._vertex_data_version

    def vertex_keys(self) -> list:
        """The keys stored per vertex (nested keys as tuples); ``[]`` before the first write."""
        if not self.initialized or self._storage is None:
            return []
        return list(self._storage.keys(include_nested=True, leaves_only=True))

    def has_vertex_key(self, key) -> bool:
        """Whether ``key`` is stored per vertex."""
        return self.initialized and self._storage is not None and key in self._storage.keys(include_nested=True)

    def vertex_data(self, key, index=None) -> torch.Tensor:
        """The stored per-vertex entry ``key``: the tensor of all ``capacity`` slots (the storage's own tensor,
        not a copy: do not write into it, use :meth:`update_embeddings`; dead slots hold stale rows), or its rows
        ``[index]`` (any torch index: an int, a slice, an int array / tensor). Raises ``KeyError`` (naming the key
        and the stored keys) for a missing key and ``RuntimeError`` on a graph nothing was written to yet."""
        if not self.initialized or self._storage is None:
            raise RuntimeError(f"vertex_data({key!r}) on an empty graph: no vertex was written yet")
        if key not in self._storage.keys(include_nested=True):
            raise KeyError(f"no per-vertex key {key!r}; stored keys: {self.vertex_keys()}")
        v = self._storage.get(key)
        if index is None:
            return v
        if isinstance(index, (np.ndarray, list, tuple)):
            index = torch.as_tensor(index)
        return v[index]

    def embed_vertices(self, fn: Callable, key, chunk_size: int = 4096, index=None) -> torch.Tensor:
        """``fn`` (a batch of the stored ``key`` entries -> embeddings) applied to all slots (or ``index``, as in
        :meth:`vertex_data`) in chunks of ``chunk_size`` rows, under ``torch.no_grad``; the chunks' results
        concatenated (exactly ``torch.cat([fn(x[i:i + chunk_size]) for i in range(0, len(x), chunk_size)])``)."""
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
            raise ValueError(f"chunk_size must be an int >= 1, got {chunk_size!r}")
        x = self.vertex_data(key, index)
        with torch.no_grad():
            if x.shape[0] == 0:
                return fn(x)
            return torch.cat([fn(x[i:i + chunk_size]) for i in range(0, x.shape[0], chunk_size)])

    def plan(self, start, goal, priority: Priority | str = "dijkstra", heuristic=None, heuristic_weight: float = 1.0,
             mask_id=None, max_expansions: int | None = None, goal_test: str = "pop",
             record: bool = False) -> TensorDict:
        """Batched planning; see :func:`uvpn_rl.graph.search.plan`."""
        return _search.plan(self, start, goal, priority=priority, heuristic=heuristic,
                            heuristic_weight=heuristic_weight, mask_id=mask_id, max_expansions=max_expansions,
                            goal_test=goal_test, record=record)

    def shortest_lengths_from(self, sources):
        """Full Dijkstra from each source: ``(dist, hops, parent)`` numpy ``[S, capacity]``."""
        return _search.shortest_lengths_from(self, sources)

    def __repr__(self):
        return (f"{type(self).__name__}(capacity={self.capacity}, vertices={self.num_vertices}, "
                f"edges={self.num_edges()}, max_degree={self.max_degree})")


def __getattr__(name):
    # the sampler lives in samplers.py (which imports this module); its old import path keeps working
    if name == "LiveSamplerWithoutReplacement":
        from .samplers import LiveSamplerWithoutReplacement

        return LiveSamplerWithoutReplacement
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
