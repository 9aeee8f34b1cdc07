"""The shortcut filter of the graph: unlink metric edges whose two ends share too few neighbours.

:class:`ShortcutFilterMixin` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`.
"""

from __future__ import annotations

import numpy as np

from . import kernels as K
from .edge_state import KIND_METRIC


class ShortcutFilterMixin:
    """``filter_shortcuts`` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph` (``shortcut_jaccard``,
    ``shortcut_passes``, ``shortcuts_filtered``). Expects the edge state."""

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
