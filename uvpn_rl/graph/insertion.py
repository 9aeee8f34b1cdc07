"""Inserting vertices into the graph: checks of the stored rows, batched sequential insertion, bulk loads.

:class:`InsertionMixin` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`: ``insert_rows`` (what the writers and
``set`` call), ``bulk_load``, and the exact-duplicate lookups (``exact_vertices``).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase

from . import kernels as K
from .ann import HnswIndex, KnnIndex
from .indices import as_index


def action_indices(value: torch.Tensor, key) -> np.ndarray:
    """The int64 ``[N]`` action index of each row of ``value``, the action entry of ``N`` rows to store.

    Accepted: an integer index ``[N]`` (or ``[N, 1]``, any trailing size-1 dims), taken as is; or a one-hot
    ``[N, num_actions]`` (TorchRL's ``OneHot`` spec; integer or bool, ``num_actions >= 2``, exactly one 1 per row
    and 0 elsewhere), converted to the index of its 1. Anything else (a floating-point action, e.g. a continuous
    one; a bool index; a multi-column integer action that is not one-hot; more dims) raises ``ValueError`` naming
    ``key``, the shape and the dtype."""
    shape, dtype = list(value.shape), value.dtype
    what = f"action {key!r} of shape {shape} and dtype {dtype}"
    expected = ("the graph stores discrete actions: an integer index of shape [N] (or [N, 1]) or a one-hot "
                "[N, num_actions] (integer or bool, exactly one 1 per row)")
    if dtype.is_floating_point or dtype.is_complex:
        raise ValueError(f"{what}: {expected}; a floating-point action (e.g. a continuous one) has no index")
    n = value.shape[0] if value.ndim else 0
    width = math.prod(shape[1:]) if value.ndim else 0
    if value.ndim >= 1 and width == 1:
        if dtype == torch.bool:
            raise ValueError(f"{what}: {expected}; a bool action must be one-hot")
        return np.ascontiguousarray(value.reshape(n, 1)[:, 0].cpu().numpy().astype(np.int64))
    if value.ndim != 2:
        raise ValueError(f"{what}: {expected}")
    x = value.detach().cpu()
    ok = ((x == 0) | (x == 1)).all(-1) & ((x != 0).sum(-1) == 1)
    if not bool(ok.all()):
        r = int(torch.nonzero(~ok)[0, 0])
        raise ValueError(f"{what} is not one-hot: row {r} is {x[r].tolist()}; {expected}")
    return np.ascontiguousarray(x.to(torch.int64).argmax(-1).numpy())


# the kernel's distance / candidate arguments when unused (placeholders it does not read)
_NONE_F32 = np.zeros((1, 1), np.float32)
_NONE_I64 = np.zeros((1, 1), np.int64)


class _OneRow:
    """One vertex row (a TensorDict of batch size ``[]``) read as a batch of one, as insertion reads it: each entry
    read gets its batch dim then (``unsqueeze(0)`` of the whole TensorDict costs more than inserting the row)."""

    batch_dims = 1
    shape = torch.Size([1])

    def __init__(self, td):
        self.td = td

    def get(self, key, default=None):
        v = self.td.get(key, None)
        return default if v is None else v.unsqueeze(0)

    def keys(self, *args, **kwargs):
        return self.td.keys(*args, **kwargs)

    def __getitem__(self, index):
        if index != 0:
            raise IndexError(f"index {index!r} of a batch of one row")
        return self.td


class InsertionMixin:
    """Vertex insertion of :class:`~uvpn_rl.graph.EpisodicMemoryGraph` (see its docstring for the linking rules).
    Expects the TorchRL storage (``_storage``, ``_init``, ``set``), the edge state (:class:`EdgeStateMixin`) and
    ``_distances`` (:class:`MetricEdgesMixin`)."""

    def _emb_table(self):
        return self._storage.get(self.embedding_key).numpy()

    def _prep_data(self, data):
        if not isinstance(data, TensorDictBase):
            raise TypeError(f"EpisodicMemoryGraph stores TensorDicts, got {type(data).__name__}")
        if data.batch_dims == 0:
            data = _OneRow(data)
        if data.batch_dims != 1:
            raise ValueError(f"expected a TensorDict with one batch dimension, got batch_size {data.batch_size}")
        ek = self.embedding_key
        emb = data.get(ek, None)
        if emb is None:
            raise KeyError(f"data has no embedding key {ek!r}")
        if not isinstance(emb, torch.Tensor):
            raise TypeError(f"embedding {ek!r} must be a tensor, got {type(emb).__name__}")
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
        finite = np.isfinite(emb.detach().numpy()).all() if emb.device.type == "cpu" else torch.isfinite(emb).all()
        if not finite:
            raise ValueError(f"embedding {ek!r} contains NaN or inf")
        return data

    def _action_col(self, data):
        """The action index of each row (:func:`action_indices`), or ``None`` without an action key: checked before
        anything is stored."""
        key = self.action_key
        v = None if key is None else data.get(key, None)
        return None if v is None else action_indices(v, key)

    def _int_col(self, data, key, B):
        v = None if key is None else data.get(key, None)
        if v is None:
            return None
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
        ac = self._action_col(data)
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
        ann = self._ann_index()
        use_top = novelty_r <= self.density_eps  # the top-k path also finds each row's nearest (duplicates)
        use_pre = self.metric != "l2" or B >= 16 or (ann is not None and use_top)
        if use_pre:
            # bound the [B, N] distance block (no such block with the index's candidates: only [B, B])
            chunk = 4096 if ann is not None and use_top else max(16, (1 << 25) // self.capacity)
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
            with torch.no_grad():
                dbat = np.ascontiguousarray(self._distances(x, x).float().numpy())
                if ann is not None and use_top:  # candidates from the HNSW index (ascending, -1 / inf padded)
                    use_pre = False
                    dmat = _NONE_F32
                    topi, topd = ann.search(new, min(self.max_degree + 9, self.capacity))
                elif use_top and self.metric == "l2":
                    # rank by |t|^2 - 2 x.t (= squared distance minus a per-row constant): one addmm + one top-k
                    # over [B, N]; the k kept get the constant back and a sqrt. Rows that must fall back to a
                    # full scan use the exact L2 in the kernel, so no [B, N] matrix goes to numpy
                    dm = torch.addmm((tab * tab).sum(-1), x, tab.T, alpha=-2.0)
                    use_pre = False
                    dmat = _NONE_F32
                else:
                    dm = self._distances(x, tab).float()
                    dmat = np.ascontiguousarray(dm.numpy())
                    dm = dm.clone() if use_top else dm
                if use_top and ann is None:  # candidate lists by one vectorised top-k (the kernel checks them)
                    dead = ~torch.from_numpy(a["live"])
                    if dead.any():
                        dm.masked_fill_(dead, math.inf)
                    kk = min(self.max_degree + 9, self.capacity)
                    topd, topi = torch.topk(dm, kk, dim=-1, largest=False, sorted=True)
                    if self.metric == "l2":
                        topd = topd.add_((x * x).sum(-1, keepdim=True)).clamp_min_(0).sqrt_()
                    topd, topi = np.ascontiguousarray(topd.numpy()), np.ascontiguousarray(topi.numpy())
                elif not use_top:
                    topd, topi = _NONE_F32, _NONE_I64
        else:
            dmat = dbat = topd = _NONE_F32
            topi, use_top = _NONE_I64, False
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
                self._write_rows(int(out[0]), single)
            else:
                self._write_rows(slots_t, data if rows.size == B else data[torch.from_numpy(rows)])
            self._set_last_cursor(int(out[rows[-1]]) if single is not None else slots_t)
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
            if ann is not None:  # the index follows: written slots get their vectors, emptied ones leave
                changed = np.unique(np.concatenate([out[rows], evicted[evicted >= 0]]))
                gone = ~a["live"][changed]
                ann.remove(changed[gone])
                ann.upsert(changed[~gone], table[changed[~gone]])
                self._ann_synced = self._vertex_data_version
        self._bump_edges()
        self._last_evicted = torch.from_numpy(evicted)
        return torch.from_numpy(out)

    def _ann_index(self):
        """The HNSW index of ``knn_index="usearch"``, holding exactly the live vertices' current embeddings (rebuilt
        when the vertex data changed other than through insertion); ``None`` with ``knn_index="exact"`` or before
        the first write."""
        if self.knn_index is KnnIndex.exact or not self.initialized or self._storage is None:
            return None
        if self._ann is None or self._ann_synced != self._vertex_data_version or self._ann.stale:
            table = self._emb_table()
            if self._ann is None:
                self._ann = HnswIndex(table.shape[1], self.capacity)
            live = np.flatnonzero(self._arrays["live"])
            self._ann.reset(live, table[live])
            self._ann_synced = self._vertex_data_version
        return self._ann

    def _write_rows(self, cursor, data) -> None:
        """Write the vertex data ``data`` (rows, or one row for an int ``cursor``) into the storage at ``cursor``.
        When ``data`` has exactly the stored leaves, each leaf is copied into its storage tensor directly (what
        TorchRL's ``set`` ends in, without its per-call TensorDict indexing); anything else goes through
        TorchRL's ``set``."""
        lead = 0 if isinstance(cursor, int) else 1
        dests = dict(self._storage.items(include_nested=True, leaves_only=True))
        vals = dict(data.items(include_nested=True, leaves_only=True))
        if vals.keys() == dests.keys() and all(
                isinstance(v, torch.Tensor) and v.shape[lead:] == dests[k].shape[1:] for k, v in vals.items()):
            for k, v in vals.items():
                dests[k][cursor] = v
            self._bump_mutation_revision()  # as TorchRL's set: samplers' caches of the contents are stale
            return
        super().set(cursor, data, set_cursor=False)

    def bulk_load(self, data) -> torch.Tensor:
        """Write many vertices into free slots at once and link them with one batched kNN
        (:meth:`rebuild_metric_edges`): much faster than incremental insertion to build a large graph (e.g. from
        a dataset). No eviction: raises ``ValueError`` if they do not fit. Trajectory edges are not created.
        Returns the slots."""
        data = self._prep_data(data)
        B = data.shape[0]
        ac = self._action_col(data)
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
