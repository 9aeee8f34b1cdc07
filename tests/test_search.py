"""Search equals scipy/networkx shortest paths on thousands of random graphs (hypothesis)."""

import math

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp
import torch
from hypothesis import given, settings, strategies as st
from scipy.sparse.csgraph import dijkstra as sp_dijkstra
from tensordict import TensorDict

from uvpn_rl.graph import PRIORITIES, EpisodicMemoryGraph, plan

GRAPHS_PER_EXAMPLE = 12
EXAMPLES = 40  # x 12 graphs = 480 graphs per test, 5 tests over the exact priorities -> thousands of graphs


@pytest.fixture(scope="module", autouse=True)
def warm():
    g = random_graph(np.random.default_rng(0), 6, 10)
    for p in PRIORITIES:
        g.plan([0], [1], p, heuristic=np.zeros(g.capacity), mask_id=0)
    g.shortest_lengths_from([0])


def random_graph(rng, n, m, capacity=None, num_masks=2):
    """n vertices (random slots of a larger capacity), ~m random directed edges with random weights."""
    cap = capacity or n + int(rng.integers(0, 4))
    g = EpisodicMemoryGraph(cap, max_degree=6, trajectory_degree=2, r_min=0.0, r_max=0.0, num_masks=num_masks)
    slots = np.sort(rng.choice(cap, n, replace=False))
    td = TensorDict(embedding=torch.from_numpy(rng.normal(size=(n, 2)).astype(np.float32)), batch_size=[n])
    g.set(torch.from_numpy(slots), td)
    if m:
        src = slots[rng.integers(0, n, m)]
        dst = slots[rng.integers(0, n, m)]
        keep = src != dst
        w = rng.uniform(0.05, 2.0, m)
        if rng.random() < 0.3:
            w = np.round(w * 4) / 4 + 0.25  # ties
        g.add_edges(src[keep], dst[keep], w[keep], kind="metric")
        half = keep & (rng.random(m) < 0.3)
        g.add_edges(src[half], dst[half], w[half] * 1.5, action=np.arange(m)[half], kind="user")
    return g


def reference(g, mask_id=None):
    src, dst, w, _ = g.edge_list()
    src, dst, w = src.numpy(), dst.numpy(), w.numpy()
    if mask_id is not None:
        a = g._arrays
        u, k = np.nonzero((a["nbr"] >= 0) & ~a["dis"])
        keep = ~a["visited"][mask_id][u, k]
        src, dst, w = src[keep], dst[keep], w[keep]
    N = g.capacity
    # scipy csgraph sums duplicate entries: keep the lightest edge per pair
    best = {}
    for s_, d_, w_ in zip(src, dst, w):
        if (s_, d_) not in best or w_ < best[(s_, d_)]:
            best[(s_, d_)] = w_
    if best:
        ij = np.array(list(best.keys()))
        mat = sp.csr_matrix((np.array(list(best.values())) + 0.0, (ij[:, 0], ij[:, 1])), shape=(N, N))
    else:
        mat = sp.csr_matrix((N, N))
    D = sp_dijkstra(mat, directed=True)
    ones = mat.copy()
    ones.data[:] = 1.0
    H = sp_dijkstra(ones, directed=True)
    return D, H, best


def check_path(out, q, s, g_, best):
    path = out["path"][q].numpy()
    path = path[path >= 0]
    assert path[0] == s and path[-1] == g_
    assert len(path) == out["path_hops"][q].item() + 1
    total = 0.0
    for a, b in zip(path[:-1], path[1:]):
        assert (a, b) in best, f"path uses a missing edge {a}->{b}"
        total += best[(a, b)]
    assert math.isclose(total, out["path_length"][q].item(), rel_tol=1e-12, abs_tol=1e-12)


def queries(rng, g, q=8):
    live = g.live_indices().numpy()
    return live[rng.integers(0, live.size, q)], live[rng.integers(0, live.size, q)]


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 25), st.floats(0.5, 4.0))
def test_dijkstra_and_bfs_equal_scipy(seed, n, density):
    rng = np.random.default_rng(seed)
    for _ in range(GRAPHS_PER_EXAMPLE):
        g = random_graph(rng, n, int(density * n))
        D, H, best = reference(g)
        s, t = queries(rng, g)
        for prio in ("dijkstra", "bfs"):
            out = g.plan(s, t, prio)
            ref = D[s, t] if prio == "dijkstra" else H[s, t]
            reach = np.isfinite(ref)
            np.testing.assert_array_equal(out["reachable"].numpy(), reach)
            assert (out["path_hops"].numpy()[~reach] == -1).all()
            assert np.isinf(out["path_length"].numpy()[~reach]).all()
            for q in np.nonzero(reach)[0]:
                check_path(out, q, s[q], t[q], best)
                if prio == "dijkstra":
                    assert math.isclose(out["path_length"][q].item(), ref[q], rel_tol=1e-12, abs_tol=1e-12)
                else:
                    assert out["path_hops"][q].item() == ref[q]


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 25), st.floats(0.5, 4.0), st.booleans())
def test_astar_uvpn_star_admissible_optimal_and_expand_less(seed, n, density, consistent):
    rng = np.random.default_rng(seed)
    for _ in range(GRAPHS_PER_EXAMPLE):
        g = random_graph(rng, n, int(density * n))
        D, _, best = reference(g)
        s, t = queries(rng, g)
        d_to_goal = D[:, t].T  # [Q, N] exact distance of each vertex to each query's goal
        if consistent:
            h = d_to_goal * rng.uniform(0, 1)  # scaled exact distance: consistent
        else:
            h = d_to_goal * rng.uniform(0, 1, d_to_goal.shape)  # admissible, generally inconsistent
        h = np.where(np.isfinite(h), h, 1e9)  # vertices that cannot reach the goal
        dj = g.plan(s, t, "dijkstra")
        for prio in ("astar", "uvpn_star"):
            out = g.plan(s, t, prio, heuristic=torch.from_numpy(h))
            reach = np.isfinite(D[s, t])
            np.testing.assert_array_equal(out["reachable"].numpy(), reach)
            for q in np.nonzero(reach)[0]:
                check_path(out, q, s[q], t[q], best)
                assert math.isclose(out["path_length"][q].item(), D[s[q], t[q]], rel_tol=1e-12, abs_tol=1e-12)
                if consistent:
                    assert out["nodes_expanded"][q] <= dj["nodes_expanded"][q]
            assert (out["nodes_generated"] >= 1).all()


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 25), st.floats(0.5, 4.0))
def test_greedy_uvpn_valid_paths(seed, n, density):
    rng = np.random.default_rng(seed)
    for _ in range(GRAPHS_PER_EXAMPLE):
        g = random_graph(rng, n, int(density * n))
        D, _, best = reference(g)
        s, t = queries(rng, g)
        h = rng.normal(size=(s.size, g.capacity))  # any heuristic, even negative / misleading
        for prio in ("greedy", "uvpn"):
            out = g.plan(s, t, prio, heuristic=h)
            reach = np.isfinite(D[s, t])
            np.testing.assert_array_equal(out["reachable"].numpy(), reach)  # complete on finite graphs
            for q in np.nonzero(reach)[0]:
                check_path(out, q, s[q], t[q], best)
                assert out["path_length"][q].item() >= D[s[q], t[q]] - 1e-12


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 20))
def test_pruned_disabled_and_visited_edges_are_skipped(seed, n):
    rng = np.random.default_rng(seed)
    for _ in range(GRAPHS_PER_EXAMPLE):
        g = random_graph(rng, n, 3 * n)
        src, dst, _, _ = g.edge_list()
        src, dst = src.numpy(), dst.numpy()
        if src.size == 0:
            continue
        pick = rng.random(src.size)
        hard, soft, vis = pick < 0.15, (pick >= 0.15) & (pick < 0.3), (pick >= 0.3) & (pick < 0.45)
        g.prune(src[hard], dst[hard], soft=False)
        g.prune(src[soft], dst[soft], soft=True)  # fail_threshold=1: disabled at once
        ok_vis = vis & ~hard & ~soft
        g.mark_visited(src[ok_vis], dst[ok_vis], mask_id=1)
        s, t = queries(rng, g)
        D0, _, _ = reference(g)
        D1, _, best1 = reference(g, mask_id=1)
        for mask, D in ((None, D0), (1, D1), (np.array([1, 0] * 4), None)):
            out = g.plan(s, t, "dijkstra", mask_id=mask)
            if D is None:  # per-query masks
                D = np.where((np.arange(8) % 2 == 0), D1[s, t], D0[s, t])
                ref = D
            else:
                ref = D[s, t]
            np.testing.assert_array_equal(out["reachable"].numpy(), np.isfinite(ref))
            fin = np.isfinite(ref)
            np.testing.assert_allclose(out["path_length"].numpy()[fin], ref[fin], rtol=1e-12, atol=1e-12)
        # restoring the soft-disabled edges gives back their paths
        g.record_success(src[soft], dst[soft])
        D2, _, _ = reference(g)
        out = g.plan(s, t, "dijkstra")
        fin = np.isfinite(D2[s, t])
        np.testing.assert_array_equal(out["reachable"].numpy(), fin)
        np.testing.assert_allclose(out["path_length"].numpy()[fin], D2[s, t][fin], rtol=1e-12, atol=1e-12)


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 25))
def test_full_sssp_equals_scipy(seed, n):
    rng = np.random.default_rng(seed)
    for _ in range(GRAPHS_PER_EXAMPLE):
        g = random_graph(rng, n, 2 * n)
        D, _, _ = reference(g)
        live = g.live_indices().numpy()
        src = live[rng.integers(0, live.size, 3)]
        dist, hops, par = g.shortest_lengths_from(src)
        np.testing.assert_allclose(dist[:, live], D[src][:, live], rtol=1e-12, atol=1e-12)
        assert ((hops >= 0) == np.isfinite(dist)).all()


def test_networkx_agrees_on_a_medium_graph():
    rng = np.random.default_rng(1)
    g = random_graph(rng, 300, 1500, capacity=320)
    src, dst, w, _ = g.edge_list()
    G = nx.DiGraph()
    for a, b, c in zip(src.tolist(), dst.tolist(), w.tolist()):
        if not G.has_edge(a, b) or G[a][b]["weight"] > c:
            G.add_edge(a, b, weight=c)
    s, t = queries(rng, g, 64)
    out = g.plan(s, t, "dijkstra")
    for q in range(64):
        try:
            ref = nx.shortest_path_length(G, int(s[q]), int(t[q]), weight="weight")
        except (nx.NetworkXNoPath, nx.NodeNotFound):
            ref = math.inf
        if s[q] == t[q]:
            ref = 0.0
        assert (math.isclose(out["path_length"][q].item(), ref, rel_tol=1e-12)
                or (math.isinf(ref) and not out["reachable"][q]))


def test_grid_astar_counters_and_trivial_queries():
    # 20 x 20 4-connected grid with a Euclidean heuristic: A* expands far fewer nodes than Dijkstra
    side = 20
    n = side * side
    xy = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1).reshape(-1, 2).astype(np.float32)
    g = EpisodicMemoryGraph(n, max_degree=4, r_max=1.01, trajectory_edges=False)
    g.set(torch.arange(n), TensorDict(embedding=torch.from_numpy(xy), batch_size=[n]))
    s, t = np.array([0, 5, 7, 0]), np.array([19, 5, 300, n - 1])
    h = np.linalg.norm(xy[None] - xy[t][:, None], axis=-1)
    dj = g.plan(s, t, "dijkstra")
    a = g.plan(s, t, "astar", heuristic=h)
    gr = g.plan(s, t, "greedy", heuristic=h)
    assert torch.equal(dj["path_length"], a["path_length"])
    assert dj["path_length"][0].item() == pytest.approx(side - 1)
    assert dj["path_length"][3].item() == pytest.approx(2 * (side - 1))
    assert a["nodes_expanded"][0] == side - 1 < dj["nodes_expanded"][0]
    assert (a["nodes_expanded"] <= dj["nodes_expanded"]).all()
    manhattan = np.abs(xy[None] - xy[t][:, None]).sum(-1)  # exact on the grid: expands only the path
    am = g.plan(s, t, "uvpn_star", heuristic=manhattan)
    assert torch.equal(am["nodes_expanded"], am["path_hops"])
    # s == g: a one-vertex path, nothing expanded
    assert a["path_hops"][1] == 0 and a["path_length"][1] == 0 and a["nodes_expanded"][1] == 0
    assert a["nodes_generated"][1] == 1 and a["path"][1, 0] == 5
    # greedy with a perfect heuristic on a grid: expands exactly the path
    assert gr["nodes_expanded"][0] == gr["path_hops"][0]
    # max_expansions: stops, unreachable, no exception
    cut = g.plan(s, t, "dijkstra", max_expansions=3)
    assert not cut["reachable"][0] and cut["nodes_expanded"][0] == 3
    # long paths beyond the first path buffer are returned whole
    long = EpisodicMemoryGraph(600, max_degree=2, r_max=1.5, trajectory_edges=False)
    line = torch.stack([torch.arange(600.0), torch.zeros(600)], -1)
    long.set(torch.arange(600), TensorDict(embedding=line, batch_size=[600]))
    o = long.plan([0, 10], [599, 12], "bfs")
    assert o["path_hops"].tolist() == [599, 2] and o["path"][0].tolist() == list(range(600))
    assert o["path"][1, 3:].eq(-1).all()


def test_search_bad_input():
    g = random_graph(np.random.default_rng(3), 5, 10, capacity=8)
    live = g.live_indices().numpy()
    dead = np.setdiff1d(np.arange(8), live)[0]
    with pytest.raises(ValueError, match="nope"):
        g.plan([live[0]], [live[1]], "nope")
    with pytest.raises(IndexError, match="99"):
        g.plan([live[0]], [99], "dijkstra")
    with pytest.raises(IndexError, match=str(dead)):
        g.plan([dead], [live[0]], "dijkstra")
    with pytest.raises(ValueError, match="heuristic"):
        g.plan([live[0]], [live[1]], "astar")
    with pytest.raises(ValueError, match=r"\[8\]"):
        g.plan([live[0]], [live[1]], "astar", heuristic=np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        g.plan([live[0]], [live[1]], "uvpn", heuristic=np.full(8, np.nan))
    with pytest.raises(TypeError):
        g.plan([0.5], [live[1]], "bfs")
    with pytest.raises(ValueError, match="mask_id"):
        g.plan([live[0]], [live[1]], "bfs", mask_id=5)
    assert plan(g, live[:1], live[1:2], "bfs").batch_size == torch.Size([1])


def test_priority_registry_and_plan_accepts_enum():
    from uvpn_rl.graph import Priority
    from uvpn_rl.graph import kernels as K

    assert PRIORITIES == tuple(p.value for p in Priority) == ("bfs", "dijkstra", "greedy", "astar", "uvpn", "uvpn_star")
    codes = {"bfs": K.P_BFS, "dijkstra": K.P_DIJKSTRA, "greedy": K.P_GREEDY, "astar": K.P_ASTAR, "uvpn": K.P_GREEDY,
             "uvpn_star": K.P_ASTAR}
    heur = {"bfs": None, "dijkstra": None, "greedy": "metric", "astar": "metric", "uvpn": "value",
            "uvpn_star": "value"}
    for p in Priority:
        assert p.code == codes[p.value] and p.heuristic == heur[p.value] and p.needs_heuristic == (heur[p] is not None)
        assert Priority.parse(p) is p and Priority.parse(p.value) is p and p == p.value and str(p) == p.value
    with pytest.raises(ValueError, match=r"'a\*'.*uvpn_star"):
        Priority.parse("a*")
    with pytest.raises(ValueError, match="3"):
        Priority.parse(3)
    g = random_graph(np.random.default_rng(4), 8, 30)
    live = g.live_indices().numpy()
    h = np.random.default_rng(0).uniform(0, 1, g.capacity)
    for p in Priority:
        a = g.plan(live[:2], live[2:4], p, heuristic=h)
        b = g.plan(live[:2], live[2:4], p.value, heuristic=h)
        assert all(torch.equal(a[k], b[k]) for k in a.keys())


def test_single_queries_reuse_clean_workspaces_and_match_the_batched_kernel():
    """One or two queries run on per-thread workspaces that each search resets where it went; a batch of three or
    more allocates fresh ones per query. Interleaved priorities, goal tests, expansion limits, unreachable goals and
    inconsistent heuristics (re-opened nodes) give, query by query, what the batched kernel gives."""
    rng = np.random.default_rng(7)
    g = random_graph(rng, 60, 400, capacity=70)
    live = g.live_indices().numpy()
    cases = []
    for _ in range(150):
        s, t = live[rng.integers(0, live.size, 2)]
        p = PRIORITIES[int(rng.integers(0, len(PRIORITIES)))]
        h = rng.uniform(0, 3, g.capacity)  # inconsistent: A* re-opens closed nodes
        kw = dict(heuristic=h, goal_test=["pop", "generate"][int(rng.integers(0, 2))],
                  max_expansions=[None, 3, 10][int(rng.integers(0, 3))], mask_id=[None, 0][int(rng.integers(0, 2))])
        cases.append((s, t, p, kw))
    g.prune(live[:5], live[5:10])
    src, dst = g.edge_list()[:2]
    g.mark_visited(src[::3], dst[::3], mask_id=0)
    for s, t, p, kw in cases:
        one = g.plan([s], [t], p, **kw)
        many = g.plan([s, s, s], [t, t, t], p, **kw)  # batched kernel, fresh arrays
        for key in ("path", "path_hops", "path_length", "reachable", "nodes_expanded", "nodes_generated"):
            a, b = one[key][0], many[key][0]
            if key == "path":
                a, b = a[a >= 0], b[b >= 0]
            assert torch.equal(a, b), (p, kw, key, a, b)

    # a heap of N + 1 entries (the least that holds every live entry plus one) compacts often: same results
    from uvpn_rl.graph import kernels as K
    from uvpn_rl.graph.priorities import Priority

    n, k = g.edge_arrays()["nbr"].shape
    ws = list(K.new_workspace(n, k))
    ws[5:9] = [np.empty(n + 1, np.float64), np.empty(n + 1, np.float64), np.empty(n + 1, np.int64),
               np.empty(n + 1, np.int64)]
    a = g.edge_arrays()
    for s, t, p, kw in cases:
        if kw["goal_test"] != "pop" or kw["mask_id"] is not None:
            continue
        paths, lengths, res = np.full((1, n), -1, np.int64), np.empty(1), np.zeros((1, 5), np.int64)
        K.search_serial(a["nbr"], a["wgt"], a["dis"], a["visited"], np.full(1, -1, np.int64), a["live"],
                        np.array([s]), np.array([t]), Priority(p).code, kw["heuristic"][None], 1.0,
                        -1 if kw["max_expansions"] is None else kw["max_expansions"], K.G_POP,
                        np.zeros((0, 0), np.int8), paths, lengths, res, *ws)
        ref = g.plan([s, s, s], [t, t, t], p, heuristic=kw["heuristic"], max_expansions=kw["max_expansions"])
        assert res[0, 2] == int(ref["nodes_expanded"][0]) and res[0, 3] == int(ref["nodes_generated"][0])
        assert bool(res[0, 0]) == bool(ref["reachable"][0])
        if res[0, 0]:
            assert lengths[0] == float(ref["path_length"][0])
