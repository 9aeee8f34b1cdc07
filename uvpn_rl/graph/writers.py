"""Writers for the episodic memory graph: constant space by density eviction, and novelty filtering."""

from __future__ import annotations

import math

import torch
from torchrl.data.replay_buffers.writers import Writer

from .._config import Choice
from ._jsonstate import JsonStateMixin
from .storage import EpisodicMemoryGraph


class DensityEvictionWriter(JsonStateMixin, Writer):
    """Inserts vertices into an :class:`EpisodicMemoryGraph`; when the graph is full each insertion first evicts
    the live vertex of highest density ``w_i = sum_j 1 / e_ij^p`` (paper section 2.4).

    Args:
        p: density exponent (set on the storage at registration; densities are recomputed).
        r_min: optional novelty radius: a row closer than ``r_min`` to a live vertex is not inserted.
        skip_duplicates: (default False) a row that exactly duplicates a live vertex (or an earlier row of its
            batch) is not inserted; its experience still links through the vertex it duplicates. By the density
            formula such a vertex is the densest (``1 / eps^p``), but it gets no metric edge to its twin (edges need
            ``d > r_min``), so stored it would have density 0, never be evicted, and duplicates would fill the graph
            (a pixel maze run kept 253 distinct frames in 1500 vertices).
        duplicate_key: what "exactly" compares: the rows' entry under this key (e.g. the observation), byte for
            byte. ``None`` (default): embeddings within the storage's ``density_eps``, which holds only while the
            stored embeddings come from the same network call as the new ones (e.g. not for rows embedded before
            the last refresh, or whose distance is computed by ``|x|^2 - 2 x.y + |y|^2`` in float32: up to
            0.0135 between identical street-view embeddings of norm ~13).

    ``extend(data)`` returns an int64 index aligned with ``data`` (-1 for rows not stored, including rows
    evicted again later in the same batch), per TorchRL's writer contract; ``add`` returns an int.
    """

    def __init__(self, p: float = 2.0, r_min: float | None = None, skip_duplicates: bool = False,
                 duplicate_key=None):
        super().__init__()
        self.skip_duplicates = bool(skip_duplicates)
        if duplicate_key is not None and not self.skip_duplicates:
            raise ValueError(f"duplicate_key={duplicate_key!r} needs skip_duplicates=True")
        self.duplicate_key = duplicate_key
        p = float(p)
        if not math.isfinite(p) or p <= 0:
            raise ValueError(f"p must be finite and > 0, got {p!r}")
        if r_min is not None and (not math.isfinite(float(r_min)) or float(r_min) < 0):
            raise ValueError(f"r_min must be finite and >= 0, got {r_min!r}")
        self.p = p
        self.r_min = None if r_min is None else float(r_min)
        self._write_count = 0
        self._cursor = 0

    _evict = True
    _state_file = "writer.json"  # dumps / loads

    def register_storage(self, storage) -> None:
        if not isinstance(storage, EpisodicMemoryGraph):
            raise TypeError(f"{type(self).__name__} needs an EpisodicMemoryGraph storage, got {type(storage).__name__}")
        super().register_storage(storage)
        if storage.density_p != self.p:
            storage.set_density_exponent(self.p)

    def extend(self, data) -> torch.Tensor:
        exact = self.skip_duplicates and self.duplicate_key is not None
        novelty_r = self.r_min or (self._storage.density_eps if self.skip_duplicates and not exact else 0.0)
        idx = self._storage.insert_rows(data, evict=self._evict, novelty_r=novelty_r,
                                        duplicate_key=self.duplicate_key if exact else None)
        o = idx.numpy()
        written = o[o >= 0]
        self._write_count += written.size
        if written.size:
            self._cursor = int(written[-1]) + 1
            self._storage.notify_written(torch.from_numpy(written))
        return idx

    def add(self, data) -> int:
        if data.batch_dims != 0:
            raise ValueError(f"add() takes a single vertex (batch_size []), got batch_size {data.batch_size}")
        return int(self.extend(data)[0])  # insert_rows reads a row of batch size [] as a batch of one

    def _empty(self, empty_write_count: bool = True) -> None:
        self._cursor = 0
        if empty_write_count:
            self._write_count = 0

    def state_dict(self):
        return {"_cursor": self._cursor, "_write_count": self._write_count, "p": self.p, "r_min": self.r_min}

    def load_state_dict(self, state_dict):
        self._cursor = int(state_dict["_cursor"])
        self._write_count = int(state_dict["_write_count"])

    def __repr__(self):
        dup = ", skip_duplicates=True" if self.skip_duplicates else ""
        dup += f", duplicate_key={self.duplicate_key!r}" if self.duplicate_key is not None else ""
        return f"{type(self).__name__}(p={self.p}, r_min={self.r_min}{dup})"


class NoveltyWriter(DensityEvictionWriter):
    """Inserts a vertex only if it is at least ``r_min`` away from every live vertex (returns -1 otherwise), so
    the graph stays uniform before it fills. When full: ``when_full="evict"`` evicts the densest vertex (as
    :class:`DensityEvictionWriter`), ``"skip"`` drops the row (-1)."""

    def __init__(self, r_min: float, *, p: float = 2.0, when_full: str = "evict"):
        if r_min is None:
            raise ValueError("NoveltyWriter needs r_min")
        if when_full not in ("evict", "skip"):
            raise ValueError(f"when_full must be 'evict' or 'skip', got {when_full!r}")
        super().__init__(p=p, r_min=r_min)
        self.when_full = when_full
        self._evict = when_full == "evict"


class WriterKind(Choice):
    """The graph writers (``graph.writer``): constant size by density eviction, optionally skipping near-duplicates."""

    density = "density"  # DensityEvictionWriter: evict the densest vertex when full
    novelty = "novelty"  # NoveltyWriter: also skip rows closer than r_min to a live vertex

    def make(self, *, p: float = 2.0, r_min: float = 0.0, skip_duplicates: bool = False,
             duplicate_key=None) -> DensityEvictionWriter:
        """The writer of this kind with density exponent ``p`` (and, for ``novelty``, radius ``r_min``; for
        ``density``, whether exact duplicates are skipped, compared on ``duplicate_key``)."""
        if self is WriterKind.density:
            return DensityEvictionWriter(p=p, skip_duplicates=skip_duplicates,
                                         duplicate_key=duplicate_key if skip_duplicates else None)
        return NoveltyWriter(r_min, p=p)
