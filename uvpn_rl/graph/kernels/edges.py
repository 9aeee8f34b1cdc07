"""Edge bookkeeping kernels: link / unlink a slot, row density, add / remove vertices and edges, clear a region.

The edge layout is described in :mod:`uvpn_rl.graph.kernels`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

INF = np.inf


@njit(cache=True, nogil=True)
def _unlink(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, u, k):
    K = nbr.shape[1]
    v = nbr[u, k]
    if v < 0:
        return
    e = u * K + k
    p = in_prev[e]
    n = in_next[e]
    if p >= 0:
        in_next[p] = n
    else:
        in_head[v] = n
    if n >= 0:
        in_prev[n] = p
    in_prev[e] = -1
    in_next[e] = -1
    nbr[u, k] = -1
    wgt[u, k] = INF
    act[u, k] = -1
    kind[u, k] = 0
    fail[u, k] = 0
    dis[u, k] = False
    for m in range(visited.shape[0]):
        visited[m, u, k] = False


@njit(cache=True, nogil=True)
def _link(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, u, k, v, w, a, kd):
    K = nbr.shape[1]
    e = u * K + k
    nbr[u, k] = v
    wgt[u, k] = w
    act[u, k] = a
    kind[u, k] = kd
    fail[u, k] = 0
    dis[u, k] = False
    for m in range(visited.shape[0]):
        visited[m, u, k] = False
    h = in_head[v]
    in_next[e] = h
    in_prev[e] = -1
    if h >= 0:
        in_prev[h] = e
    in_head[v] = e


@njit(cache=True, nogil=True)
def _row_density(nbr, wgt, n_metric, u, p, eps):
    s = 0.0
    for k in range(n_metric):
        if nbr[u, k] >= 0:
            e = wgt[u, k]
            if e < eps:
                e = eps
            s += 1.0 / (e * e) if p == 2.0 else 1.0 / e**p  # a square, as numpy's ** 2.0 computes it
    return s


@njit(cache=True, nogil=True)
def recompute_all_densities(nbr, wgt, n_metric, live, density, p, eps):
    for u in range(nbr.shape[0]):
        density[u] = _row_density(nbr, wgt, n_metric, u, p, eps) if live[u] else 0.0


@njit(cache=True, nogil=True)
def _add_edge(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, u, v, w, a, kd, lo, hi):
    """Add u->v in slot range [lo, hi). Existing u->v there: updated in place. Full: replace the heaviest
    edge if ``w`` is lighter, else drop. Returns 1 if stored, 0 if dropped."""
    free = -1
    worst = -1
    worst_w = -1.0
    for k in range(lo, hi):
        d = nbr[u, k]
        if d == v:
            wgt[u, k] = w
            if a >= 0:
                act[u, k] = a
            kind[u, k] = kd
            return 1
        if d < 0:
            if free < 0:
                free = k
        elif wgt[u, k] > worst_w:
            worst_w = wgt[u, k]
            worst = k
    if free < 0:
        if worst < 0 or not (w < worst_w):
            return 0
        _unlink(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, u, worst)
        free = worst
    _link(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, u, free, v, w, a, kd)
    return 1


@njit(cache=True, nogil=True)
def add_edges_kernel(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, density, n_metric, p, eps,
                     src, dst, w, a, kd, lo, hi):
    stored = np.zeros(src.shape[0], np.bool_)
    for i in range(src.shape[0]):
        stored[i] = _add_edge(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev,
                              src[i], dst[i], w[i], a[i], kd, lo, hi) == 1
        if lo < n_metric:
            density[src[i]] = _row_density(nbr, wgt, n_metric, src[i], p, eps)
    return stored


@njit(cache=True, nogil=True)
def _remove_vertex(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, density,
                   n_metric, p, eps, u):
    K = nbr.shape[1]
    for k in range(K):
        _unlink(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, u, k)
    e = in_head[u]
    while e >= 0:
        nxt = in_next[e]
        s = e // K
        k = e - s * K
        _unlink(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, s, k)
        if k < n_metric:
            density[s] = _row_density(nbr, wgt, n_metric, s, p, eps)
        e = nxt
    live[u] = False
    density[u] = 0.0


@njit(cache=True, nogil=True)
def remove_vertices(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, density,
                    n_metric, p, eps, free_stack, free_top, in_stack, verts):
    for i in range(verts.shape[0]):
        u = verts[i]
        if live[u]:
            _remove_vertex(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, density,
                           n_metric, p, eps, u)
            if not in_stack[u]:
                free_stack[free_top[0]] = u
                free_top[0] += 1
                in_stack[u] = True


@njit(cache=True, nogil=True)
def clear_region(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, lo, hi):
    for u in range(nbr.shape[0]):
        for k in range(lo, hi):
            _unlink(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, u, k)
