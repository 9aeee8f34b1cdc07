"""The episodic memory graph: a TorchRL tensor storage of vertices plus fixed-degree edge arrays."""

from __future__ import annotations

import math
from pathlib import Path
from types import MappingProxyType
from typing import Callable

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage

from . import kernels as K
from . import search as _search
from .indices import as_index
from .knn import knn_table
from .priorities import Priority
from .records import EdgeRecords

_ARRAY_NAMES = ("nbr", "wgt", "act", "kind", "fail", "dis", "visited", "in_head", "in_next", "in_prev", "live",
                "density", "free_stack", "free_top", "in_stack", "vert_action", "episode", "step", "vid")
# edge kind codes (``edge_list(return_kind=True)``, ``neighbors``): metric, trajectory, user (``add_edges``)
KIND_METRIC, KIND_TRAJECTORY, KIND_USER = 0, 1, 2
EDGE_KINDS = {"metric": KIND_METRIC, "trajectory": KIND_TRAJECTORY, "user": KIND_USER}


class EpisodicMemoryGraph(LazyTensorStorage):
    """Episodic memory graph as a TorchRL storage (paper sections 2.3, 2.4).

    Vertices are rows of a lazily allocated TensorDict (any per-vertex keys: ``"observation"``,
    ``"embedding"`` (float32 ``[D]``, the cached local-metric embedding), optional ``"position"``, ``"episode"``,
    ``"step"``, ``"action"``). Edges are directed, kept in fixed-degree numpy arrays (see
    :mod:`uvpn_rl.graph.kernels`): ``max_degree`` metric slots plus ``trajectory_degree`` slots reserved for
    trajectory / user edges (so a trajectory edge is never dropped for a metric one), with reverse links so that
    removing a vertex costs O(its degree).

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
    """

    def __init__(self, capacity: int, *, max_degree: int = 16, trajectory_degree: int = 2, r_max: float = math.inf,
                 r_min: float = 0.0, metric: str | Callable = "l2", embedding_key="embedding", episode_key="episode",
                 step_key="step", action_key="action", trajectory_edges: bool = True, fail_threshold: int = 1,
                 num_masks: int = 1, density_p: float = 2.0, density_eps: float = 1e-6, persistent_pruning: bool = True,
                 reverse_trajectory: bool = False, trajectory_weight: float | None = None,
                 shortcut_jaccard: float = 0.0, shortcut_passes: int = 2, device="cpu"):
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
        self._alloc()

    # ------------------------------------------------------------------------------------------------ internals
    def _fix_trajectory_weights(self) -> None:
        """Every trajectory edge at :attr:`trajectory_weight` (when set), after ``add_edges`` and a load (insertion
        sets it in the kernel; rebuilds leave trajectory slots alone)."""
        if self.trajectory_weight is None or not self.trajectory_degree:
            return
        M = self.max_degree
        nb, kd, w = self._arrays["nbr"][:, M:], self._arrays["kind"][:, M:], self._arrays["wgt"][:, M:]
        w[(nb >= 0) & (kd == KIND_TRAJECTORY)] = self.trajectory_weight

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

    def notify_written(self, index) -> None:
        """Tell the entities attached to this storage (TorchRL's ``attach``: samplers that keep per-slot state)
        that the slots ``index`` were written. Package-internal: the writers call it after an insert."""
        for ent in self._attached_entities_iter():
            ent.mark_update(index)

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

    def _new_vids(self, n: int) -> np.ndarray:
        v = np.arange(self._next_vid, self._next_vid + n, dtype=np.int64)
        self._next_vid += int(n)
        return v

    def _init(self, data) -> None:
        """TorchRL's lazy allocation, zero-filled: never-written slots hold zeros, not uninitialised memory
        (which may contain NaN and would make scans and snapshots of all slots non-deterministic)."""
        super()._init(data)
        if self._storage is not None:
            self._storage.apply_(lambda t: t.zero_())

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

    def _emb_table(self):
        return self._storage.get(self.embedding_key).numpy()

    def check_live(self, idx: np.ndarray, name="index") -> None:
        """Raise ``IndexError`` naming ``name`` and the first offending entry unless every slot of ``idx`` (a flat
        int64 array) is in ``[0, capacity)`` and holds a live vertex. Package-internal (search, writers)."""
        bad = (idx < 0) | (idx >= self.capacity)
        if bad.any():
            raise IndexError(f"{name} {int(idx[bad][0])} out of range [0, {self.capacity})")
        dead = ~self._arrays["live"][idx]
        if dead.any():
            raise IndexError(f"{name} {int(idx[dead][0])} is not a live vertex (empty or evicted slot)")

    def _distances(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        if self.metric == "l2":
            xx = (x * x).sum(-1, keepdim=True)
            yy = (y * y).sum(-1)
            d2 = torch.addmm(xx + yy, x, y.T, alpha=-2.0)
            return d2.clamp_min_(0).sqrt_()
        d = self.metric(x, y)
        if not isinstance(d, torch.Tensor) or d.shape != (x.shape[0], y.shape[0]):
            raise ValueError(f"metric must return a [{x.shape[0]}, {y.shape[0]}] tensor")
        if torch.isnan(d).any() or (d < 0).any():
            raise ValueError("metric returned NaN or negative distances")
        return d

    def _prep_data(self, data):
        if not isinstance(data, TensorDictBase):
            raise TypeError(f"EpisodicMemoryGraph stores TensorDicts, got {type(data).__name__}")
        if data.batch_dims == 0:
            data = data.unsqueeze(0)
        if data.batch_dims != 1:
            raise ValueError(f"expected a TensorDict with one batch dimension, got batch_size {data.batch_size}")
        ek = self.embedding_key
        if ek not in data.keys(True):
            raise KeyError(f"data has no embedding key {ek!r}")
        emb = data.get(ek)
        if not emb.dtype.is_floating_point:
            raise TypeError(f"embedding {ek!r} must be floating point, got dtype {emb.dtype}")
        if emb.ndim != 2:
            raise ValueError(f"embedding {ek!r} must have shape [B, D], got {tuple(emb.shape)}")
        if self.initialized:
            ref = self._storage.get(ek)
            if emb.shape[-1] != ref.shape[-1]:
                raise ValueError(f"embedding width {emb.shape[-1]} != stored width {ref.shape[-1]}")
            if emb.dtype != ref.dtype:
                raise TypeError(f"embedding dtype {emb.dtype} != stored dtype {ref.dtype}")
        elif emb.dtype != torch.float32:
            raise TypeError(f"embedding {ek!r} must be float32, got {emb.dtype}")
        if not torch.isfinite(emb).all():
            raise ValueError(f"embedding {ek!r} contains NaN or inf")
        return data

    def _int_col(self, data, key, B):
        if key is None or key not in data.keys(True):
            return None
        v = data.get(key)
        if v.dtype.is_floating_point:
            v = v.round()
        return np.ascontiguousarray(v.reshape(B, -1)[:, 0].cpu().numpy().astype(np.int64))

    def _exact_index(self, key, new: torch.Tensor, what: str) -> dict[bytes, int]:
        """``bytes of a live vertex's key entry -> its slot`` (the lowest slot among equal entries)."""
        index: dict[bytes, int] = {}
        if self.initialized and key in self._storage.keys(True):
            ref = self._storage.get(key)
            if ref.dtype != new.dtype or ref.shape[1:] != new.shape[1:]:
                raise ValueError(f"{what} {key!r}: rows of dtype {new.dtype} and shape "
                                 f"{list(new.shape[1:])} cannot match the stored {ref.dtype} {list(ref.shape[1:])}")
            live = np.nonzero(self._arrays["live"])[0]
            if live.size:
                stored = np.ascontiguousarray(ref[torch.from_numpy(live)].reshape(live.size, -1).cpu().numpy())
                for s, r in zip(live.tolist(), stored):
                    index.setdefault(r.tobytes(), s)
        return index

    def exact_vertices(self, key, values) -> torch.Tensor:
        """The live slot whose ``key`` entry equals each row of ``values`` byte for byte (int64 ``[B]``, -1 where
        none does; among equal vertices the lowest slot). ``values``: ``[B, *shape]`` of the stored dtype and shape
        (else ``ValueError`` naming both); an unknown ``key`` gives all -1."""
        new = torch.as_tensor(values)
        B = new.shape[0]
        index = self._exact_index(key, new, "key")
        if not index:
            return torch.full((B,), -1, dtype=torch.int64)
        rows = np.ascontiguousarray(new.detach().reshape(B, -1).cpu().numpy())
        return torch.tensor([index.get(r.tobytes(), -1) for r in rows], dtype=torch.int64)

    def _duplicate_refs(self, data, key) -> np.ndarray:
        """Per row of ``data``: the live slot whose ``key`` entry equals the row's byte for byte (``>= 0``), else
        an earlier row of the batch that it equals (``-2 - row``), else -1. Exact: rows are compared as bytes."""
        if key not in data.keys(True):
            raise KeyError(f"data has no duplicate key {key!r} (keys: {sorted(map(str, data.keys(True)))})")
        new = data.get(key)
        B = new.shape[0]
        rows = np.ascontiguousarray(new.detach().reshape(B, -1).cpu().numpy())
        index = self._exact_index(key, new, "duplicate key")
        out = np.full(B, -1, np.int64)
        first: dict[bytes, int] = {}
        for b in range(B):
            k = rows[b].tobytes()
            s = index.get(k)
            if s is not None:
                out[b] = s
            elif k in first:
                out[b] = -2 - first[k]
            else:
                first[k] = b
        return out

    def insert_rows(self, data, *, slots=None, evict: bool = True, novelty_r: float = 0.0,
                    duplicate_key=None) -> torch.Tensor:
        """Insert the rows of ``data`` (sequential semantics); returns the slot of each row (-1 = not stored).
        Package-internal: what the writers (and :meth:`set`) call.

        ``slots``: the slot of each row (``set``), else free slots or, with ``evict``, the densest vertex's.
        ``novelty_r``: a row closer than this to a live vertex is not stored. ``duplicate_key``: a row whose entry
        there equals a live vertex's (or an earlier row's) exactly is not stored; it links through that vertex."""
        single = data if isinstance(data, TensorDictBase) and data.batch_dims == 0 else None
        data = self._prep_data(data)
        B = data.shape[0]
        if B == 0:
            return torch.empty(0, dtype=torch.long)
        if slots is not None:
            forced = as_index(slots, "cursor")
            if forced.shape[0] != B:
                raise ValueError(f"cursor has {forced.shape[0]} entries for {B} rows")
            if ((forced < 0) | (forced >= self.capacity)).any():
                raise IndexError(f"cursor {forced[(forced < 0) | (forced >= self.capacity)][0]} out of range")
        else:
            forced = np.full(B, -1, np.int64)
        emb = data.get(self.embedding_key)
        ep = self._int_col(data, self.episode_key, B)
        st = self._int_col(data, self.step_key, B)
        ac = self._int_col(data, self.action_key, B)
        if not self.initialized:
            self._init(data[0])
        a = self._arrays
        # previous step of the same episode
        prev = np.full(B, -1, np.int64)
        link_traj = self.trajectory_edges and ep is not None and st is not None and self.trajectory_degree > 0
        traj_mode = (2 if self.reverse_trajectory else 1) if link_traj else 0
        if link_traj:
            batch_map = {}
            ti = self._traj_index
            for b in range(B):
                key = (int(ep[b]), int(st[b]) - 1)
                bb = batch_map.get(key)
                if bb is not None:
                    prev[b] = -2 - bb
                else:
                    sl = ti.get(key)
                    if sl is not None and a["live"][sl] and a["episode"][sl] == key[0] and a["step"][sl] == key[1]:
                        prev[b] = sl
                batch_map[(int(ep[b]), int(st[b]))] = b
        table = self._emb_table()
        new = np.ascontiguousarray(emb.detach().cpu().numpy())
        use_pre = self.metric != "l2" or B >= 16
        if use_pre:
            chunk = max(16, (1 << 25) // self.capacity)
            if B > chunk:  # bound the [B, N] distance block: insert in chunks of rows (same sequential result)
                out = torch.cat([self.insert_rows(data[i:i + chunk],
                                                  slots=None if slots is None else slots[i:i + chunk],
                                                  evict=evict, novelty_r=novelty_r, duplicate_key=duplicate_key)
                                 for i in range(0, B, chunk)])
                # a row whose slot is reused by a later row was evicted within the batch: -1, as unchunked
                o = out.numpy()
                ok = np.nonzero(o >= 0)[0]
                _, last = np.unique(o[ok][::-1], return_index=True)
                keep = np.zeros(B, bool)
                keep[ok[::-1][last]] = True
                out[~torch.from_numpy(keep)] = -1
                return out
            tab = self._storage.get(self.embedding_key)
            x = emb.detach().to(tab.dtype)
            use_top = novelty_r <= self.density_eps  # the top-k path also finds each row's nearest (duplicates)
            with torch.no_grad():
                dbat = np.ascontiguousarray(self._distances(x, x).float().numpy())
                if use_top and self.metric == "l2":
                    # rank by |t|^2 - 2 x.t (= squared distance minus a per-row constant): one addmm + one top-k
                    # over [B, N]; the k kept get the constant back and a sqrt. Rows that must fall back to a
                    # full scan use the exact L2 in the kernel, so no [B, N] matrix goes to numpy
                    dm = torch.addmm((tab * tab).sum(-1), x, tab.T, alpha=-2.0)
                    use_pre = False
                    dmat = np.zeros((1, 1), np.float32)
                else:
                    dm = self._distances(x, tab).float()
                    dmat = np.ascontiguousarray(dm.numpy())
                    dm = dm.clone() if use_top else dm
                if use_top:  # candidate lists by one vectorised top-k (the kernel checks them / falls back)
                    dead = ~torch.from_numpy(a["live"])
                    if dead.any():
                        dm.masked_fill_(dead, math.inf)
                    kk = min(self.max_degree + 9, self.capacity)
                    topd, topi = torch.topk(dm, kk, dim=-1, largest=False, sorted=True)
                    if self.metric == "l2":
                        topd = topd.add_((x * x).sum(-1, keepdim=True)).clamp_min_(0).sqrt_()
                    topd, topi = np.ascontiguousarray(topd.numpy()), np.ascontiguousarray(topi.numpy())
                else:
                    topd, topi = np.zeros((1, 1), np.float32), np.zeros((1, 1), np.int64)
        else:
            dmat = np.zeros((1, 1), np.float32)
            dbat = np.zeros((1, 1), np.float32)
            topd, topi, use_top = np.zeros((1, 1), np.float32), np.zeros((1, 1), np.int64), False
        new_action = ac if ac is not None else np.full(B, -1, np.int64)
        dup = np.full(B, -1, np.int64) if duplicate_key is None else self._duplicate_refs(data, duplicate_key)
        out = np.empty(B, np.int64)
        evicted = np.empty(B, np.int64)
        hi = K.insert_batch(*self._kargs(), a["live"], a["density"], self.max_degree, self.density_p,
                            self.density_eps, a["free_stack"], a["free_top"], a["in_stack"], table, a["vert_action"],
                            new, new_action, forced, prev, dmat, dbat, use_pre, self.metric == "l2",
                            self.r_min, self.r_max, float(novelty_r), bool(evict), traj_mode,
                            -1.0 if self.trajectory_weight is None else self.trajectory_weight, out, evicted,
                            topi, topd, bool(use_top), dup)
        ok = out >= 0
        rows = np.nonzero(ok)[0]
        if rows.size:
            slots_t = torch.from_numpy(out[rows])
            if single is not None:
                super().set(int(out[0]), single, set_cursor=False)
            else:
                super().set(slots_t, data if rows.size == B else data[torch.from_numpy(rows)], set_cursor=False)
            self._set_last_cursor(slots_t)
            self._len = max(self._len, int(hi) + 1)
        # bookkeeping of the (episode, step) index
        for s in evicted[evicted >= 0]:  # episode/step still hold the evicted vertex's values here
            self._traj_index.pop((int(a["episode"][s]), int(a["step"][s])), None)
            a["episode"][s] = -1
            a["step"][s] = -1
        a["vid"][out[rows]] = self._new_vids(rows.size)
        if ep is not None and st is not None:
            a["episode"][out[rows]] = ep[rows]
            a["step"][out[rows]] = st[rows]
            if link_traj:
                for r in rows:
                    self._traj_index[(int(ep[r]), int(st[r]))] = int(out[r])
        if rows.size or (evicted >= 0).any():
            self._bump_vertices()
        self._bump_edges()
        self._last_evicted = torch.from_numpy(evicted)
        return torch.from_numpy(out)

    def bulk_load(self, data) -> torch.Tensor:
        """Write many vertices into free slots at once and link them with one batched kNN
        (:meth:`rebuild_metric_edges`): much faster than incremental insertion to build a large graph (e.g. from
        a dataset). No eviction: raises ``ValueError`` if they do not fit. Trajectory edges are not created.
        Returns the slots."""
        data = self._prep_data(data)
        B = data.shape[0]
        a = self._arrays
        free = np.nonzero(~a["live"])[0]
        if B > free.size:
            raise ValueError(f"bulk_load of {B} vertices into {free.size} free slots")
        slots = free[:B]
        if not self.initialized:
            self._init(data[0])
        st = torch.from_numpy(slots)
        super().set(st, data, set_cursor=False)
        self._set_last_cursor(st)
        a["live"][slots] = True  # their free-stack entries are skipped lazily
        a["vid"][slots] = self._new_vids(B)
        ac = self._int_col(data, self.action_key, B)
        if ac is not None:
            a["vert_action"][slots] = ac
        ep, stp = self._int_col(data, self.episode_key, B), self._int_col(data, self.step_key, B)
        if ep is not None and stp is not None:
            a["episode"][slots], a["step"][slots] = ep, stp
            for s_, e_, t_ in zip(slots.tolist(), ep.tolist(), stp.tolist()):
                self._traj_index[(e_, t_)] = s_
        self._len = max(self._len, int(slots.max()) + 1)
        self._bump_vertices()
        self.rebuild_metric_edges()
        return st

    # ------------------------------------------------------------------------------------------ storage protocol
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

    def state_dict(self):
        sd = super().state_dict()
        sd["graph"] = {k: torch.from_numpy(v.copy()) for k, v in self._arrays.items()}
        sd["graph_meta"] = self._meta()
        sd["graph_records"] = self.records.to_tensor()
        return sd

    def _meta(self):
        return {"capacity": self.capacity, "max_degree": self.max_degree, "trajectory_degree": self.trajectory_degree,
                "num_masks": self.num_masks, "density_p": self.density_p, "density_eps": self.density_eps,
                "edge_version": self.edge_version, "r_min": self.r_min, "r_max": self.r_max,
                "next_vid": self._next_vid, "pruned_events": self.pruned_events,
                "restored_events": self.restored_events, "persistent_pruning": self.persistent_pruning,
                "trajectory_weight": self.trajectory_weight}

    def _load_records(self, meta, records) -> None:
        self.records.load_tensor(records)
        self._next_vid = int(meta.get("next_vid", 0))
        self.pruned_events = int(meta.get("pruned_events", 0))
        self.restored_events = int(meta.get("restored_events", 0))
        if bool(meta.get("persistent_pruning", self.persistent_pruning)) != self.persistent_pruning:
            import warnings

            warnings.warn(f"loading a graph saved with persistent_pruning={meta.get('persistent_pruning')} into one "
                          f"built with persistent_pruning={self.persistent_pruning}: the latter is kept")
        saved_w = meta.get("trajectory_weight", None)
        if saved_w is not None and self.trajectory_weight is None:
            import warnings

            warnings.warn(f"loading a graph saved with trajectory_weight={saved_w} into one built with "
                          f"trajectory_weight={self.trajectory_weight}: its trajectory edges keep the saved weights "
                          f"until the next rebuild_metric_edges")
        self._fix_trajectory_weights()
        if "next_vid" not in meta:  # saved before vertex ids existed
            a = self._arrays
            a["vid"][:] = -1
            a["vid"][a["live"]] = np.arange(int(a["live"].sum()))
            self._next_vid = int(a["live"].sum())

    def _load_meta_arrays(self, meta, arrays):
        for k in ("capacity", "max_degree", "trajectory_degree", "num_masks"):
            if int(meta[k]) != getattr(self, k):
                hint = " (resize the masks with set_num_masks first)" if k == "num_masks" else ""
                raise ValueError(f"cannot load a graph with {k}={meta[k]} into one with {k}={getattr(self, k)}"
                                 f"{hint}")
        new = {}
        for k in _ARRAY_NAMES:
            if k == "vid" and k not in arrays:  # saved before vertex ids existed: _load_records assigns them
                new[k] = np.full(self.capacity, -1, np.int64)
                continue
            v = arrays[k]
            v = v.numpy() if isinstance(v, torch.Tensor) else np.asarray(v)
            if v.shape != self._arrays[k].shape:
                raise ValueError(f"graph array {k!r} has shape {v.shape}, expected {self._arrays[k].shape}")
            new[k] = np.ascontiguousarray(v.astype(self._arrays[k].dtype, copy=True))
        self._arrays = new
        self.density_p, self.density_eps = float(meta["density_p"]), float(meta["density_eps"])
        self.edge_version = int(meta["edge_version"]) + 1
        self._bump_vertices()
        self._traj_index = {}
        ep, st, live = new["episode"], new["step"], new["live"]
        for s in np.nonzero(live & (ep >= 0))[0]:
            self._traj_index[(int(ep[s]), int(st[s]))] = int(s)

    def load_state_dict(self, state_dict):
        with self._free_len():
            super().load_state_dict(state_dict)
        self._load_meta_arrays(state_dict["graph_meta"], state_dict["graph"])
        self._load_records(state_dict["graph_meta"], state_dict.get("graph_records", torch.zeros(0, 4)))
        self._ensure_contiguous_storage()

    def _ensure_contiguous_storage(self):
        if self.initialized and self._storage is not None:
            e = self._storage.get(self.embedding_key)
            if not e.is_contiguous():
                self._storage.set(self.embedding_key, e.contiguous())

    def dumps(self, path):
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        super().dumps(path)
        import json
        np.savez(path / "graph_arrays.npz", **self._arrays, records=self.records.to_tensor().numpy())
        with open(path / "graph_meta.json", "w") as f:
            json.dump(self._meta(), f)

    def loads(self, path):
        import json
        path = Path(path)
        with self._free_len():
            super().loads(path)
        with open(path / "graph_meta.json") as f:
            meta = json.load(f)
        with np.load(path / "graph_arrays.npz") as z:
            self._load_meta_arrays(meta, {k: z[k] for k in _ARRAY_NAMES if k in z.files})
            self._load_records(meta, z["records"] if "records" in z.files else np.zeros((0, 4), np.int64))
        if self.initialized and self._storage is not None:
            # decouple from the memory-mapped checkpoint files, so in-place kernel writes stay in memory
            self._storage = self._storage.clone()

    # ------------------------------------------------------------------------------- TorchRL length semantics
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

    # ----------------------------------------------------------------------------------------------- vertices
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
        self._bump_vertices(data=False)  # the live slots' rows are unchanged
        self._bump_edges()

    def update_embeddings(self, index, emb) -> None:
        """Overwrite the cached embeddings of live vertices (edges are refreshed by ``rebuild_metric_edges``)."""
        idx = as_index(index, "index")
        self.check_live(idx, "index")
        emb = torch.as_tensor(emb)
        ref = self._storage.get(self.embedding_key)
        if emb.dtype != ref.dtype:
            raise TypeError(f"embedding dtype {emb.dtype} != stored dtype {ref.dtype}")
        if emb.shape != (idx.shape[0], ref.shape[-1]):
            raise ValueError(f"embeddings must have shape {(idx.shape[0], ref.shape[-1])}, got {tuple(emb.shape)}")
        if not torch.isfinite(emb).all():
            raise ValueError("embeddings contain NaN or inf")
        ref[torch.from_numpy(idx)] = emb
        self._bump_vertices()

    def nearest(self, query_emb, k: int = 1):
        """``k`` nearest live vertices of each query embedding ``[Q, D]`` (or ``[D]``): ``(index, distance)``
        ``[Q, k]`` (index -1 / distance inf where fewer than ``k`` live vertices)."""
        q = torch.as_tensor(query_emb)
        squeeze = q.ndim == 1
        q = q.reshape(1, -1) if squeeze else q
        ref = self._storage.get(self.embedding_key) if self.initialized else None
        if ref is None or self.num_vertices == 0:
            raise RuntimeError("nearest() on an empty graph (0 vertices): insert observations before localising or "
                               "planning on it")
        if q.ndim != 2 or q.shape[-1] != ref.shape[-1]:
            raise ValueError(f"query embeddings must have shape [Q, {ref.shape[-1]}], got {tuple(q.shape)}")
        if not q.dtype.is_floating_point or not torch.isfinite(q).all():
            raise ValueError("query embeddings must be finite floats")
        live = self.live_indices()
        d = self._distances(q.to(ref.dtype), ref[live])
        kk = min(int(k), live.numel())
        dv, di = torch.topk(d, kk, dim=-1, largest=False)
        idx = live[di]
        if kk < k:
            idx = torch.cat([idx, idx.new_full((q.shape[0], k - kk), -1)], 1)
            dv = torch.cat([dv, dv.new_full((q.shape[0], k - kk), math.inf)], 1)
        return (idx[0], dv[0]) if squeeze else (idx, dv)

    # ------------------------------------------------------------------------------------------------- edges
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

    def prune(self, i, j, soft: bool | None = None) -> torch.Tensor:
        """The agent failed to traverse ``i->j``. Hard (``soft=False``): the edge(s) ``i->j`` are removed.
        Soft: the failure count grows and the edge is disabled once it reaches ``fail_threshold``;
        :meth:`record_success` restores it. ``soft=None`` means soft iff ``fail_threshold > 1``.
        With ``persistent_pruning`` the failure is also recorded for the vertices' persistent ids (see
        :mod:`uvpn_rl.graph.records`), so a metric-edge rebuild does not bring the edge back.
        Returns bool ``[E]``: an edge ``i->j`` existed."""
        i, j = self._slots(i, j)
        soft = self.fail_threshold > 1 if soft is None else bool(soft)
        a = self._arrays
        found = np.zeros(i.shape[0], bool)
        touched = set()
        for e in range(i.shape[0]):
            ks = np.nonzero(a["nbr"][i[e]] == j[e])[0]
            found[e] = ks.size > 0
            was_usable = bool((~a["dis"][i[e], ks]).any()) if ks.size else False
            recorded = self.records.fail(a["vid"][i[e]], a["vid"][j[e]]) if self.persistent_pruning else 0
            for k in ks:
                if soft:
                    a["fail"][i[e], k] = max(a["fail"][i[e], k] + 1, recorded)  # failures survive rebuilds
                    if a["fail"][i[e], k] >= self.fail_threshold:
                        a["dis"][i[e], k] = True
                else:
                    K.unlink_slot(*self._kargs(), i[e], k)
                    touched.add(int(i[e]))
            if was_usable and not bool((~a["dis"][i[e]][a["nbr"][i[e]] == j[e]]).any()):
                self.pruned_events += 1
        for u in touched:
            a["density"][u] = K.row_density(a["nbr"], a["wgt"], self.max_degree, u, self.density_p,
                                             self.density_eps)
        self._bump_edges()
        return torch.from_numpy(found)

    def record_success(self, i, j) -> None:
        """A traversal of ``i->j`` succeeded: reset its failure count and re-enable it (and, with
        ``persistent_pruning``, unblock the pair's record)."""
        i, j = self._slots(i, j)
        a = self._arrays
        for e in range(i.shape[0]):
            ks = a["nbr"][i[e]] == j[e]
            a["fail"][i[e], ks] = 0
            a["dis"][i[e], ks] = False
            if self.persistent_pruning and self.records.succeed(a["vid"][i[e]], a["vid"][j[e]]) >= self.fail_threshold:
                self.restored_events += 1
        self._bump_edges()

    # --------------------------------------------------------------------------------------------- snapshots
    def snapshot_arrays(self) -> dict[str, torch.Tensor]:
        """The edge and vertex bookkeeping arrays (all but the visited masks) as fixed-shape tensors (copies):
        with :meth:`vertex_data` of the keys a planner reads, what :meth:`load_snapshot` needs to plan on a copy
        of this graph elsewhere (e.g. in a collector worker)."""
        return {k: torch.from_numpy(v.copy()) for k, v in self._arrays.items() if k != "visited"}

    def load_snapshot(self, arrays: dict, vertex_data: dict) -> None:
        """Become a copy of a graph from :meth:`snapshot_arrays` and its vertex data ``{key: [capacity, ...]}``
        (same capacity and degrees). Visited masks are cleared; edge records start empty (a copy reports its
        traversals back to the original by vertex id)."""
        for k, v in arrays.items():
            if k == "visited" or k not in self._arrays:
                continue
            v = v.numpy() if isinstance(v, torch.Tensor) else np.asarray(v)
            if v.shape != self._arrays[k].shape:
                raise ValueError(f"snapshot array {k!r} has shape {tuple(v.shape)}, expected {self._arrays[k].shape}")
            self._arrays[k] = np.ascontiguousarray(v.astype(self._arrays[k].dtype, copy=True))
        self._arrays["visited"][:] = False
        first = TensorDict({k: torch.as_tensor(v)[0] for k, v in vertex_data.items()}, batch_size=[])
        if not self.initialized:
            self._init(first)
        for k, v in vertex_data.items():
            v = torch.as_tensor(v)
            if v.shape[0] != self.capacity:
                raise ValueError(f"snapshot vertex data {k!r} has {v.shape[0]} rows, expected {self.capacity}")
            self._storage.set(k, v.clone())
        self._len = self.capacity
        self.records = EdgeRecords()
        self._traj_index = {}
        self._fix_trajectory_weights()
        self._bump_vertices()
        self._bump_edges()

    # ------------------------------------------------------------------------------ persistent edge knowledge
    def vertex_ids(self, index=None) -> torch.Tensor:
        """Persistent ids of the vertex slots (all, or ``index``); -1 for empty slots. Ids are never reused."""
        v = torch.from_numpy(self._arrays["vid"].copy())
        return v if index is None else v[torch.as_tensor(index)]

    def slots_of(self, ids) -> torch.Tensor:
        """The slot holding each persistent id (-1 where that vertex is no longer in the graph)."""
        ids = np.asarray(torch.as_tensor(ids).reshape(-1).numpy(), np.int64)
        a = self._arrays
        live = np.nonzero(a["live"])[0]
        out = np.full(ids.shape, -1, np.int64)
        if live.size and ids.size:
            vids = a["vid"][live]
            order = np.argsort(vids)
            sv = vids[order]
            pos = np.clip(np.searchsorted(sv, ids), 0, sv.size - 1)
            hit = sv[pos] == ids
            out[hit] = live[order][pos[hit]]
        return torch.from_numpy(out)

    def edge_record(self, i, j) -> tuple[int, int]:
        """``(failures, successes)`` recorded for traversals of the live vertices ``i -> j``."""
        i, j = self._slots(i, j)
        return self.records.get(self._arrays["vid"][i[0]], self._arrays["vid"][j[0]])

    def _forget_dead_records(self) -> None:
        a = self._arrays
        self.records.forget_dead(a["vid"][a["live"]])

    def blocked_pairs(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(src, dst)`` slots of the live vertex pairs whose traversal failures currently block their edge."""
        self._forget_dead_records()
        rec = self.records.blocked(self.fail_threshold)
        if not rec:
            e = torch.zeros(0, dtype=torch.int64)
            return e, e.clone()
        ids = torch.tensor([[u, v] for u, v, _ in rec], dtype=torch.int64)
        src, dst = self.slots_of(ids[:, 0]), self.slots_of(ids[:, 1])
        ok = (src >= 0) & (dst >= 0)
        return src[ok], dst[ok]

    @property
    def num_blocked_pairs(self) -> int:
        return int(self.blocked_pairs()[0].numel())

    def has_failures(self) -> bool:
        """Whether any traversal failure is on record: a pair's record, or a failure count on an edge."""
        return bool(self.records.blocked(1)) or bool(self._arrays["fail"].any())

    def report_walks(self, src_ids, dst_ids) -> int:
        """The agent walked ``u -> v`` (by persistent id): one env step led from the observation of vertex ``u``
        to that of ``v``, exactly. That is a traversal that succeeded, whatever the planner's attempts at it
        failed (the low level missed the move): a pair with failures on record is recorded as a success (failures
        reset, its edges re-enabled, unblocked); pairs without failures are left as they are (no record is
        made). Pairs whose vertices left the graph are ignored. Returns the number of pairs restored."""
        src, dst = self.slots_of(src_ids).numpy(), self.slots_of(dst_ids).numpy()
        ok = (src >= 0) & (dst >= 0) & (src != dst)
        if not ok.any():
            return 0
        a = self._arrays
        pairs = sorted({(int(u), int(v)) for u, v in zip(src[ok], dst[ok])})
        failed = [(u, v) for u, v in pairs
                  if self.records.get(a["vid"][u], a["vid"][v])[0] > 0
                  or bool((a["fail"][u][a["nbr"][u] == v] > 0).any())]
        if failed:
            f = np.asarray(failed, np.int64)
            self.record_success(f[:, 0], f[:, 1])
        return len(failed)

    def report_traversals(self, src_ids, dst_ids, success: bool) -> int:
        """Apply traversals reported by id (e.g. by collector workers acting on a snapshot of this graph):
        failures prune (and record) ``u -> v``, successes record it (restoring a blocked pair). Pairs whose
        vertices left the graph are ignored. Returns the number applied."""
        src, dst = self.slots_of(src_ids), self.slots_of(dst_ids)
        ok = ((src >= 0) & (dst >= 0) & (src != dst)).numpy()
        if not ok.any():
            return 0
        s, d = src.numpy()[ok], dst.numpy()[ok]
        if success:
            self.record_success(s, d)
        else:
            self.prune(s, d)
        return int(ok.sum())

    def _enforce_records(self) -> None:
        """Blocked pairs keep their metric edges out after a rebuild (hard mode: unlinked; soft: disabled)."""
        self._forget_dead_records()
        rec = self.records.blocked(self.fail_threshold)
        if not rec or not self.persistent_pruning:
            return
        ids = torch.tensor([[u, v] for u, v, _ in rec], dtype=torch.int64)
        src, dst = self.slots_of(ids[:, 0]).numpy(), self.slots_of(ids[:, 1]).numpy()
        a, M = self._arrays, self.max_degree
        touched = set()
        for (_, _, fails), u, v in zip(rec, src, dst):
            if u < 0 or v < 0:
                continue
            for k in np.nonzero(a["nbr"][u, :M] == v)[0]:
                if self.fail_threshold > 1:
                    a["dis"][u, k], a["fail"][u, k] = True, fails
                else:
                    K.unlink_slot(*self._kargs(), u, k)
                    touched.add(int(u))
        for u in touched:
            a["density"][u] = K.row_density(a["nbr"], a["wgt"], M, u, self.density_p, self.density_eps)

    def rebuild_metric_edges(self, embeddings=None, batch_size: int = 1024) -> None:
        """Recompute every metric edge from the (optionally new) embeddings: each live vertex gets its
        ``max_degree`` nearest live vertices within ``(r_min, r_max)``. ``embeddings``: ``[num_vertices, D]``
        aligned with :meth:`live_indices`, or ``[capacity, D]``. Trajectory edge weights are recomputed with the
        metric (kept at :attr:`trajectory_weight` where set); user edges are kept as they are. Metric-edge failure
        counts and visited flags are reset, but pairs blocked by recorded failures (``persistent_pruning``) stay out:
        unlinked, or disabled in soft mode. With :attr:`shortcut_jaccard` > 0, :meth:`filter_shortcuts` then unlinks
        the metric edges whose ends share too few neighbours (:attr:`shortcuts_filtered` counts them)."""
        live = self.live_indices()
        if not self.initialized or live.numel() == 0:
            return
        ref = self._storage.get(self.embedding_key)
        if embeddings is not None:
            e = torch.as_tensor(embeddings)
            if e.dtype != ref.dtype:
                raise TypeError(f"embedding dtype {e.dtype} != stored dtype {ref.dtype}")
            if e.ndim != 2 or e.shape[-1] != ref.shape[-1] or e.shape[0] not in (live.numel(), self.capacity):
                raise ValueError(f"embeddings must have shape [{live.numel()} or {self.capacity}, {ref.shape[-1]}],"
                                 f" got {tuple(e.shape)}")
            if not torch.isfinite(e[live] if e.shape[0] == self.capacity else e).all():
                raise ValueError("embeddings contain NaN or inf")
            ref[live] = e[live] if e.shape[0] == self.capacity else e
            self._bump_vertices()
        a = self._arrays
        M = self.max_degree
        idx_all, d_all = knn_table(ref[live], live, M, self.r_min, self.r_max, batch_size,
                                   None if self.metric == "l2" else self._distances)
        K.clear_region(*self._kargs(), 0, M)
        K.link_knn(*self._kargs(), a["live"], a["density"], M, self.density_p, self.density_eps,
                   live.numpy().astype(np.int64), idx_all, d_all, ref.numpy(), self.metric == "l2",
                   self.r_min, self.r_max)
        self._enforce_records()
        if self.shortcut_jaccard > 0:
            self.filter_shortcuts()
        if self.trajectory_degree and self.trajectory_weight is None:
            if self.metric == "l2":
                K.reweigh_trajectory(a["nbr"], a["wgt"], a["kind"], ref.numpy(), M, M + self.trajectory_degree)
            else:
                nb, kd = a["nbr"][:, M:], a["kind"][:, M:]
                u, k = np.nonzero((nb >= 0) & (kd == KIND_TRAJECTORY))
                if u.size:
                    x, y = ref[torch.from_numpy(u)], ref[torch.from_numpy(nb[u, k])]
                    w = torch.stack([self._distances(x[q:q + 1], y[q:q + 1])[0, 0] for q in range(u.size)])
                    a["wgt"][u, k + M] = w.double().numpy()
        self._bump_edges()

    def filter_shortcuts(self, threshold: float | None = None, passes: int | None = None) -> int:
        """Unlink the metric edges whose two ends share too few neighbours; returns how many were unlinked.

        A learned metric that puts two distant places close (the two sides of a thin wall, two similar-looking
        spots several moves apart) links them by an edge the graph's shortest paths then run through: a
        short circuit, the failure mode of neighbourhood graphs known from Isomap. The ends of a true local edge
        have overlapping neighbourhoods, because the places around them are near both; the ends of a short
        circuit do not, beyond other short circuits. So an edge ``u -> v`` is kept when the Jaccard overlap
        ``|N(u) & N(v)| / |N(u) | N(v)|`` of their neighbour sets (every usable edge, in either direction, every
        kind) is at least ``threshold`` (default :attr:`shortcut_jaccard`). The overlaps are computed again on the
        kept edges ``passes`` times (default :attr:`shortcut_passes`): short circuits that share neighbours only
        through each other lose them together. Only metric edges are unlinked (trajectory and user edges, walked
        or given, are kept and count as neighbours); unlike a pruned edge, an unlinked one is not remembered, and
        the next :meth:`rebuild_metric_edges` proposes it again from the metric and filters it again. Densities of
        the rows changed are recomputed. :meth:`rebuild_metric_edges` calls this when :attr:`shortcut_jaccard` > 0.
        """
        t = self.shortcut_jaccard if threshold is None else threshold
        passes = self.shortcut_passes if passes is None else passes
        if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) or not 0.0 <= float(t) < 1.0:
            raise ValueError(f"threshold must be a number in [0, 1), got {t!r}")
        if isinstance(passes, bool) or not isinstance(passes, (int, np.integer)) or passes < 1:
            raise ValueError(f"passes must be an int >= 1, got {passes!r}")
        self.shortcuts_filtered = 0
        if not self.initialized or float(t) == 0.0 or self.num_vertices < 3:
            return 0
        from scipy import sparse

        a, M, C = self._arrays, self.max_degree, self.capacity
        touched: set[int] = set()
        for _ in range(int(passes)):
            nb = a["nbr"]
            usable = (nb >= 0) & ~a["dis"] & np.isfinite(a["wgt"])
            u, k = np.nonzero(usable)
            v = nb[u, k]
            adj = sparse.csr_matrix((np.ones(u.size, np.float32), (u, v)), shape=(C, C))
            adj = ((adj + adj.T) > 0).astype(np.float32).tocsr()  # undirected neighbour sets
            deg = np.diff(adj.indptr)
            cand = (k < M) & (a["kind"][u, k] == KIND_METRIC)
            cu, ck, cv = u[cand], k[cand], v[cand]
            if cu.size == 0:
                break
            shared = np.asarray(adj[cu].multiply(adj[cv]).sum(axis=1)).ravel()
            jac = shared / np.maximum(deg[cu] + deg[cv] - shared, 1)
            drop = np.nonzero(jac < float(t))[0]
            if drop.size == 0:
                break
            for q in drop:
                K.unlink_slot(*self._kargs(), int(cu[q]), int(ck[q]))
            touched.update(int(x) for x in np.unique(cu[drop]))
            self.shortcuts_filtered += int(drop.size)
        for r in touched:
            a["density"][r] = K.row_density(a["nbr"], a["wgt"], M, r, self.density_p, self.density_eps)
        if touched:
            self._bump_edges()
        return self.shortcuts_filtered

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

    # ----------------------------------------------------------------------------------------- visited masks
    def _mask_ids(self, mask_ids):
        if mask_ids is None:
            return np.arange(self.num_masks)
        m = as_index(mask_ids, "mask_id")
        if ((m < 0) | (m >= self.num_masks)).any():
            raise ValueError(f"mask_id {int(m[(m < 0) | (m >= self.num_masks)][0])} out of range "
                             f"[0, {self.num_masks})")
        return m

    def set_num_masks(self, n: int) -> None:
        """Resize the visited-edge masks to ``n`` (an int >= 1, else ``ValueError``); all masks are cleared.
        ``state_dict`` / ``dumps`` record the new count (a graph loads only a state with its own count)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"num_masks must be an int >= 1, got n={n!r}")
        self._arrays["visited"] = np.zeros((int(n), *self._arrays["nbr"].shape), bool)
        self.num_masks = int(n)

    def reset_visited(self, mask_ids=None) -> None:
        """Clear visited-edge masks (all, or the given ids): call when the goal is reset."""
        self._arrays["visited"][self._mask_ids(mask_ids)] = False

    def mark_visited(self, i, j, mask_id=0) -> None:
        """Mark the edge(s) ``i->j`` visited in mask ``mask_id`` (int or one per pair)."""
        i, j = self._slots(i, j)
        m = self._mask_ids(mask_id)
        if m.shape[0] == 1:
            m = np.repeat(m, i.shape[0])
        if m.shape[0] != i.shape[0]:
            raise ValueError(f"mask_id must be an int or have {i.shape[0]} entries")
        a = self._arrays
        for e in range(i.shape[0]):
            a["visited"][m[e], i[e], a["nbr"][i[e]] == j[e]] = True

    # ------------------------------------------------------------------------------------------------ search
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
