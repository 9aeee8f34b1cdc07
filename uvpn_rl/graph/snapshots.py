"""Saving and loading the graph: TorchRL ``state_dict`` / ``dumps`` / ``loads``, and planning snapshots.

:class:`SnapshotMixin` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`: the TorchRL storage's own state plus the
edge arrays (``graph``), the configuration that must match and the counters (``graph_meta``) and the edge records
(``graph_records``); ``snapshot_arrays`` / ``load_snapshot`` copy a graph for planning elsewhere.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from .edge_state import ARRAY_NAMES
from .records import EdgeRecords


class SnapshotMixin:
    """Snapshots of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`; placed before the TorchRL storage in the MRO, so
    its ``state_dict`` / ``load_state_dict`` / ``dumps`` / ``loads`` extend TorchRL's (``super()``)."""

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
        for k in ARRAY_NAMES:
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
        ep, st, live = new["episode"], new["step"], new["live"]
        s = np.nonzero(live & (ep >= 0))[0]  # (episode, step) -> slot; a repeated key keeps its highest slot
        self._traj_index = dict(zip(zip(ep[s].tolist(), st[s].tolist()), s.tolist()))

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
        """Load a graph written by :meth:`dumps` (TorchRL's storage files plus ``graph_arrays.npz`` and
        ``graph_meta.json``), read as data: the arrays without pickle, then the whole graph checked
        (:func:`~uvpn_rl.graph.invariants.check_invariants`: edge indices, kinds, weights, reverse links,
        densities, free slots, ids, records). A snapshot that fails anywhere raises one ``ValueError`` naming the
        directory and the first fault, and leaves this graph exactly as it was."""
        path = Path(path)
        backup = _deep_copy(self.state_dict()) if self.initialized else None
        arrays0, meta0 = {k: v.copy() for k, v in self._arrays.items()}, self._meta()
        try:
            self._loads(path)
            from .invariants import check_invariants

            problems = check_invariants(self)
            if problems:
                raise ValueError(f"{len(problems)} broken invariant(s), the first: {problems[0]}")
        except Exception as e:
            if backup is not None:
                self.load_state_dict(backup)
            else:  # an empty graph stays empty
                self._reset_empty(arrays0, meta0)
            msg = f"{type(e).__name__}: {e}" if not isinstance(e, ValueError) else str(e)
            raise ValueError(f"graph snapshot {str(path)!r} cannot be loaded: {msg}".replace("\n", " ")) from None

    def _reset_empty(self, arrays, meta) -> None:
        self._arrays = arrays
        self._storage, self.initialized, self._len = None, False, 0
        self.edge_version = int(meta["edge_version"])
        self._next_vid = int(meta["next_vid"])
        self.records = EdgeRecords()
        self._traj_index = {}

    def _loads(self, path: Path) -> None:
        import json

        from .._npz import read_npz

        for name in ("graph_meta.json", "graph_arrays.npz"):
            if not (path / name).is_file():
                raise ValueError(f"no {name} in it (a directory written by EpisodicMemoryGraph.dumps holds one)")
        try:
            meta = json.loads((path / "graph_meta.json").read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"graph_meta.json is not JSON ({e})") from None
        if not isinstance(meta, dict):
            raise ValueError(f"graph_meta.json holds a {type(meta).__name__}, not an object")
        z = read_npz(path / "graph_arrays.npz", "graph arrays")
        missing = [k for k in ARRAY_NAMES if k not in z and k != "vid"]
        if missing:
            raise ValueError(f"graph_arrays.npz has no array {missing[0]!r}")
        with self._free_len():
            super().loads(path)
        self._load_meta_arrays(meta, {k: z[k] for k in ARRAY_NAMES if k in z})
        records = z.get("records", np.zeros((0, 4), np.int64))
        if records.ndim != 2 or records.shape[1] != 4 or records.dtype.kind not in "iu":
            raise ValueError(f"graph_arrays.npz 'records' has shape {list(records.shape)} and dtype {records.dtype}, "
                             f"expected [n, 4] integers")
        self._load_records(meta, records)
        if self.initialized and self._storage is not None:
            # decouple from the memory-mapped checkpoint files, so in-place kernel writes stay in memory
            self._storage = self._storage.clone()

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


def _deep_copy(obj):
    """A copy of a state dict whose tensors and arrays share no memory with the original."""
    if isinstance(obj, torch.Tensor):
        return obj.clone()
    if isinstance(obj, np.ndarray):
        return obj.copy()
    if hasattr(obj, "clone") and hasattr(obj, "batch_size"):  # a TensorDict
        return obj.clone()
    if isinstance(obj, dict):
        return {k: _deep_copy(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_deep_copy(v) for v in obj)
    return obj
