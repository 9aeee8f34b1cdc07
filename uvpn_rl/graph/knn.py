"""k-nearest-neighbour table of a metric-edge rebuild: batched matmul + top-k in torch (exact), or from the graph's
HNSW index (:mod:`.ann`)."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch


def knn_table(tab: torch.Tensor, live: torch.Tensor, M: int, r_min: float, r_max: float, batch_size: int,
              distances: Callable | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ``M`` nearest rows of ``tab`` (the live vertices' embeddings ``[L, D]``, slots ``live``) to each row,
    itself excluded, within ``(r_min, r_max)``.

    ``distances=None`` is the exact L2 metric, ranked in matmul form (``|t|^2 - 2 x.t``, the row constant added
    back after the top-k); else ``distances(x [B, D], tab [L, D]) -> [B, L]``. Rows are processed ``batch_size``
    at a time. Returns ``(idx [L, M] int64 slots (-1 none), dist [L, M] float64 (inf none))``, ascending."""
    L = live.numel()
    idx_all = np.full((L, M), -1, np.int64)
    d_all = np.full((L, M), np.inf)
    kk = min(M + 1, L)
    l2 = distances is None
    lo, hi = (r_min ** 2, r_max ** 2) if l2 else (r_min, r_max)
    tn = (tab * tab).sum(-1) if l2 else None
    for c in range(0, L, batch_size):
        x = tab[c:c + batch_size]
        with torch.no_grad():
            if l2:  # rank by |t|^2 - 2 x.t (squared distance minus a row constant), added back after top-k
                d = torch.addmm(tn, x, tab.T, alpha=-2.0)
            else:
                d = distances(x, tab).float()
        r = torch.arange(c, min(c + batch_size, L))
        d[r - c, r] = math.inf
        if lo > 0:  # r_min must be masked before the top-k; r_max is applied to the (ascending) result
            if l2:
                d.add_(tn[c:c + batch_size, None])
            d.masked_fill_(d <= lo, math.inf)
            if l2:
                d.sub_(tn[c:c + batch_size, None])
        dv, di = torch.topk(d, kk, dim=-1, largest=False)
        dv, di = dv[:, :M].double(), di[:, :M]
        if l2:
            dv = (dv + tn[c:c + batch_size, None].double()).clamp_min_(0)
        dv = torch.where(dv < hi, dv, math.inf)
        if l2:
            dv = dv.sqrt()
        di = torch.where(torch.isfinite(dv), live[di], torch.full_like(di, -1))
        idx_all[c:c + batch_size, :di.shape[1]] = di.numpy()
        d_all[c:c + batch_size, :dv.shape[1]] = dv.numpy()
    return idx_all, d_all


def ann_knn_table(index, tab: np.ndarray, live: np.ndarray, M: int, r_min: float, r_max: float,
                  batch_size: int = 65536) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`knn_table` (L2), the candidates from ``index`` (an :class:`~uvpn_rl.graph.ann.HnswIndex` holding
    the live vertices): each row's ``M + 8`` nearest by the index (searched with ``ef = 8 (M + 8)``: a rebuild
    is rare and every edge it misses stays missing), itself and those outside ``(r_min, r_max)`` dropped, the
    first ``M`` kept."""
    L = live.shape[0]
    idx_all = np.full((L, M), -1, np.int64)
    d_all = np.full((L, M), np.inf)
    kk = min(M + 8, L)
    for c in range(0, L, batch_size):
        idx, d = index.search(tab[c:c + batch_size], kk, expansion=8 * kk)
        d = d.astype(np.float64)
        ok = (idx >= 0) & (idx != live[c:c + batch_size, None]) & (d > r_min) & (d < r_max)
        d = np.where(ok, d, np.inf)
        order = np.argsort(d, axis=1, kind="stable")[:, :M]
        d = np.take_along_axis(d, order, 1)
        i = np.where(np.isfinite(d), np.take_along_axis(idx, order, 1), -1)
        idx_all[c:c + batch_size, :i.shape[1]] = i
        d_all[c:c + batch_size, :d.shape[1]] = d
    return idx_all, d_all
