"""numba kernels of the episodic memory graph (all in one module so that ``cache=True`` compiles once).

Edge layout (shared by every kernel), for a graph of ``N`` vertex slots and ``K`` edge slots per vertex:

- ``nbr[N, K]`` int64: destination of the out-edge in slot ``(u, k)``; ``-1`` = empty slot.
- ``wgt[N, K]`` float64: edge weight (a distance, ``>= 0``).
- ``act[N, K]`` int64: action that realised the edge, ``-1`` = none.
- ``kind[N, K]`` int8: 0 = metric, 1 = trajectory, 2 = user (``add_edges``).
- ``fail[N, K]`` int64: failure count (soft pruning); ``dis[N, K]`` bool: soft-disabled.
- ``visited[M, N, K]`` bool: visited-edge masks.
- reverse links: a doubly linked list of the slots pointing *into* each vertex,
  ``in_head[N]`` (first slot id ``u*K+k`` or ``-1``), ``in_next[N*K]``, ``in_prev[N*K]``.
  They make vertex removal O(degree).

Slots ``[0, n_metric)`` hold metric edges, ``[n_metric, K)`` trajectory / user edges, so a trajectory edge is
never dropped to make room for a metric one.

Density of vertex ``i``: ``w_i = sum_{metric out-edges i->j} 1 / max(e_ij, eps)^p`` (soft-disabled edges
included, since they still describe where ``i`` sits), recomputed from the row whenever the row changes, so it
equals a from-scratch recomputation bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

INF = np.inf

# priority codes (kept in sync with search.PRIORITIES)
P_BFS, P_DIJKSTRA, P_GREEDY, P_ASTAR = 0, 1, 2, 3


# --------------------------------------------------------------------------------------------- edge bookkeeping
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
            s += 1.0 / e**p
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


@njit(cache=True, nogil=True)
def _l2(x, table, t):
    s = 0.0
    for j in range(x.shape[0]):
        d = np.float64(x[j]) - np.float64(table[t, j])
        s += d * d
    return np.sqrt(s)


@njit(cache=True, nogil=True, fastmath=True)
def _sq32(x, table, t):
    """Squared L2 in float32 (vectorised; used to rank candidates, weights use the exact ``_l2``)."""
    s = np.float32(0.0)
    for j in range(x.shape[0]):
        d = x[j] - table[t, j]
        s += d * d
    return s


@njit(cache=True, nogil=True)
def _argmax_density(live, density):
    best = -1
    bw = -1.0
    for u in range(live.shape[0]):
        if live[u] and density[u] > bw:
            bw = density[u]
            best = u
    return best


@njit(cache=True, nogil=True, inline="always")
def _offer(cand, cand_d, nc, cap, d, t):
    """Offer candidate ``t`` at distance ``d`` to the ascending top-``cap`` list ``cand_d[:nc]``; returns its new
    length (insertion sort: the list is short)."""
    if nc < cap:
        j = nc
        nc += 1
    elif d < cand_d[nc - 1]:
        j = nc - 1
    else:
        return nc
    while j > 0 and cand_d[j - 1] > d:
        cand_d[j] = cand_d[j - 1]
        cand[j] = cand[j - 1]
        j -= 1
    cand_d[j] = d
    cand[j] = t
    return nc


@njit(cache=True, nogil=True)
def insert_batch(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, density,
                 n_metric, p, eps, free_stack, free_top, in_stack, table, vert_action,
                 new_emb, new_action, forced, prev_ref, dmat, dbat, use_pre, exact_l2,
                 r_min, r_max, novelty_r, evict, link_traj, out, evicted, topi, topd, use_top):
    """Insert ``B`` vertices one after the other (exact sequential semantics).

    ``forced[b] >= 0`` writes row b at that slot (replacing its vertex); otherwise the slot is a free one, or,
    when the graph is full and ``evict``, the live vertex of highest density (evicted first). ``novelty_r > 0``
    skips rows closer than it to a live vertex. ``prev_ref[b]`` is the previous step of the same episode:
    ``>= 0`` an existing slot, ``<= -2`` batch row ``-2-prev_ref``, ``-1`` none. Distances come from ``dmat``
    [B, N] / ``dbat`` [B, B] when ``use_pre`` (for slots overwritten in this batch ``dbat`` is used), else are
    the exact L2 between ``new_emb`` and ``table`` (computed here). With ``use_top`` (no novelty test), the
    candidates come from ``topi``/``topd`` [B, k] (the snapshot's k nearest, ascending, inf-padded) plus the rows inserted earlier in the batch; a row falls back to the full scan when too many of
    its snapshot candidates were evicted meanwhile. With ``exact_l2`` the chosen edges'
    weights are recomputed exactly. ``out[b]``: final slot of row b, ``-1`` if skipped or evicted later in
    the batch. ``evicted[b]``: slot whose vertex row b evicted (``-1`` none). Returns the high-water slot."""
    N = nbr.shape[0]
    B = new_emb.shape[0]
    M = n_metric
    K = nbr.shape[1]
    slot_row = np.full(N, -1, np.int64)
    cand = np.empty(M + 1, np.int64)
    cand_d = np.empty(M + 1, np.float64)
    hiwater = -1
    for b in range(B):
        out[b] = -1
        evicted[b] = -1
        x = new_emb[b]
        # ---- scan: M+1 nearest live vertices within (r_min, r_max), and the nearest overall
        nc = 0
        dmin = INF
        fs = forced[b]
        full = True
        if use_top:
            valid = 0
            kk = topi.shape[1]
            exhausted = kk >= N
            for c in range(kk):
                d = topd[b, c]
                if not (d < INF):
                    exhausted = True
                    break
                if d >= r_max:  # ascending: nothing further is in range
                    exhausted = True
                    break
                t = topi[b, c]
                if not live[t] or slot_row[t] >= 0 or t == fs or d <= r_min:
                    continue
                valid += 1
                nc = _offer(cand, cand_d, nc, M + 1, d, t)
            if valid >= M + 1 or exhausted:
                full = False
                for r in range(b):
                    t = out[r]
                    if t < 0 or t == fs or slot_row[t] != r or not live[t]:
                        continue
                    d = dbat[b, r]
                    if d <= r_min or d >= r_max:
                        continue
                    nc = _offer(cand, cand_d, nc, M + 1, d, t)
            else:
                nc = 0
        sq = full and not use_pre  # the scan ranks squared float32 distances
        rlo = r_min * r_min if sq else r_min
        rhi = r_max * r_max if sq else r_max
        for t in range(N if full else 0):
            if not live[t] or t == fs:
                continue
            if use_pre:
                r = slot_row[t]
                d = dmat[b, t] if r < 0 else dbat[b, r]
            else:
                d = _sq32(x, table, t)
            if d < dmin:
                dmin = d
            if d <= rlo or d >= rhi:
                continue
            nc = _offer(cand, cand_d, nc, M + 1, d, t)
        if sq:
            dmin = np.sqrt(dmin)
            for c in range(nc):
                cand_d[c] = np.sqrt(cand_d[c])
        if novelty_r > 0.0 and dmin < novelty_r:
            continue
        # ---- choose the slot
        s = -1
        if fs >= 0:
            s = fs
            if live[s]:
                _remove_vertex(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, density,
                               M, p, eps, s)
                evicted[b] = s
                r = slot_row[s]
                if r >= 0:
                    out[r] = -1
        else:
            while free_top[0] > 0:
                c = free_stack[free_top[0] - 1]
                free_top[0] -= 1
                in_stack[c] = False
                if not live[c]:
                    s = c
                    break
            if s < 0:
                if not evict:
                    continue
                s = _argmax_density(live, density)
                if s < 0:
                    continue
                _remove_vertex(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, density,
                               M, p, eps, s)
                evicted[b] = s
                r = slot_row[s]
                if r >= 0:
                    out[r] = -1
        # ---- write the vertex
        live[s] = True
        slot_row[s] = b
        for j in range(x.shape[0]):
            table[s, j] = x[j]
        vert_action[s] = new_action[b]
        out[b] = s
        if s > hiwater:
            hiwater = s
        # ---- metric edges, both directions
        m = 0
        for c in range(nc):
            t = cand[c]
            if t == s or not live[t]:
                continue
            if m >= M:
                break
            d = cand_d[c]
            if exact_l2:
                d = _l2(x, table, t)
                if d <= r_min or d >= r_max:
                    continue
            _link(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, s, m, t, d, -1, 0)
            m += 1
            _add_edge(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, t, s, d, -1, 0, 0, M)
            density[t] = _row_density(nbr, wgt, M, t, p, eps)
        density[s] = _row_density(nbr, wgt, M, s, p, eps)
        # ---- trajectory edge prev -> s, carrying the previous step's action
        if link_traj and K > M:
            pr = prev_ref[b]
            pv = -1
            d = 0.0
            if pr >= 0:
                if live[pr] and slot_row[pr] < 0 and pr != s:
                    pv = pr
                    if use_pre and not exact_l2:
                        d = dmat[b, pr]
                    else:
                        d = _l2(x, table, pr)
            elif pr <= -2:
                bb = -2 - pr
                q = out[bb]
                if q >= 0 and q != s and live[q] and slot_row[q] == bb:
                    pv = q
                    if use_pre and not exact_l2:
                        d = dbat[b, bb]
                    else:
                        d = _l2(x, table, q)
            if pv >= 0:
                _add_edge(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, pv, s, d,
                          vert_action[pv], 1, M, K)
    return hiwater


@njit(cache=True, nogil=True)
def link_knn(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, density, n_metric, p, eps,
             verts, knn_idx, knn_d, table, exact_l2, r_min, r_max):
    """Rebuild: metric out-edges of ``verts[i]`` = the valid entries of ``knn_idx[i]`` (slot ids, -1 = none)."""
    for i in range(verts.shape[0]):
        u = verts[i]
        m = 0
        for c in range(knn_idx.shape[1]):
            t = knn_idx[i, c]
            if t < 0 or t == u or m >= n_metric:
                continue
            d = knn_d[i, c]
            if exact_l2:
                d = _l2(table[u], table, t)
                if d <= r_min or d >= r_max:
                    continue
            _link(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, u, m, t, d, -1, 0)
            m += 1
    recompute_all_densities(nbr, wgt, n_metric, live, density, p, eps)


@njit(cache=True, nogil=True)
def reweigh_trajectory(nbr, wgt, kind, table, lo, hi):
    for u in range(nbr.shape[0]):
        for k in range(lo, hi):
            if nbr[u, k] >= 0 and kind[u, k] == 1:
                wgt[u, k] = _l2(table[u], table, nbr[u, k])


# --------------------------------------------------------------------------------------------- indexed heap
# min-heap on (key, tie) with a position array, so that a node is in the heap at most once (decrease-key)
@njit(cache=True, nogil=True, inline="always")
def _less(hk, hc, i, j):
    return hk[i] < hk[j] or (hk[i] == hk[j] and hc[i] < hc[j])


@njit(cache=True, nogil=True, inline="always")
def _swap(hk, hc, hn, pos, i, j):
    hk[i], hk[j] = hk[j], hk[i]
    hc[i], hc[j] = hc[j], hc[i]
    hn[i], hn[j] = hn[j], hn[i]
    pos[hn[i]] = i
    pos[hn[j]] = j


@njit(cache=True, nogil=True)
def _sift_up(hk, hc, hn, pos, i):
    while i > 0:
        par = (i - 1) >> 1
        if _less(hk, hc, i, par):
            _swap(hk, hc, hn, pos, i, par)
            i = par
        else:
            break


@njit(cache=True, nogil=True)
def _sift_down(hk, hc, hn, pos, i, size):
    while True:
        lft = 2 * i + 1
        if lft >= size:
            break
        c = lft
        if lft + 1 < size and _less(hk, hc, lft + 1, lft):
            c = lft + 1
        if _less(hk, hc, c, i):
            _swap(hk, hc, hn, pos, i, c)
            i = c
        else:
            break


@njit(cache=True, nogil=True)
def _push(hk, hc, hn, pos, size, key, tie, v):
    """Insert v, or lower its key if already queued. Returns the new size."""
    i = pos[v]
    if i >= 0:
        hk[i] = key
        hc[i] = tie
        _sift_up(hk, hc, hn, pos, i)
        _sift_down(hk, hc, hn, pos, pos[v], size)
        return size
    hk[size] = key
    hc[size] = tie
    hn[size] = v
    pos[v] = size
    _sift_up(hk, hc, hn, pos, size)
    return size + 1


@njit(cache=True, nogil=True)
def _pop(hk, hc, hn, pos, size):
    """Remove the root (read hn[0] before calling). Returns the new size."""
    pos[hn[0]] = -1
    size -= 1
    if size > 0:
        hk[0] = hk[size]
        hc[0] = hc[size]
        hn[0] = hn[size]
        pos[hn[0]] = 0
        _sift_down(hk, hc, hn, pos, 0, size)
    return size


# --------------------------------------------------------------------------------------------- search
@njit(cache=True, nogil=True)
def _search_one(nbr, wgt, dis, visited, mask_id, live, s, g, prio, heur, hrow, hw, max_exp, path_row, res):
    """One priority search s -> g. res = [reachable, hops, expanded, generated, overflow]; returns length."""
    N = nbr.shape[0]
    K = nbr.shape[1]
    gc = np.full(N, INF)
    hops = np.full(N, -1, np.int64)
    par = np.full(N, -1, np.int64)
    state = np.zeros(N, np.int8)  # 0 unseen, 1 open, 2 closed
    pos = np.full(N, -1, np.int64)
    hk = np.empty(N, np.float64)
    hc = np.empty(N, np.float64)  # tie-break: FIFO order, or deeper first (-g) for A*
    hn = np.empty(N, np.int64)
    cnt = 0
    expanded = 0
    generated = 1
    gc[s] = 0.0
    hops[s] = 0
    state[s] = 1
    if prio == P_GREEDY:
        k0 = heur[hrow, s]
    elif prio == P_ASTAR:
        k0 = hw * heur[hrow, s]
    else:
        k0 = 0.0
    size = _push(hk, hc, hn, pos, 0, k0, 0.0, s)
    cnt += 1
    found = False
    while size > 0:
        u = hn[0]
        size = _pop(hk, hc, hn, pos, size)
        if u == g:
            found = True
            break
        if max_exp >= 0 and expanded >= max_exp:
            break
        state[u] = 2
        expanded += 1
        gu = gc[u]
        for k in range(K):
            v = nbr[u, k]
            if v < 0 or dis[u, k] or not live[v]:
                continue
            w = wgt[u, k]
            if not (w < INF):
                continue
            if mask_id >= 0 and visited[mask_id, u, k]:
                continue
            ng = gu + w
            if prio == P_BFS:
                nh = hops[u] + 1
                if state[v] == 2 or (hops[v] >= 0 and nh >= hops[v]):
                    continue
                newkey = float(nh)
            elif prio == P_GREEDY:
                if state[v] != 0:
                    continue
                newkey = heur[hrow, v]
            else:
                if not (ng < gc[v]):
                    continue
                if prio == P_DIJKSTRA:
                    if state[v] == 2:
                        continue
                    newkey = ng
                else:
                    newkey = ng + hw * heur[hrow, v]  # a closed node is re-opened (inconsistent heuristics)
            if state[v] == 0:
                generated += 1
            state[v] = 1
            gc[v] = ng
            hops[v] = hops[u] + 1
            par[v] = u
            tie = -ng if prio == P_ASTAR else float(cnt)
            size = _push(hk, hc, hn, pos, size, newkey, tie, v)
            cnt += 1
    res[2] = expanded
    res[3] = generated
    if not found:
        res[0] = 0
        res[1] = -1
        res[4] = 0
        return INF
    # path by parents; its length is the sum of its edges (lightest usable edge between consecutive nodes)
    L = 0
    u = g
    while u >= 0:
        L += 1
        u = par[u]
    chain = np.empty(L, np.int64)
    u = g
    i = L - 1
    while u >= 0:
        chain[i] = u
        i -= 1
        u = par[u]
    res[0] = 1
    res[1] = L - 1
    if L > path_row.shape[0]:
        res[4] = 1
    else:
        res[4] = 0
        for i in range(L):
            path_row[i] = chain[i]
    length = 0.0
    for i in range(L - 1):
        a = chain[i]
        b = chain[i + 1]
        best = INF
        for k in range(K):
            if nbr[a, k] == b and not dis[a, k] and not (mask_id >= 0 and visited[mask_id, a, k]):
                if wgt[a, k] < best:
                    best = wgt[a, k]
        length += best
    return length


@njit(cache=True, nogil=True)
def _search_query(q, nbr, wgt, dis, visited, mask_ids, live, starts, goals, prio, heur, hw, max_exp, paths, lengths,
                  res):
    """Query ``q`` of a batch: a [Q, N] heuristic has one row per query, a [1, N] one is shared."""
    hrow = np.int64(q) if heur.shape[0] == starts.shape[0] and starts.shape[0] > 1 else np.int64(0)
    lengths[q] = _search_one(nbr, wgt, dis, visited, mask_ids[q], live, starts[q], goals[q], prio, heur, hrow, hw,
                             max_exp, paths[q], res[q])


@njit(cache=True, nogil=True, parallel=True)
def search_batch(nbr, wgt, dis, visited, mask_ids, live, starts, goals, prio, heur, hw, max_exp, paths, lengths, res):
    for q in prange(starts.shape[0]):
        _search_query(q, nbr, wgt, dis, visited, mask_ids, live, starts, goals, prio, heur, hw, max_exp, paths,
                      lengths, res)


@njit(cache=True, nogil=True)
def search_serial(nbr, wgt, dis, visited, mask_ids, live, starts, goals, prio, heur, hw, max_exp, paths, lengths, res):
    for q in range(starts.shape[0]):
        _search_query(q, nbr, wgt, dis, visited, mask_ids, live, starts, goals, prio, heur, hw, max_exp, paths,
                      lengths, res)


@njit(cache=True, nogil=True)
def _sssp_one(nbr, wgt, dis, live, s, dist, hops, par):
    """Dijkstra from s, ties broken by fewer hops; dist/hops/par are rows of length N, filled here."""
    N = nbr.shape[0]
    K = nbr.shape[1]
    for i in range(N):
        dist[i] = INF
        hops[i] = -1
        par[i] = -1
    done = np.zeros(N, np.bool_)
    pos = np.full(N, -1, np.int64)
    hk = np.empty(N, np.float64)
    hc = np.empty(N, np.float64)
    hn = np.empty(N, np.int64)
    dist[s] = 0.0
    hops[s] = 0
    size = _push(hk, hc, hn, pos, 0, 0.0, 0.0, s)
    while size > 0:
        u = hn[0]
        size = _pop(hk, hc, hn, pos, size)
        done[u] = True
        du = dist[u]
        hu = hops[u] + 1
        for k in range(K):
            v = nbr[u, k]
            if v < 0 or dis[u, k] or done[v] or not live[v]:
                continue
            w = wgt[u, k]
            if not (w < INF):
                continue
            ng = du + w
            if ng < dist[v] or (ng == dist[v] and hu < hops[v]):
                dist[v] = ng
                hops[v] = hu
                par[v] = u
                size = _push(hk, hc, hn, pos, size, ng, float(hu), v)


@njit(cache=True, nogil=True, parallel=True)
def sssp_batch(nbr, wgt, dis, live, sources, dist, hops, par):
    for i in prange(sources.shape[0]):
        _sssp_one(nbr, wgt, dis, live, sources[i], dist[i], hops[i], par[i])


@njit(cache=True, nogil=True)
def paths_from_parents(par, rows, goals, lmax, out):
    """out[i, :] = path from the source of par[rows[i]] to goals[i] (padded with -1)."""
    for i in range(goals.shape[0]):
        pr = par[rows[i]]
        L = 0
        u = goals[i]
        while u >= 0:
            L += 1
            u = pr[u]
        u = goals[i]
        j = L - 1
        while u >= 0:
            if j < lmax:
                out[i, j] = u
            j -= 1
            u = pr[u]
