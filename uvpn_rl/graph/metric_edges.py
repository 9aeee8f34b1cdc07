"""The graph's local metric: distances, nearest vertices, embedding updates and metric-edge rebuilds.

:class:`MetricEdgesMixin` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from . import kernels as K
from .edge_state import KIND_TRAJECTORY
from .indices import as_index
from .knn import ann_knn_table, knn_table


class MetricEdgesMixin:
    """Distances between embeddings (``metric``), ``nearest``, ``update_embeddings`` and
    ``rebuild_metric_edges`` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`. Expects the edge state, the failure
    records (``_enforce_records``) and the shortcut filter (``filter_shortcuts``)."""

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
        ann = self._ann_index()
        if ann is None:
            idx_all, d_all = knn_table(ref[live], live, M, self.r_min, self.r_max, batch_size,
                                       None if self.metric == "l2" else self._distances)
        else:
            idx_all, d_all = ann_knn_table(ann, ref[live].numpy(), live.numpy(), M, self.r_min, self.r_max)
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
