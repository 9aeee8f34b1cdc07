"""Search kernels: batched best-first search (one priority per code ``P_*``), single-source Dijkstra, paths
from parent tables."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .heap import _lcompact, _lpop, _lpush, _pop, _push

INF = np.inf

# priority codes of the search kernel (``uvpn_rl.graph.priorities.Priority.code`` maps names onto them)
P_BFS, P_DIJKSTRA, P_GREEDY, P_ASTAR = 0, 1, 2, 3
# goal tests: stop when the goal is popped from the frontier, or as soon as it is generated (paper Fig. 5, step 4)
G_POP, G_GENERATE = 0, 1


@njit(cache=True, nogil=True)
def _search_one(nbr, wgt, dis, visited, mask_id, live, s, g, prio, heur, hrow, hw, max_exp, goal_test, rec, rec_row,
                path_row, res):
    """One priority search s -> g on freshly allocated per-vertex arrays (see :func:`_search_ws`)."""
    N = nbr.shape[0]
    gc = np.full(N, INF)
    hops = np.full(N, -1, np.int64)
    par = np.full(N, -1, np.int64)
    state = np.zeros(N, np.int8)
    pos = np.full(N, -1, np.int64)
    H = 4 * N + 16  # see new_workspace
    hk = np.empty(H, np.float64)
    hc = np.empty(H, np.float64)
    hn = np.empty(H, np.int64)
    hs = np.empty(H, np.int64)
    touched = np.empty(N, np.int64)
    return _search_ws(nbr, wgt, dis, visited, mask_id, live, s, g, prio, heur, hrow, hw, max_exp, goal_test, rec,
                      rec_row, path_row, res, gc, hops, par, state, pos, hk, hc, hn, hs, touched)


@njit(cache=True, nogil=True)
def _search_ws(nbr, wgt, dis, visited, mask_id, live, s, g, prio, heur, hrow, hw, max_exp, goal_test, rec, rec_row,
               path_row, res, gc, hops, par, state, pos, hk, hc, hn, hs, touched):
    """One priority search s -> g. res = [reachable, hops, expanded, generated, overflow]; returns length.
    With ``rec_row >= 0``, ``rec[rec_row, v]`` is set to 1 for generated and 2 for expanded vertices.

    ``gc`` (inf), ``hops`` / ``par`` / ``pos`` (-1) and ``state`` (0: unseen; 1 open, 2 closed) are ``[N]``
    workspaces that hold those clean values on entry and are left so on return: only the vertices the search
    generated (listed in ``touched``) are reset, so a query costs what it explores, not ``O(N)``. ``hk`` / ``hc`` /
    ``hn`` / ``hs`` are the lazy heap's arrays (any length > N; no initial values): ``pos[v]`` is the sequence number
    of ``v``'s live entry (-1: none), the other entries of ``v`` are stale and skipped, and a full heap is compacted.
    The order of expansions is the one of an indexed heap with decrease-key."""
    K = nbr.shape[1]
    nt = 0
    touched[nt] = s
    nt += 1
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
    pos[s] = cnt
    size = _lpush(hk, hc, hn, hs, 0, k0, 0.0, s, cnt)
    cnt += 1
    H = hk.shape[0]
    found = s == g and goal_test == G_GENERATE
    while size > 0 and not found:
        u = hn[0]
        stale = hs[0] != pos[u]
        size = _lpop(hk, hc, hn, hs, size)
        if stale:
            continue
        pos[u] = -1
        if u == g:
            found = True
            break
        if max_exp >= 0 and expanded >= max_exp:
            break
        state[u] = 2
        expanded += 1
        if rec_row >= 0:
            rec[rec_row, u] = 2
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
                touched[nt] = v
                nt += 1
                if rec_row >= 0:
                    rec[rec_row, v] = 1
            state[v] = 1
            gc[v] = ng
            hops[v] = hops[u] + 1
            par[v] = u
            tie = -ng if prio == P_ASTAR else float(cnt)
            if size == H:
                size = _lcompact(hk, hc, hn, hs, size, pos)
            pos[v] = cnt
            size = _lpush(hk, hc, hn, hs, size, newkey, tie, v, cnt)
            cnt += 1
            if goal_test == G_GENERATE and v == g:
                found = True
                break
    if rec_row >= 0:
        rec[rec_row, s] = max(rec[rec_row, s], 1)
    res[2] = expanded
    res[3] = generated
    if not found:
        res[0] = 0
        res[1] = -1
        res[4] = 0
        _reset(touched, nt, gc, hops, par, state, pos)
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
    _reset(touched, nt, gc, hops, par, state, pos)
    return length


@njit(cache=True, nogil=True)
def _reset(touched, nt, gc, hops, par, state, pos):
    for i in range(nt):
        v = touched[i]
        gc[v] = INF
        hops[v] = -1
        par[v] = -1
        state[v] = 0
        pos[v] = -1


@njit(cache=True, nogil=True)
def _search_query(q, nbr, wgt, dis, visited, mask_ids, live, starts, goals, prio, heur, hw, max_exp, goal_test, rec,
                  paths, lengths, res):
    """Query ``q`` of a batch: a [Q, N] heuristic has one row per query, a [1, N] one is shared; ``rec`` is
    [Q, N] (record what query q expands and generates) or [0, 0] (record nothing)."""
    hrow = np.int64(q) if heur.shape[0] == starts.shape[0] and starts.shape[0] > 1 else np.int64(0)
    rec_row = np.int64(q) if rec.shape[0] == starts.shape[0] else np.int64(-1)
    lengths[q] = _search_one(nbr, wgt, dis, visited, mask_ids[q], live, starts[q], goals[q], prio, heur, hrow, hw,
                             max_exp, goal_test, rec, rec_row, paths[q], res[q])


@njit(cache=True, nogil=True, parallel=True)
def search_batch(nbr, wgt, dis, visited, mask_ids, live, starts, goals, prio, heur, hw, max_exp, goal_test, rec, paths,
                 lengths, res):
    for q in prange(starts.shape[0]):
        _search_query(q, nbr, wgt, dis, visited, mask_ids, live, starts, goals, prio, heur, hw, max_exp, goal_test,
                      rec, paths, lengths, res)


@njit(cache=True, nogil=True)
def search_serial(nbr, wgt, dis, visited, mask_ids, live, starts, goals, prio, heur, hw, max_exp, goal_test, rec, paths,
                  lengths, res, gc, hops, par, state, pos, hk, hc, hn, hs, touched):
    """The queries one after the other on one thread, in the clean workspaces of :func:`_search_ws` (``[N]`` each;
    :func:`new_workspace` makes them), reused from query to query."""
    for q in range(starts.shape[0]):
        hrow = np.int64(q) if heur.shape[0] == starts.shape[0] and starts.shape[0] > 1 else np.int64(0)
        rec_row = np.int64(q) if rec.shape[0] == starts.shape[0] else np.int64(-1)
        lengths[q] = _search_ws(nbr, wgt, dis, visited, mask_ids[q], live, starts[q], goals[q], prio, heur, hrow, hw,
                                max_exp, goal_test, rec, rec_row, paths[q], res[q], gc, hops, par, state, pos, hk, hc,
                                hn, hs, touched)


def new_workspace(n: int, k: int) -> tuple:
    """Clean workspaces of :func:`search_serial` for a graph of ``n`` slots of ``k`` edges each: ``(gc, hops, par,
    state, pos, hk, hc, hn, hs, touched)``; every search leaves them clean again."""
    h = min(n * k + 1, 4 * n + 16)  # at most n entries are live: a full heap compacts to <= n, amortised O(1)
    return (np.full(n, INF), np.full(n, -1, np.int64), np.full(n, -1, np.int64), np.zeros(n, np.int8),
            np.full(n, -1, np.int64), np.empty(h, np.float64), np.empty(h, np.float64), np.empty(h, np.int64),
            np.empty(h, np.int64), np.empty(n, np.int64))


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
