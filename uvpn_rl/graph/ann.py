"""Approximate nearest-neighbour candidates for insertion and metric-edge rebuilds of large graphs.

:class:`KnnIndex` names how the graph finds a vertex's nearest live vertices (``EpisodicMemoryGraph(knn_index=...)``,
``graph.knn_index``): ``exact`` scans every live embedding (a matmul and a top-k; the default, exact, and the faster
of the two at 10k vertices), ``usearch`` asks an HNSW index (the usearch package,
the ``[ann]`` extra) kept in step with every insertion, eviction and embedding change, so that a candidate search
costs about ``log N`` instead of ``N``. The kernels check every candidate (live, not overwritten in the batch, inside
``(r_min, r_max)``) and the exact weights, so the index only chooses which vertices are looked at.

:class:`HnswIndex` is package-internal: the graph owns one and rebuilds it whenever its vertex data changed other
than through insertion (a refreshed embedding, a load).
"""

from __future__ import annotations

import numpy as np

from .._config import Choice

__all__ = ["KnnIndex", "HnswIndex"]


class KnnIndex(Choice):
    """How the graph finds nearest live vertices (``graph.knn_index``): an exact scan, or an HNSW index."""

    exact = "exact"  # every live embedding scanned (matmul + top-k): exact; the faster at 10k vertices
    usearch = "usearch"  # HNSW (usearch, the [ann] extra), kept in step with the graph: the faster at 100k


class HnswIndex:
    """An HNSW index of the live vertices' embeddings (squared L2), keyed so that a slot's key changes with every
    vertex written there: a search returns slots, and a stale key (an evicted vertex) is never confused with the
    vertex now in its slot.

    Args:
        dim: embedding width.
        capacity: the graph's number of slots (keys are ``generation * capacity + slot``).
        connectivity, expansion_add, expansion_search: HNSW's ``M``, ``ef_construction`` and ``ef`` (usearch's
            names); the defaults hold recall >= 0.99 of the 25 nearest on low-dimensional manifolds in R^32.
        threads: threads of batched adds and searches (0: usearch's default, all cores).
    """

    def __init__(self, dim: int, capacity: int, *, connectivity: int = 16, expansion_add: int = 40,
                 expansion_search: int = 48, threads: int = 0):
        try:
            from usearch.index import Index
        except ImportError as e:
            raise ImportError("knn_index='usearch' needs the usearch package: pip install 'uvpn_rl[ann]'") from e
        self._make = lambda: Index(ndim=int(dim), metric="l2sq", dtype="f32", connectivity=int(connectivity),
                                   expansion_add=int(expansion_add), expansion_search=int(expansion_search))
        self.capacity = int(capacity)
        self.threads = int(threads)
        self.index = self._make()
        self.keys = np.full(self.capacity, -1, np.int64)  # the key of each slot's indexed vector (-1: none)
        self.live = 0  # slots indexed (keys >= 0)
        self._generation = 0

    def __len__(self) -> int:
        return int(self.index.size)

    def _threads(self, n: int) -> int:
        # a thread pool per call costs ~2 ms: small batches (one insertion) run on the calling thread
        return 1 if n < 64 else self.threads

    def _new_keys(self, slots: np.ndarray) -> np.ndarray:
        self._generation += 1
        return self._generation * self.capacity + slots

    def reset(self, slots: np.ndarray, emb: np.ndarray) -> None:
        """Index exactly these slots with these embeddings (``[n]``, ``[n, dim]``), forgetting everything else."""
        self.index = self._make()
        self.keys[:] = -1
        self.live = 0
        self.upsert(slots, emb)

    def remove(self, slots: np.ndarray) -> None:
        """Forget the vectors of ``slots``. Their entries stay in the HNSW graph as stale keys (a search skips
        them; usearch's own removal makes every later insertion scan the index, ~2 ms at 100k vertices) until
        :attr:`stale` calls for a :meth:`reset`."""
        slots = np.asarray(slots, np.int64)
        self.live -= int((self.keys[slots] >= 0).sum())
        self.keys[slots] = -1

    @property
    def stale(self) -> bool:
        """More stale entries than live ones (and over 1024): time for the owner to :meth:`reset` the index."""
        return len(self) - self.live > max(self.live, 1024)

    def upsert(self, slots: np.ndarray, emb: np.ndarray) -> None:
        """Index ``slots`` with the embeddings ``emb`` (replacing what they held); ``slots`` unique."""
        slots = np.asarray(slots, np.int64)
        if slots.size == 0:
            return
        self.live += int((self.keys[slots] < 0).sum())
        keys = self._new_keys(slots)
        self.index.add(keys.astype(np.uint64), np.ascontiguousarray(emb, dtype=np.float32),
                       threads=self._threads(slots.size))
        self.keys[slots] = keys

    def search(self, x: np.ndarray, k: int, expansion: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` nearest indexed vertices of each row of ``x`` ``[B, dim]``: ``(slots int64 [B, k], L2
        distances float32 [B, k])``, ascending, padded with -1 / inf. ``expansion``: HNSW's ``ef`` for this call
        (at least the index's ``expansion_search``): a wider search, for rebuilds, where recall matters more than
        the time of one insertion."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        B = x.shape[0]
        idx = np.full((B, k), -1, np.int64)
        dist = np.full((B, k), np.inf, np.float32)
        if B == 0 or len(self) == 0:
            return idx, dist
        base = self.index.expansion_search
        if expansion is not None and expansion > base:
            self.index.expansion_search = int(expansion)
        try:
            m = self.index.search(x, 2 * k, threads=self._threads(B))  # twice k: room for stale entries
        finally:
            self.index.expansion_search = base
        keys = np.asarray(m.keys, dtype=np.int64).reshape(B, -1)
        d2 = np.asarray(m.distances, dtype=np.float32).reshape(B, -1)
        counts = np.asarray(getattr(m, "counts", [keys.shape[1]])).reshape(-1)
        kk = keys.shape[1]
        valid = np.arange(kk)[None, :] < counts[:, None]
        slots = np.where(valid, keys % self.capacity, -1)
        current = valid & (self.keys[np.clip(slots, 0, None)] == keys)  # a key replaced since: not that vertex
        d = np.where(current, np.sqrt(np.maximum(d2, 0)), np.inf)
        order = np.argsort(d, axis=1, kind="stable")[:, :k]  # stale entries dropped to the end
        n = order.shape[1]
        dist[:, :n] = np.take_along_axis(d, order, 1)
        idx[:, :n] = np.where(np.isfinite(dist[:, :n]), np.take_along_axis(slots, order, 1), -1)
        return idx, dist
