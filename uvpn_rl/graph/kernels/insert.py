"""Insertion kernels: candidate scans (``_l2`` / ``_sq32`` / ``_offer``), the densest live vertex (per-block maxima,
``_argmax_blocks``), sequential batch insertion, kNN linking of a rebuild and trajectory-edge reweighing."""

from __future__ import annotations

import numpy as np
from numba import njit

from .edges import _add_edge, _link, _remove_vertex, _row_density, recompute_all_densities

INF = np.inf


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


BLOCK = 1024  # slots per block of the densest-vertex search (insert_batch keeps a maximum per block)


@njit(cache=True, nogil=True)
def _block_max(live, density, bmax, bidx, blk):
    """The densest live vertex of block ``blk`` (the first slot among equals) into ``bmax`` / ``bidx`` (-1: none)."""
    best = -1
    bw = -1.0
    for u in range(blk * BLOCK, min((blk + 1) * BLOCK, live.shape[0])):
        if live[u] and density[u] > bw:
            bw = density[u]
            best = u
    bmax[blk] = bw
    bidx[blk] = best


@njit(cache=True, nogil=True)
def _argmax_blocks(live, density, bmax, bidx, dirty):
    """The densest live vertex (the first slot of the highest density; -1: none) from the block maxima, recomputing
    the dirty blocks: ``O(N / BLOCK + BLOCK x dirty blocks)`` instead of a scan of every slot."""
    best = -1
    bw = -1.0
    for b in range(bmax.shape[0]):
        if dirty[b]:
            _block_max(live, density, bmax, bidx, b)
            dirty[b] = False
        if bmax[b] > bw:
            bw = bmax[b]
            best = bidx[b]
    return best


@njit(cache=True, nogil=True)
def _dirty_around(in_head, in_next, K, dirty, u):
    """Mark the blocks whose maximum removing vertex ``u`` may lower: ``u``'s and its in-neighbours'."""
    dirty[u // BLOCK] = True
    e = in_head[u]
    while e >= 0:
        dirty[(e // K) // BLOCK] = True
        e = in_next[e]


@njit(cache=True, nogil=True)
def _raise_block(live, density, bmax, bidx, dirty, u):
    """Vertex ``u``'s density changed (or it became live): keep its block's maximum exact (a rise is applied, a fall
    of the block's densest vertex marks the block dirty)."""
    b = u // BLOCK
    if dirty[b]:
        return
    w = density[u] if live[u] else -1.0
    if w > bmax[b] or (w == bmax[b] and u < bidx[b]):
        bmax[b] = w
        bidx[b] = u
    elif bidx[b] == u:
        dirty[b] = True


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
                 r_min, r_max, novelty_r, evict, link_traj, traj_w, out, evicted, topi, topd, use_top, dup_ref):
    """Insert ``B`` vertices one after the other (exact sequential semantics).

    ``link_traj``: 0 no trajectory edges, 1 prev -> row, 2 also the reverse row -> prev (a proposal, without
    action); ``traj_w >= 0`` is their weight (the graph's ``trajectory_weight``), else the metric distance.
    ``forced[b] >= 0`` writes row b at that slot (replacing its vertex); otherwise the slot is a free one, or,
    when the graph is full and ``evict``, the live vertex of highest density (evicted first). ``novelty_r > 0``
    skips rows closer than it to a live vertex. ``prev_ref[b]`` is the previous step of the same episode:
    ``>= 0`` an existing slot, ``<= -2`` batch row ``-2-prev_ref``, ``-1`` none. Distances come from ``dmat``
    [B, N] / ``dbat`` [B, B] when ``use_pre`` (for slots overwritten in this batch ``dbat`` is used), else are
    the exact L2 between ``new_emb`` and ``table`` (computed here). With ``use_top`` (no novelty test beyond
    ``eps``), the candidates come from ``topi``/``topd`` [B, k] (the snapshot's k nearest, ascending, inf-padded)
    plus the rows inserted earlier in the batch; a row falls back to the full scan when too many of
    its snapshot candidates were evicted meanwhile. With ``exact_l2`` the chosen edges'
    weights are recomputed exactly. ``out[b]``: final slot of row b, ``-1`` if skipped or evicted later in
    the batch. ``evicted[b]``: slot whose vertex row b evicted (``-1`` none). ``dup_ref[b]``: row b is an exact
    duplicate of live slot ``dup_ref[b] >= 0`` or of batch row ``-2-dup_ref[b]`` (``-1``: none); such a row is not
    stored while its twin is live (it links through the twin, as a novelty-skipped row). Returns the high-water
    slot."""
    N = nbr.shape[0]
    B = new_emb.shape[0]
    M = n_metric
    K = nbr.shape[1]
    slot_row = np.full(N, -1, np.int64)
    cand = np.empty(M + 1, np.int64)
    cand_d = np.empty(M + 1, np.float64)
    alias = np.full(B, -1, np.int64)  # the live vertex a novelty-skipped row is a duplicate of
    hiwater = -1
    nblk = (N + BLOCK - 1) // BLOCK  # per-block densest live vertex, for eviction (all dirty: computed when needed)
    bmax = np.empty(nblk, np.float64)
    bidx = np.empty(nblk, np.int64)
    dirty = np.ones(nblk, np.bool_)
    for b in range(B):
        out[b] = -1
        evicted[b] = -1
        x = new_emb[b]
        # ---- scan: M+1 nearest live vertices within (r_min, r_max), and the nearest overall
        nc = 0
        dmin = INF
        tmin = -1
        fs = forced[b]
        dr = dup_ref[b]
        if dr != -1 and fs < 0:
            t = -1
            if dr >= 0:
                if live[dr] and slot_row[dr] < 0:  # still the vertex it duplicates (not replaced in this batch)
                    t = dr
            else:
                bb = -2 - dr
                q = out[bb]
                if q >= 0 and live[q] and slot_row[q] == bb:
                    t = q
                elif q < 0 and alias[bb] >= 0 and live[alias[bb]]:
                    t = alias[bb]
            if t >= 0:
                _alias_row(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, table,
                           vert_action, new_action, prev_ref, dmat, dbat, use_pre, exact_l2, out, slot_row, alias, x,
                           b, t, M, K, link_traj, traj_w)
                continue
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
                t = topi[b, c]
                if novelty_r > 0.0 and live[t] and slot_row[t] < 0 and t != fs:  # the nearest, exactly (duplicates)
                    de = _l2(x, table, t) if exact_l2 else d
                    if de < dmin:
                        dmin = de
                        tmin = t
                if d >= r_max:  # ascending: nothing further is in range
                    exhausted = True
                    break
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
                    if novelty_r > 0.0:
                        de = _l2(x, table, t) if exact_l2 else d
                        if de < dmin:
                            dmin = de
                            tmin = t
                    if d <= r_min or d >= r_max:
                        continue
                    nc = _offer(cand, cand_d, nc, M + 1, d, t)
            else:
                nc = 0
                dmin = INF  # the full scan below finds the nearest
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
                tmin = t
            if d <= rlo or d >= rhi:
                continue
            nc = _offer(cand, cand_d, nc, M + 1, d, t)
        if sq:
            dmin = np.sqrt(dmin)
            for c in range(nc):
                cand_d[c] = np.sqrt(cand_d[c])
        if novelty_r > 0.0 and dmin < novelty_r:
            # a duplicate: not stored, but the experience still links through the vertex it duplicates
            _alias_row(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, table, vert_action,
                       new_action, prev_ref, dmat, dbat, use_pre, exact_l2, out, slot_row, alias, x, b, tmin, M, K,
                       link_traj, traj_w)
            continue
        # ---- choose the slot
        s = -1
        if fs >= 0:
            s = fs
            if live[s]:
                _dirty_around(in_head, in_next, K, dirty, s)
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
                s = _argmax_blocks(live, density, bmax, bidx, dirty)
                if s < 0:
                    continue
                _dirty_around(in_head, in_next, K, dirty, s)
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
            _raise_block(live, density, bmax, bidx, dirty, t)
        density[s] = _row_density(nbr, wgt, M, s, p, eps)
        _raise_block(live, density, bmax, bidx, dirty, s)
        # ---- trajectory edge prev -> s, carrying the previous step's action
        if link_traj and K > M:
            _link_trajectory(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, table,
                             vert_action, new_action, prev_ref, dmat, dbat, use_pre, exact_l2, out, slot_row, alias,
                             x, b, s, M, K, link_traj, traj_w)
    return hiwater


@njit(cache=True, nogil=True)
def _alias_row(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, table, vert_action,
               new_action, prev_ref, dmat, dbat, use_pre, exact_l2, out, slot_row, alias, x, b, t, M, K, link_traj,
               traj_w):
    """Batch row ``b`` is not stored: it duplicates live vertex ``t``, through which its experience still links, so
    that trajectories keep their edges (prev -> t here, t -> next at the next row)."""
    alias[b] = t
    if link_traj and K > M:
        _link_trajectory(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, table, vert_action,
                         new_action, prev_ref, dmat, dbat, use_pre, exact_l2, out, slot_row, alias, x, b, t, M, K,
                         link_traj, traj_w)


@njit(cache=True, nogil=True)
def _link_trajectory(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, table, vert_action,
                     new_action, prev_ref, dmat, dbat, use_pre, exact_l2, out, slot_row, alias, x, b, s, M, K, mode,
                     traj_w):
    """The trajectory edge prev -> s of batch row ``b`` (``s``: its slot, or the vertex it duplicates), carrying
    the previous step's action; a previous row that was a duplicate links through its ``alias``. ``mode`` 2 also
    proposes the reverse s -> prev (no action; an existing s -> prev keeps its own)."""
    pr = prev_ref[b]
    pv = -1
    d = 0.0
    a = -1
    if pr >= 0:
        if live[pr] and slot_row[pr] < 0 and pr != s:
            pv = pr
            a = vert_action[pr]
            if use_pre and not exact_l2:
                d = dmat[b, pr]
            else:
                d = _l2(x, table, pr)
    elif pr <= -2:
        bb = -2 - pr
        q = out[bb]
        if q >= 0 and q != s and live[q] and slot_row[q] == bb:
            pv = q
            a = vert_action[q]
            if use_pre and not exact_l2:
                d = dbat[b, bb]
            else:
                d = _l2(x, table, q)
        elif q < 0 and alias[bb] >= 0 and alias[bb] != s and live[alias[bb]]:
            pv = alias[bb]
            a = new_action[bb]  # the action taken at that step, not the one stored with the vertex
            d = _l2(x, table, pv)
    if pv >= 0:
        if traj_w >= 0:
            d = traj_w
        _add_edge(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, pv, s, d, a, 1, M, K)
        if mode == 2:
            _add_edge(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, s, pv, d, -1, 1, M, K)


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
