"""Structural invariants of an :class:`~uvpn_rl.graph.EpisodicMemoryGraph` (for tests and the stress script).

:func:`check_invariants` reads the graph's bookkeeping through its package-internal views
(:meth:`~uvpn_rl.graph.EpisodicMemoryGraph.edge_arrays`, ``vertex_data``, ``records``, ``trajectory_index``)
without changing anything and returns one message per violated invariant (an empty
list when all hold). What it checks, for a graph of ``N`` slots, ``M = max_degree`` metric slots and
``Kt = M + trajectory_degree`` edge slots per vertex (see :mod:`uvpn_rl.graph.kernels` for the layout):

- shapes and dtypes of the arrays;
- edges: every present edge (``nbr >= 0``) goes from a live vertex to a live vertex, never to itself; a dead
  slot has an empty row;
- edge slots: present edges of the metric slots ``[0, M)`` have kind metric, those of the reserved slots
  ``[M, Kt)`` kind trajectory or user; a row holds no destination twice within one slot range;
- weights: finite and ``>= 0`` on present edges, metric weights in ``(r_min, r_max)``; an empty slot is fully
  reset (weight ``inf``, action / kind / failures ``-1`` / 0 / 0, enabled, not visited);
- soft pruning: failure counts are ``>= 0`` and a present edge is disabled exactly when its failure count
  reached ``fail_threshold``;
- reverse links: walking ``in_head`` / ``in_next`` of each vertex visits exactly the slots pointing into it,
  once each, with ``in_prev`` the previous slot of the walk; empty slots are unlinked;
- densities equal :meth:`~uvpn_rl.graph.EpisodicMemoryGraph.density_from_scratch` (same terms in the same
  order; to ``density_rtol``, since the kernel's ``e ** p`` is libm's ``pow`` and numpy's may round the last
  bit differently), 0 on dead slots;
- vertices: ``num_vertices`` equals the live count, ``len(graph)`` (TorchRL's high-water mark) exceeds every
  live slot; persistent ids (``vid``, :meth:`vertex_ids`) are unique and in ``[0, next_vid)`` on live slots,
  ``-1`` on dead ones; ``episode`` / ``step`` are ``-1`` on dead slots and, with ``vert_action``, equal the
  stored vertex data on live ones;
- trajectory edges join consecutive steps of one episode and carry the earlier vertex's action;
- the ``(episode, step)`` index points only to live vertices with that episode and step, and (when those keys
  are unique among live vertices) lists every live vertex that has an episode;
- free slots: ``free_top`` in ``[0, N]``, the stack ``free_stack[:free_top]`` holds distinct slots, ``in_stack``
  marks exactly them, and every dead slot is on it (so it can be reused);
- edge records: ids in ``[0, next_vid)``, counts ``>= 0``; a *blocked* pair (failures ``>= fail_threshold``,
  both vertices live) has no usable (present and enabled) metric edge; with ``after_rebuild`` in hard mode
  (``fail_threshold == 1``, ``persistent_pruning``) it has no metric edge at all.

Options for callers that know more about the graph's history: ``weights_match_embeddings`` (metric and
trajectory weights equal the L2 distance of the stored embeddings, trajectory weights the graph's
``trajectory_weight`` where that is set: true for the ``"l2"`` metric unless ``update_embeddings`` ran without a
rebuild since) and ``blocked_any_kind`` (a blocked pair has no usable edge
of any kind: true unless ``add_edges`` added one after the failure).
"""

from __future__ import annotations

import itertools

import numpy as np
from numba import njit

__all__ = ["blocked_pairs_readonly", "check_invariants"]

# ------------------------------------------------------------------------------------------- compiled scan
# check codes of the scan: message template (fields: u, k, v = the first violation's integers, x its float)
_MESSAGES = {
    1: "edge slot(s) holding an invalid destination (not -1 and outside [0, N)), first (u, k)=({u}, {k}): {v}",
    2: "edge(s) out of a dead slot, first (u, k)=({u}, {k}) -> {v}",
    3: "edge(s) into a dead slot, first (u, k)=({u}, {k}) -> {v}",
    4: "self loop(s), first (u, k)=({u}, {k})",
    5: "edge(s) of a kind other than metric in the metric slots, first (u, k)=({u}, {k}) kind {v}",
    6: "edge(s) of a kind other than trajectory/user in the reserved slots, first (u, k)=({u}, {k}) kind {v}",
    7: "duplicate destination(s) within the metric slots of a vertex, first vertex {u} slot {k} (-> {v})",
    8: "duplicate destination(s) within the reserved slots of a vertex, first vertex {u} slot {k} (-> {v})",
    9: "present edge(s) with a non-finite or negative weight, first (u, k)=({u}, {k}): {x!r}",
    10: "metric edge(s) with a weight outside (r_min, r_max), first (u, k)=({u}, {k}): {x!r}",
    11: "empty edge slot(s) not reset (weight inf, action -1, kind 0, failures 0, enabled), first (u, k)=({u}, {k})"
        " (field {v}: 0 weight, 1 action, 2 kind, 3 failures, 4 disabled)",
    12: "visited flag(s) on empty edge slots, first (mask, u, k)=({v}, {u}, {k})",
    13: "edge(s) with a negative failure count, first (u, k)=({u}, {k}): {v}",
    14: "edge(s) whose disabled flag disagrees with failures >= fail_threshold, first (u, k)=({u}, {k}): "
        "failures {v}",
    15: "dead vertex slot(s) with a non-empty in-list, first {u}",
    16: "in_head entr(ies) out of range, first vertex {u}: {v}",
    21: "in-list walk(s) reaching a slot id out of range, first vertex {u}: slot id {v}",
    22: "in-list walk(s) visiting a slot twice (a cycle, or a slot on two lists), first vertex {u}: slot id {v}",
    23: "in-list entr(ies) whose edge does not point to the list's vertex, first vertex {u}: slot id {v}",
    24: "in_prev entr(ies) not the previous slot of the in-list walk, first vertex {u}: slot id {v}",
    25: "edge(s) on no in-list, first (u, k)=({u}, {k}) -> {v}",
    26: "empty edge slot(s) with reverse links (in_next / in_prev != -1), first (u, k)=({u}, {k})",
    31: "free_top outside [0, N]: {v}",
    32: "free stack entr(ies) out of range, first position {k}: {v}",
    33: "free stack holding a slot twice, first slot {v}",
    34: "in_stack flag(s) disagreeing with the free stack, first slot {u}",
    35: "dead slot(s) not on the free stack (never reusable), first slot {u}",
    41: "dead slot(s) with a persistent id != -1, first slot {u}: {v}",
    42: "dead slot(s) with episode != -1, first slot {u}: {v}",
    43: "dead slot(s) with step != -1, first slot {u}: {v}",
    44: "live vertex(es) with a persistent id outside [0, next_vid), first slot {u}: {v}",
    45: "persistent id(s) held by several live vertices, first {v}",
    51: "trajectory edge(s) not joining consecutive steps of one episode, first (u, k)=({u}, {k}) -> {v}",
    52: "trajectory edge(s) whose action differs from the source vertex's action, first (u, k)=({u}, {k}): "
        "action {v}",
    61: "edge weight(s) differing from the L2 distance of the stored embeddings, first (u, k)=({u}, {k}) -> {v}: "
        "weight - distance = {x!r}",
}
_NCODES = 64


@njit(cache=True, nogil=True, inline="always")
def _hit(out, outx, code, u, k, v, x):
    if out[code, 0] == 0:
        out[code, 1] = u
        out[code, 2] = k
        out[code, 3] = v
        outx[code] = x
    out[code, 0] += 1


@njit(cache=True, nogil=True)
def _scan(nbr, wgt, act, kind, fail, dis, visited, in_head, in_next, in_prev, live, free_stack, free_top, in_stack,
          vert_action, episode, step, vid, next_vid, n_metric, r_min, r_max, fail_threshold, emb, check_w, w_rtol,
          traj_w, out, outx):
    """Every per-slot invariant in one pass; ``out[code] = [count, u, k, v]`` of the first violation."""
    N = nbr.shape[0]
    K = nbr.shape[1]
    E = N * K
    M = n_metric
    for u in range(N):
        for k in range(K):
            v = nbr[u, k]
            if v < -1 or v >= N:
                _hit(out, outx, 1, u, k, v, 0.0)
                continue
            if v < 0:  # empty slot: fully reset
                f = -1
                if wgt[u, k] != np.inf:
                    f = 0
                elif act[u, k] != -1:
                    f = 1
                elif kind[u, k] != 0:
                    f = 2
                elif fail[u, k] != 0:
                    f = 3
                elif dis[u, k]:
                    f = 4
                if f >= 0:
                    _hit(out, outx, 11, u, k, f, 0.0)
                for m in range(visited.shape[0]):
                    if visited[m, u, k]:
                        _hit(out, outx, 12, u, k, m, 0.0)
                        break
                if in_next[u * K + k] != -1 or in_prev[u * K + k] != -1:
                    _hit(out, outx, 26, u, k, v, 0.0)
                continue
            if not live[u]:
                _hit(out, outx, 2, u, k, v, 0.0)
            if not live[v]:
                _hit(out, outx, 3, u, k, v, 0.0)
            if v == u:
                _hit(out, outx, 4, u, k, v, 0.0)
            kd = kind[u, k]
            if k < M:
                if kd != 0:
                    _hit(out, outx, 5, u, k, kd, 0.0)
            elif kd != 1 and kd != 2:
                _hit(out, outx, 6, u, k, kd, 0.0)
            lo = 0 if k < M else M
            for q in range(lo, k):
                if nbr[u, q] == v:
                    _hit(out, outx, 7 if k < M else 8, u, k, v, 0.0)
                    break
            w = wgt[u, k]
            if not (w >= 0.0 and w < np.inf):
                _hit(out, outx, 9, u, k, v, w)
            if k < M and not (w > r_min and w < r_max):
                _hit(out, outx, 10, u, k, v, w)
            if fail[u, k] < 0:
                _hit(out, outx, 13, u, k, fail[u, k], 0.0)
            if dis[u, k] != (fail[u, k] >= fail_threshold):
                _hit(out, outx, 14, u, k, fail[u, k], 0.0)
            if kd == 1:
                if episode[u] < 0 or episode[u] != episode[v] or step[v] != step[u] + 1:
                    _hit(out, outx, 51, u, k, v, 0.0)
                if act[u, k] != vert_action[u]:
                    _hit(out, outx, 52, u, k, act[u, k], 0.0)
            if check_w and kd <= 1:
                if kd == 1 and traj_w >= 0:  # trajectory edges at the graph's constant trajectory_weight
                    d = traj_w
                else:
                    s = 0.0
                    for j in range(emb.shape[1]):
                        d = np.float64(emb[u, j]) - np.float64(emb[v, j])
                        s += d * d
                    d = np.sqrt(s)
                if not (abs(w - d) <= w_rtol * max(d, 1e-12)):
                    _hit(out, outx, 61, u, k, v, w - d)
    # reverse links
    seen = np.zeros(E, np.bool_)
    for v in range(N):
        e = in_head[v]
        if e < -1 or e >= E:
            _hit(out, outx, 16, v, 0, e, 0.0)
            continue
        if e >= 0 and not live[v]:
            _hit(out, outx, 15, v, 0, e, 0.0)
        prev = -1
        while e >= 0:
            if e >= E:
                _hit(out, outx, 21, v, 0, e, 0.0)
                break
            if seen[e]:
                _hit(out, outx, 22, v, 0, e, 0.0)
                break
            seen[e] = True
            if nbr[e // K, e % K] != v:
                _hit(out, outx, 23, v, 0, e, 0.0)
            elif in_prev[e] != prev:
                _hit(out, outx, 24, v, 0, e, 0.0)
            prev = e
            e = in_next[e]
    for u in range(N):
        for k in range(K):
            v = nbr[u, k]
            if v >= 0 and v < N and not seen[u * K + k]:
                _hit(out, outx, 25, u, k, v, 0.0)
    # free-slot bookkeeping
    top = free_top[0]
    if top < 0 or top > N:
        _hit(out, outx, 31, 0, 0, top, 0.0)
    else:
        member = np.zeros(N, np.bool_)
        for q in range(top):
            c = free_stack[q]
            if c < 0 or c >= N:
                _hit(out, outx, 32, 0, q, c, 0.0)
                continue
            if member[c]:
                _hit(out, outx, 33, 0, q, c, 0.0)
            member[c] = True
        for u in range(N):
            if member[u] != in_stack[u]:
                _hit(out, outx, 34, u, 0, 0, 0.0)
            if not live[u] and not member[u]:
                _hit(out, outx, 35, u, 0, 0, 0.0)
    # persistent ids unique among live vertices; duplicate (episode, step) keys among live vertices (not a
    # violation: the caller then skips the completeness check of the index)
    nl = 0
    for u in range(N):
        if live[u]:
            nl += 1
    ids = np.empty(nl, np.int64)
    keys = np.empty(nl, np.int64)
    nk = 0
    q = 0
    for u in range(N):
        if live[u]:
            ids[q] = vid[u]
            q += 1
            if episode[u] >= 0:
                keys[nk] = episode[u] * 4294967296 + step[u]
                nk += 1
    ids = np.sort(ids)
    for q in range(1, nl):
        if ids[q] == ids[q - 1]:
            _hit(out, outx, 45, 0, 0, ids[q], 0.0)
    keys = np.sort(keys[:nk])
    for q in range(1, nk):
        if keys[q] == keys[q - 1]:
            out[63, 0] += 1
    # per-vertex bookkeeping of dead / live slots
    for u in range(N):
        if live[u]:
            if vid[u] < 0 or vid[u] >= next_vid:
                _hit(out, outx, 44, u, 0, vid[u], 0.0)
        else:
            if vid[u] != -1:
                _hit(out, outx, 41, u, 0, vid[u], 0.0)
            if episode[u] != -1:
                _hit(out, outx, 42, u, 0, episode[u], 0.0)
            if step[u] != -1:
                _hit(out, outx, 43, u, 0, step[u], 0.0)


def _first(mask):
    """Index of the first True of ``mask`` (a tuple) and the count, for messages."""
    idx = np.argwhere(mask)
    return (tuple(int(x) for x in idx[0]) if idx.size else None), int(idx.shape[0])


def blocked_pairs_readonly(graph) -> tuple[np.ndarray, np.ndarray]:
    """``(src, dst)`` slots of the blocked pairs whose vertices are both live (as
    :meth:`~uvpn_rl.graph.EpisodicMemoryGraph.blocked_pairs`, without forgetting the records of dead ones)."""
    rec = graph.records.blocked(graph.fail_threshold)
    if not rec:
        e = np.zeros(0, np.int64)
        return e, e.copy()
    ids = np.fromiter(itertools.chain.from_iterable((u, v) for u, v, _ in rec), np.int64, 2 * len(rec))
    a = graph.edge_arrays()
    live = np.flatnonzero(a["live"])  # persistent id -> slot, as slots_of (read-only, without torch)
    if live.size == 0:
        e = np.zeros(0, np.int64)
        return e, e.copy()
    vids = a["vid"][live]
    order = np.argsort(vids)
    sv = vids[order]
    pos = np.clip(np.searchsorted(sv, ids), 0, sv.size - 1)
    sl = np.where(sv[pos] == ids, live[order][pos], -1)
    src, dst = sl[0::2], sl[1::2]
    ok = (src >= 0) & (dst >= 0)
    return src[ok], dst[ok]


def check_invariants(graph, *, after_rebuild: bool = False, weights_match_embeddings: bool = False,
                     blocked_any_kind: bool = False, weight_rtol: float = 1e-9,
                     density_rtol: float = 1e-12) -> list[str]:
    """Messages of the violated invariants of ``graph`` (empty when all hold); see the module docstring.

    Args:
        after_rebuild: the last edge change was ``rebuild_metric_edges``: in hard mode a blocked pair then has
            no metric edge at all (not even a disabled one).
        weights_match_embeddings: also check that metric / trajectory weights equal the L2 distance of the
            stored embeddings (trajectory weights: ``graph.trajectory_weight`` where set; relative tolerance
            ``weight_rtol``).
        blocked_any_kind: a blocked pair has no usable edge of any kind (not only metric).
        density_rtol: relative tolerance of the density comparison (0: bit for bit).
    """
    msgs: list[str] = []
    bad = msgs.append
    a = graph.edge_arrays()
    N, M = graph.capacity, graph.max_degree
    Kt = M + graph.trajectory_degree
    shapes = {"nbr": (N, Kt), "wgt": (N, Kt), "act": (N, Kt), "kind": (N, Kt), "fail": (N, Kt), "dis": (N, Kt),
              "visited": (graph.num_masks, N, Kt), "in_head": (N,), "in_next": (N * Kt,), "in_prev": (N * Kt,),
              "live": (N,), "density": (N,), "free_stack": (N,), "free_top": (1,), "in_stack": (N,),
              "vert_action": (N,), "episode": (N,), "step": (N,), "vid": (N,)}
    for k, s in shapes.items():
        if k not in a:
            bad(f"array {k!r} missing")
            return msgs
        if a[k].shape != s:
            bad(f"array {k!r} has shape {a[k].shape}, expected {s}")
            return msgs
    for k in ("nbr", "act", "fail", "in_head", "in_next", "in_prev", "free_stack", "free_top", "vert_action",
              "episode", "step", "vid"):
        if a[k].dtype != np.int64:
            bad(f"array {k!r} has dtype {a[k].dtype}, expected int64")
    for k, dt in (("wgt", np.float64), ("density", np.float64), ("kind", np.int8), ("dis", np.bool_),
                  ("visited", np.bool_), ("live", np.bool_), ("in_stack", np.bool_)):
        if a[k].dtype != dt:
            bad(f"array {k!r} has dtype {a[k].dtype}, expected {np.dtype(dt)}")
    if msgs:
        return msgs

    live, nbr, wgt, dis = a["live"], a["nbr"], a["wgt"], a["dis"]

    # ---- every per-slot invariant in one compiled pass (edges, slot ranges and kinds, weights, empty slots,
    # soft pruning, reverse links, free stack, dead-slot bookkeeping, trajectory edges, weights vs embeddings)
    check_w = bool(weights_match_embeddings and graph.metric == "l2" and graph.initialized)
    emb = (np.ascontiguousarray(graph.vertex_data(graph.embedding_key).numpy()) if check_w
           else np.zeros((1, 1), np.float32))
    out = np.zeros((_NCODES, 4), np.int64)
    outx = np.zeros(_NCODES, np.float64)
    _scan(nbr, wgt, a["act"], a["kind"], a["fail"], dis, a["visited"], a["in_head"], a["in_next"], a["in_prev"],
          live, a["free_stack"], a["free_top"], a["in_stack"], a["vert_action"], a["episode"], a["step"], a["vid"],
          int(graph.next_vertex_id), M, float(graph.r_min), float(graph.r_max), int(graph.fail_threshold), emb, check_w,
          float(weight_rtol), -1.0 if graph.trajectory_weight is None else graph.trajectory_weight, out, outx)
    for code, msg in _MESSAGES.items():
        if out[code, 0]:
            bad(f"{int(out[code, 0])} " + msg.format(u=int(out[code, 1]), k=int(out[code, 2]),
                                                     v=int(out[code, 3]), x=float(outx[code])))
    if out[1, 0]:  # destinations out of range: the checks below would index with them
        return msgs

    # ---- densities (the kernel's ``e ** p`` is libm's pow, density_from_scratch's numpy's: they may differ in
    # the last bit, so the comparison has a tolerance of a few ulps)
    dens, ref = a["density"], graph.density_from_scratch()
    off = ~(np.abs(dens - ref) <= density_rtol * np.abs(ref))
    if off.any():
        diff = np.nonzero(off)[0]
        u = int(diff[0])
        bad(f"{diff.size} densit(ies) differ from density_from_scratch(), first vertex {u}: {dens[u]!r} vs "
            f"{ref[u]!r} (live={bool(live[u])})")

    # ---- vertices and persistent ids
    nlive = int(live.sum())
    if graph.num_vertices != nlive:
        bad(f"num_vertices={graph.num_vertices} != live count {nlive}")
    if len(graph) != nlive:  # TorchRL's len: the live vertices
        bad(f"len(graph)={len(graph)} != live count {nlive}")
    if nlive and graph.high_water_mark <= int(np.nonzero(live)[0].max()):  # the mark TorchRL slices by
        bad(f"graph._len={graph.high_water_mark} <= the highest live slot {int(np.nonzero(live)[0].max())}")
    if nlive and not graph.initialized:
        bad("graph has live vertices but is not initialized")
    if not np.array_equal(graph.vertex_ids().numpy(), a["vid"]):
        bad("vertex_ids() differs from the vid array")
    if nlive and graph.initialized:
        for arr_key, data_key in (("episode", graph.episode_key), ("step", graph.step_key),
                                  ("vert_action", graph.action_key)):
            if data_key is None or not graph.has_vertex_key(data_key):
                continue
            stored = graph.vertex_data(data_key)
            col = stored.reshape(stored.shape[0], -1)
            # a one-hot action is stored as given; its vertex's action is the index of its 1
            col = col.long().argmax(-1) if arr_key == "vert_action" and col.shape[1] > 1 else col[:, 0]
            col = (col.round() if col.dtype.is_floating_point else col).numpy().astype(np.int64)
            diff = live & (col != a[arr_key])
            at, n = _first(diff)
            if n:
                bad(f"{n} live vertex(es) whose {arr_key} array differs from the stored {data_key!r}, first slot "
                    f"{at[0]}: {int(a[arr_key][at])} vs {int(col[at])}")

    # ---- (episode, step) index
    ti = graph.trajectory_index()
    covered = np.zeros(N, bool)
    if ti:
        kv = np.fromiter(itertools.chain.from_iterable(ti.keys()), np.int64, 2 * len(ti)).reshape(-1, 2)
        sl = np.fromiter(ti.values(), np.int64, len(ti))
        inr = (sl >= 0) & (sl < N)
        ok = inr.copy()
        ok[inr] = live[sl[inr]] & (a["episode"][sl[inr]] == kv[inr, 0]) & (a["step"][sl[inr]] == kv[inr, 1])
        if not ok.all():
            q = int(np.nonzero(~ok)[0][0])
            bad(f"{int((~ok).sum())} (episode, step) index entr(ies) not pointing to a live vertex with that "
                f"episode and step, first {tuple(int(x) for x in kv[q])} -> slot {int(sl[q])}")
        covered[sl[ok]] = True
    lw = np.nonzero(live & (a["episode"] >= 0))[0]
    if lw.size and graph.trajectory_edges and graph.trajectory_degree > 0 and out[63, 0] == 0:
        if not covered[lw].all():  # (episode, step) keys unique among live vertices: the index lists them all
            miss = lw[~covered[lw]]
            bad(f"{miss.size} live vertex(es) missing from the (episode, step) index, first slot {int(miss[0])}")

    # ---- edge records and blocked pairs
    rec = graph.records
    if len(rec):
        rt = np.fromiter(itertools.chain.from_iterable((u, v, r[0], r[1]) for (u, v), r in rec.items()), np.int64,
                         4 * len(rec)).reshape(-1, 4)
        if (rt[:, :2] < 0).any() or (rt[:, :2] >= graph.next_vertex_id).any():
            bad(f"edge record(s) with ids outside [0, next_vid={graph.next_vertex_id})")
        if (rt[:, 2:] < 0).any():
            bad("edge record(s) with negative counts")
    if graph.persistent_pruning:
        bs, bd = blocked_pairs_readonly(graph)
        if bs.size:
            rows_b = nbr[bs]
            hit = rows_b == bd[:, None]
            usable = hit & ~dis[bs] & np.isfinite(wgt[bs])
            what = usable if blocked_any_kind else usable[:, :M]
            q = np.nonzero(what.any(1))[0]
            if q.size:
                kinds = "a usable" if blocked_any_kind else "a usable metric"
                bad(f"{q.size} blocked pair(s) with {kinds} edge, first {int(bs[q[0]])} -> {int(bd[q[0]])}")
            if after_rebuild and graph.fail_threshold == 1:
                q = np.nonzero(hit[:, :M].any(1))[0]
                if q.size:
                    bad(f"{q.size} blocked pair(s) with a metric edge after a rebuild (hard mode), first "
                        f"{int(bs[q[0]])} -> {int(bd[q[0]])}")

    return msgs
