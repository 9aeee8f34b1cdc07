"""EpisodicMemoryGraph storage, writers and sampler: invariants, round trips, TorchRL composition, bad input."""

import logging
import math
import re

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st
from tensordict import TensorDict
from torchrl.data import ReplayBuffer, TensorDictReplayBuffer

from tests.fuzzing import BYTE_MUTATIONS, mutate_bytes
from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler, NoveltyWriter
from uvpn_rl.graph.invariants import check_invariants as check_invariants_msgs

D = 4
logging.getLogger("torchrl").setLevel(logging.WARNING)


def make_td(rng, n, episode=0, step0=0, dim=D):
    e = torch.from_numpy(rng.uniform(0, 1, (n, dim)).astype(np.float32))
    return TensorDict(embedding=e, observation=e * 2, episode=torch.full((n,), episode, dtype=torch.long),
                      step=torch.arange(step0, step0 + n), action=torch.from_numpy(rng.integers(0, 5, n)),
                      batch_size=[n])


def make_rb(cap=40, writer=None, sampler=None, **kw):
    kw.setdefault("max_degree", 5)
    kw.setdefault("r_max", 0.6)
    return TensorDictReplayBuffer(storage=EpisodicMemoryGraph(cap, **kw), writer=writer or DensityEvictionWriter(),
                                  sampler=sampler or GoalPairSampler(), batch_size=16)


@pytest.fixture(scope="module", autouse=True)
def warm():
    rb = make_rb()
    rb.extend(make_td(np.random.default_rng(0), 60))
    rb.add(make_td(np.random.default_rng(1), 1)[0])
    rb.storage.prune([0], [1])
    rb.sample()


def check_invariants(g: EpisodicMemoryGraph):
    a = g._arrays
    live, nbr = a["live"], a["nbr"]
    N, Kt = nbr.shape
    assert g.num_vertices <= g.capacity
    # no edge touches an empty / evicted slot
    assert (nbr[~live] == -1).all()
    assert live[nbr[nbr >= 0]].all()
    assert (np.isfinite(a["wgt"][nbr >= 0])).all() and (a["wgt"][nbr >= 0] >= 0).all()
    assert (nbr != np.arange(N)[:, None]).all(), "self loop"
    # metric slots hold no duplicates
    for u in np.nonzero(live)[0]:
        row = nbr[u, : g.max_degree]
        row = row[row >= 0]
        assert row.size == np.unique(row).size
    # reverse links list exactly the slots pointing into each vertex
    for v in range(N):
        got = []
        e = a["in_head"][v]
        while e >= 0:
            got.append(e)
            e = a["in_next"][e]
        want = np.nonzero(nbr.reshape(-1) == v)[0]
        assert sorted(got) == sorted(want.tolist())
    # densities equal a from-scratch recomputation
    np.testing.assert_allclose(g.density, g.density_from_scratch(), rtol=1e-12, atol=0)
    # trajectory edges join consecutive steps of one episode and carry the earlier step's action
    u, k = np.nonzero((nbr >= 0) & (a["kind"] == 1))
    if u.size:
        v = nbr[u, k]
        assert (a["episode"][u] == a["episode"][v]).all() and (a["step"][v] == a["step"][u] + 1).all()
        assert (a["act"][u, k] == a["vert_action"][u]).all()
        assert (k >= g.max_degree).all()
    # metric edges within (r_min, r_max)
    m = (nbr[:, : g.max_degree] >= 0)
    w = a["wgt"][:, : g.max_degree][m]
    assert ((w > g.r_min) & (w < g.r_max)).all()
    # the free stack never holds a live slot as free without the flag
    top = a["free_top"][0]
    assert a["in_stack"][a["free_stack"][:top]].all()


def graph_state(g):
    return {k: v.copy() for k, v in g._arrays.items()}, (g._storage.clone() if g._storage is not None else None)


def assert_same_graph(g1, g2):
    for k, v in g1._arrays.items():
        if k == "vid":  # persistent ids: a row evicted within a batch never got one there, one at a time it did
            live = g1._arrays["live"]
            assert np.unique(v[live]).size == live.sum() and np.unique(g2._arrays[k][live]).size == live.sum()
            continue
        np.testing.assert_array_equal(v, g2._arrays[k], err_msg=k)
    assert (g1._storage == g2._storage).all()
    assert len(g1) == len(g2)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([2.0, 1.0, 3.0]), st.integers(1, 3))
def test_random_operation_sequences_keep_invariants(seed, p, fail_threshold):
    rng = np.random.default_rng(seed)
    cap = int(rng.integers(5, 30))
    rb = make_rb(cap, writer=DensityEvictionWriter(p=p), fail_threshold=fail_threshold, num_masks=2,
                 r_min=float(rng.choice([0.0, 0.05])))
    g = rb.storage
    step = {0: 0, 1: 0}
    for _ in range(40):
        op = rng.choice(["extend", "add", "add", "remove", "prune", "restore", "rebuild", "edges", "visit"])
        live = g.live_indices().numpy()
        if op == "extend" or live.size < 2:
            ep = int(rng.integers(0, 2))
            n = int(rng.integers(1, 40))
            rb.extend(make_td(rng, n, ep, step[ep]))
            step[ep] += n + int(rng.integers(0, 2))  # sometimes a gap: no trajectory edge
        elif op == "add":
            full = g.num_vertices == g.capacity
            before = g.density.copy()
            ep = int(rng.integers(0, 2))
            idx = rb.add(make_td(rng, 1, ep, step[ep])[0])
            step[ep] += 1
            ev = int(g._last_evicted[0])
            if full:
                assert ev >= 0 and before[ev] == before[live].max(), "evicted vertex had the max density"
                assert ev == idx
            else:
                assert ev == -1
        elif op == "remove":
            g.remove_vertex(live[rng.integers(0, live.size, 1)])
        elif op in ("prune", "restore", "visit"):
            src, dst, _, _ = g.edge_list(include_disabled=True)
            if src.numel():
                e = rng.integers(0, src.numel(), 3)
                if op == "prune":
                    g.prune(src[e], dst[e], soft=bool(rng.integers(0, 2)))
                elif op == "restore":
                    g.record_success(src[e], dst[e])
                else:
                    g.mark_visited(src[e], dst[e], mask_id=int(rng.integers(0, 2)))
        elif op == "rebuild":
            new = None if rng.random() < 0.5 else torch.from_numpy(rng.uniform(0, 1, (live.size, D)).astype(np.float32))
            g.rebuild_metric_edges(new)
        elif op == "edges":
            i, j = live[rng.integers(0, live.size, 4)], live[rng.integers(0, live.size, 4)]
            keep = i != j
            g.add_edges(i[keep], j[keep], rng.uniform(0.1, 1, 4)[keep], action=np.arange(4)[keep])
        check_invariants(g)
    if g.edge_list()[0].numel() > 0:
        start, info = rb.sampler.sample(g, 32)
        dist, _, _ = g.shortest_lengths_from(start)
        np.testing.assert_allclose(info["target_length"].numpy(), dist[np.arange(32), info["goal_index"].numpy()]
                                   .astype(np.float32))


def test_batch_insertion_equals_one_at_a_time():
    rng = np.random.default_rng(5)
    td = make_td(rng, 300)
    a, b = make_rb(64, r_max=math.inf), make_rb(64, r_max=math.inf)
    out_a = a.extend(td)
    out_b = torch.tensor([b.add(td[i]) for i in range(300)])
    assert_same_graph(a.storage, b.storage)
    # a row evicted later in the same batch is reported -1; the others match the one-at-a-time slots
    final = {int(s): i for i, s in enumerate(out_b.tolist())}
    expect = torch.tensor([s if final[s] == i else -1 for i, s in enumerate(out_b.tolist())])
    assert torch.equal(out_a, expect)


def test_bulk_load_equals_knn_and_then_evicts():
    rng = np.random.default_rng(9)
    rb = make_rb(50, r_max=math.inf)
    g = rb.storage
    td = make_td(rng, 40)
    slots = g.bulk_load(td)
    assert slots.tolist() == list(range(40)) and g.num_vertices == 40
    e = td["embedding"].double()
    d = torch.cdist(e, e) + torch.eye(40) * 1e9
    for u in range(40):  # each vertex's metric out-edges are its max_degree nearest
        dst, w, _, kind = g.neighbors(u)
        assert sorted(dst[kind == 0].tolist()) == sorted(torch.topk(d[u], 5, largest=False).indices.tolist())
    check_invariants(g)
    with pytest.raises(ValueError, match="free slots"):
        g.bulk_load(make_td(rng, 11))
    rb.extend(make_td(rng, 30, episode=1))
    check_invariants(g)
    assert g.num_vertices == 50


def test_trajectory_edges_and_metric_edges():
    g = EpisodicMemoryGraph(10, max_degree=2, trajectory_degree=1, r_max=1.5)
    rb = TensorDictReplayBuffer(storage=g, writer=DensityEvictionWriter(), batch_size=2)
    x = torch.tensor([[0.0, 0], [1, 0], [2, 0], [10, 0]])
    td = TensorDict(embedding=x, episode=torch.tensor([3, 3, 3, 3]), step=torch.tensor([0, 1, 2, 3]),
                    action=torch.tensor([7, 8, 9, 1]), batch_size=[4])
    rb.extend(td[:2])
    rb.extend(td[2:])
    dst, w, act, kind = g.neighbors(1)
    assert sorted(zip(dst.tolist(), kind.tolist())) == [(0, 0), (2, 0), (2, 1)]
    assert act[(dst == 2) & (kind == 1)].item() == 8
    dst, w, act, kind = g.neighbors(2)  # trajectory edge to the far vertex 3 despite r_max
    assert (3, 1) in list(zip(dst.tolist(), kind.tolist())) and w[dst == 3].item() == pytest.approx(8.0)
    out = g.plan([0], [3], "bfs")
    assert out["path"][0].tolist() == [0, 1, 2, 3]
    # nearest
    i, d = g.nearest(torch.tensor([[1.9, 0.0]]), k=2)
    assert i.tolist() == [[2, 1]] and d[0, 0].item() == pytest.approx(0.1, abs=1e-5)


def test_soft_prune_and_restore():
    g = EpisodicMemoryGraph(5, max_degree=2, r_max=1.5, fail_threshold=2, trajectory_edges=False)
    g.set(torch.arange(3), TensorDict(embedding=torch.tensor([[0.0], [1.0], [2.0]]), batch_size=[3]))
    assert g.plan([0], [2], "dijkstra")["reachable"].item()
    g.prune([1], [2])  # soft by default (threshold 2): one failure, still enabled
    assert g.plan([0], [2], "dijkstra")["reachable"].item()
    g.prune([1], [2])
    assert not g.plan([0], [2], "dijkstra")["reachable"].item()
    assert g._arrays["fail"][1][g._arrays["nbr"][1] == 2].item() == 2
    g.record_success([1], [2])
    assert g.plan([0], [2], "dijkstra")["reachable"].item()
    g.prune([1], [2], soft=False)
    assert 2 not in g.neighbors(1)[0].tolist()
    with pytest.raises(IndexError):
        g.record_success([1], [4])


def test_visited_mask_reset():
    g = EpisodicMemoryGraph(5, max_degree=2, r_max=1.5, num_masks=2, trajectory_edges=False)
    g.set(torch.arange(3), TensorDict(embedding=torch.tensor([[0.0], [1.0], [2.0]]), batch_size=[3]))
    g.mark_visited([0], [1], mask_id=1)
    assert not g.plan([0], [2], "bfs", mask_id=1)["reachable"].item()
    assert g.plan([0], [2], "bfs", mask_id=0)["reachable"].item()
    g.reset_visited([1])
    assert g.plan([0], [2], "bfs", mask_id=1)["reachable"].item()


def test_novelty_writer():
    rng = np.random.default_rng(2)
    rb = make_rb(200, writer=NoveltyWriter(0.2))
    td = make_td(rng, 150)
    idx = rb.extend(td)
    g = rb.storage
    assert idx.shape == (150,) and (idx == -1).any() and (idx >= 0).any()
    e = g.vertex_data("embedding", g.live_indices())
    d = torch.cdist(e, e) + torch.eye(len(e)) * 10
    assert d.min() >= 0.2 - 1e-5  # uniform: no two vertices closer than r_min
    assert (rb.extend(td[idx >= 0]) == -1).all()  # nothing novel the second time
    # a revisit is not stored, but the trajectory links through the vertex it duplicates: a -> b -> (a) -> c
    pts = torch.tensor([[0.0, 0, 0, 0], [0.3, 0, 0, 0], [0.0, 0, 0, 0.001], [0.0, 0.3, 0, 0]])
    walk = TensorDict(embedding=pts, observation=pts, episode=torch.zeros(4, dtype=torch.long), step=torch.arange(4),
                      action=torch.tensor([1, 2, 3, 4]), batch_size=[4])
    rw = make_rb(10, writer=NoveltyWriter(0.01), r_max=0.0)  # no metric edges: only the trajectory's
    out = rw.extend(walk)
    assert out[2] == -1 and (out[[0, 1, 3]] >= 0).all()
    src, dst, _, act = rw.storage.edge_list(kind="trajectory")
    a, b, c = (int(out[i]) for i in (0, 1, 3))
    assert sorted(zip(src.tolist(), dst.tolist(), act.tolist())) == sorted([(a, b, 1), (b, a, 2), (a, c, 3)])
    full = make_rb(5, writer=NoveltyWriter(0.01, when_full="skip"))
    out = full.extend(make_td(rng, 10))
    assert (out[:5] >= 0).all() and (out[5:] == -1).all() and full.storage.num_vertices == 5


def test_density_writer_skips_exact_duplicates_so_they_cannot_fill_the_graph():
    """An exact duplicate gets no metric edge to its twin (edges need d > r_min), so stored it has density 0 and is
    never evicted: repeated frames fill the graph. With skip_duplicates the density writer links it through its
    twin instead."""
    rng = np.random.default_rng(3)
    base = make_td(rng, 8)
    reps = torch.cat([base] + [base[:2]] * 20)  # 8 places, 2 of them seen again and again (an agent at a wall)
    reps.set("step", torch.arange(len(reps)))
    fresh = make_td(rng, 30, episode=1)
    kept = make_rb(16, writer=DensityEvictionWriter(skip_duplicates=True))
    kept.extend(reps)
    kept.extend(fresh)
    e = kept.storage.vertex_data("embedding", kept.storage.live_indices())
    distinct = len(torch.unique(e, dim=0))
    assert kept.storage.num_vertices == 16 and distinct == 16
    old = make_rb(16)  # the default (skip_duplicates=False)
    old.extend(reps)
    old.extend(fresh)
    e = old.storage.vertex_data("embedding", old.storage.live_indices())
    assert len(torch.unique(e, dim=0)) < 16  # duplicates survive eviction there
    # the walk a -> a -> b keeps its trajectory edge through the duplicate
    pts = torch.tensor([[0.0, 0, 0, 0], [0.0, 0, 0, 0], [0.3, 0, 0, 0]])
    walk = TensorDict(embedding=pts, observation=pts, episode=torch.zeros(3, dtype=torch.long), step=torch.arange(3),
                      action=torch.tensor([1, 2, 3]), batch_size=[3])
    rw = make_rb(10, writer=DensityEvictionWriter(skip_duplicates=True), r_max=0.0)
    out = rw.extend(walk)
    assert out[1] == -1 and (out[[0, 2]] >= 0).all()
    src, dst, _, act = rw.storage.edge_list(kind="trajectory")
    assert (int(out[0]), int(out[2]), 2) in set(zip(src.tolist(), dst.tolist(), act.tolist()))


def test_reverse_trajectory_proposes_the_way_back_and_keeps_walked_actions():
    pts = torch.tensor([[0.0, 0, 0, 0], [0.1, 0, 0, 0], [0.2, 0, 0, 0], [0.1, 0, 0, 0]])
    walk = TensorDict(embedding=pts + torch.arange(4.0)[:, None] * 1e-4, observation=pts,
                      episode=torch.zeros(4, dtype=torch.long), step=torch.arange(4),
                      action=torch.tensor([1, 2, 3, 4]), batch_size=[4])  # a -> b -> c, then back c -> b (action 3)
    edges = {}
    for rev in (False, True):
        rb = make_rb(10, writer=DensityEvictionWriter(skip_duplicates=True, duplicate_key="observation"), r_max=0.0,
                     reverse_trajectory=rev)
        out = rb.extend(walk)
        assert out[3] == -1  # b again
        src, dst, _, act = rb.storage.edge_list(kind="trajectory")
        a, b, c = out[:3].tolist()
        edges[rev] = set(zip(src.tolist(), dst.tolist(), act.tolist()))
    assert edges[False] == {(a, b, 1), (b, c, 2), (c, b, 3)}
    assert edges[True] == {(a, b, 1), (b, c, 2), (c, b, 3), (b, a, -1)}  # walked c -> b keeps its action


def test_trajectory_weight_is_the_step_cost_through_insertion_and_rebuilds():
    """``trajectory_weight`` weighs every trajectory edge (and its reverse proposal) at that step cost, whatever the
    embeddings say, at insertion and after a rebuild with new embeddings; metric edges keep the metric; bad values
    raise naming the value."""
    rng = np.random.default_rng(3)
    pts = torch.from_numpy(np.cumsum(rng.normal(0, 0.2, (12, D)), 0).astype(np.float32))
    walk = TensorDict(embedding=pts, observation=pts, episode=torch.zeros(12, dtype=torch.long), step=torch.arange(12),
                      action=torch.arange(12) % 4, batch_size=[12])
    rb = make_rb(20, r_max=0.6, reverse_trajectory=True, trajectory_weight=1.0)
    rb.extend(walk)
    g = rb.storage
    _, _, w, _ = g.edge_list(kind="trajectory")
    assert len(w) == 2 * 11 and torch.all(w == 1.0)
    s, d, wm, _ = g.edge_list(kind="metric")
    emb = g.vertex_data("embedding")
    assert len(wm) and torch.allclose(wm.float(), (emb[s] - emb[d]).norm(dim=-1), atol=1e-5)
    g.rebuild_metric_edges(emb * 3.0)
    assert torch.all(g.edge_list(kind="trajectory")[2] == 1.0)
    one_way = make_rb(20, r_max=0.6, trajectory_weight=1.0)  # (the checker takes trajectory edges as walked steps)
    one_way.extend(walk)
    one_way.storage.rebuild_metric_edges(emb * 3.0)
    assert check_invariants_msgs(one_way.storage, weights_match_embeddings=True) == []
    plain = make_rb(20, r_max=0.6)
    plain.extend(walk)
    assert not torch.all(plain.storage.edge_list(kind="trajectory")[2] == 1.0)  # default: the metric
    loaded = EpisodicMemoryGraph(20, max_degree=5, r_max=0.6, trajectory_weight=1.0)
    loaded.load_state_dict(plain.storage.state_dict())  # saved at the metric's weights: loading applies the option
    assert torch.all(loaded.edge_list(kind="trajectory")[2] == 1.0)
    loaded.add_edges([0], [5], [0.3], kind="trajectory")
    assert torch.all(loaded.edge_list(kind="trajectory")[2] == 1.0)
    with pytest.warns(UserWarning, match="saved with trajectory_weight=1.0 into one built with trajectory_weight=None"):
        EpisodicMemoryGraph(20, max_degree=5, r_max=0.6).load_state_dict(loaded.state_dict())
    for bad in (0.0, -1.0, float("inf"), True):
        with pytest.raises(ValueError, match=f"trajectory_weight must be None or a finite number > 0, got {bad!r}"):
            EpisodicMemoryGraph(8, trajectory_weight=bad)


def test_duplicates_compared_on_the_observation_survive_embedding_noise():
    """With ``duplicate_key`` the test compares observations byte for byte, so a view seen again is merged even when
    its embedding differs (a refreshed or numerically noisy embedding), and distinct views are never merged."""
    rng = np.random.default_rng(5)
    obs = torch.from_numpy(rng.integers(0, 255, (6, 3, 4, 4)).astype(np.uint8))
    seq = obs[torch.tensor([0, 1, 2, 1, 3, 4, 1, 5, 0])]  # a walk that comes back to views 1 and 0
    n = len(seq)
    emb = seq.reshape(n, -1).float()[:, :D] / 255 + torch.from_numpy(rng.normal(0, 1e-3, (n, D)).astype(np.float32))
    td = lambda lo, hi: TensorDict(embedding=emb[lo:hi], observation=seq[lo:hi],  # noqa: E731
                                   episode=torch.zeros(hi - lo, dtype=torch.long), step=torch.arange(lo, hi),
                                   action=torch.arange(lo, hi), batch_size=[hi - lo])
    rb = make_rb(16, writer=DensityEvictionWriter(skip_duplicates=True, duplicate_key="observation"), r_max=0.0)
    out = torch.cat([rb.extend(td(0, 5)), rb.extend(td(5, n))])  # duplicates within a batch and across batches
    assert (out[[3, 6, 8]] == -1).all() and (out[[0, 1, 2, 4, 5, 7]] >= 0).all()
    g = rb.storage
    assert g.num_vertices == 6
    stored = g.vertex_data("observation", g.live_indices())
    assert len(torch.unique(stored.reshape(6, -1), dim=0)) == 6
    # the walk's steps through a duplicate keep their edges: 2 -> 1 (row 3 is view 1) -> 3, and 4 -> 1 -> 5
    src, dst, _, act = g.edge_list(kind="trajectory")
    edges = set(zip(src.tolist(), dst.tolist(), act.tolist()))
    o = out.tolist()
    assert {(o[2], o[1], 2), (o[1], o[4], 3), (o[5], o[1], 5), (o[1], o[7], 6)} <= edges
    noisy = make_rb(16, writer=DensityEvictionWriter(skip_duplicates=True), r_max=0.0)  # embeddings within eps
    noisy.extend(td(0, n))
    assert noisy.storage.num_vertices == n  # the noise hides every duplicate from the embedding test
    with pytest.raises(KeyError, match="'pixels'"):
        make_rb(4, writer=DensityEvictionWriter(skip_duplicates=True, duplicate_key="pixels")).extend(td(0, 2))
    with pytest.raises(ValueError, match="needs skip_duplicates"):
        DensityEvictionWriter(duplicate_key="observation")


def test_sampler_targets_paths_and_cache():
    rng = np.random.default_rng(4)
    for cap, apm in ((60, 2000), (60, 10)):  # cached all-pairs / few sources
        rb = make_rb(cap, sampler=GoalPairSampler(min_distance=0.3, all_pairs_max_vertices=apm, return_path=True))
        rb.extend(make_td(rng, 80))
        g = rb.storage
        s = rb.sample()
        start, goal = s["index"], s["goal_index"]
        assert (start != goal).all() and (s["target_length"] >= 0.3).all()
        dist, hops, _ = g.shortest_lengths_from(start)
        np.testing.assert_allclose(s["target_length"].numpy(), dist[np.arange(16), goal.numpy()].astype(np.float32))
        np.testing.assert_array_equal(s["target_hops"].numpy(), hops[np.arange(16), goal.numpy()])
        for q in range(16):
            p = s["path"][q][s["path"][q] >= 0].tolist()
            assert p[0] == start[q] and p[-1] == goal[q] and len(p) == s["target_hops"][q] + 1
            assert all(b in g.neighbors(a)[0].tolist() for a, b in zip(p[:-1], p[1:]))
        # the cache is refreshed when the edges change
        v = g.edge_version
        g.prune(torch.tensor(p[:-1]), torch.tensor(p[1:]), soft=False)
        assert g.edge_version > v
        s2 = rb.sample()
        d2, _, _ = g.shortest_lengths_from(s2["index"])
        np.testing.assert_allclose(s2["target_length"].numpy(), d2[np.arange(16), s2["goal_index"].numpy()]
                                   .astype(np.float32))
    empty = EpisodicMemoryGraph(4, r_max=0.0, trajectory_edges=False)
    empty.set([0, 1], make_td(rng, 2))
    with pytest.raises(RuntimeError, match="reachable"):
        GoalPairSampler().sample(empty, 4)


def test_sampler_distance_power_draws_pairs_by_length():
    """distance_power a draws a pair of length d in proportion to max(d, 1)^-a (all-pairs table and few sources)."""
    n = 30  # a chain 0 - 1 - ... - 29 of unit edges: n - d ordered pairs of length d each way
    g = EpisodicMemoryGraph(n, r_max=0.0, trajectory_edges=False)
    g.set(torch.arange(n), TensorDict(embedding=torch.zeros(n, 2), batch_size=[n]))
    g.add_edges(torch.arange(n - 1), torch.arange(1, n), torch.ones(n - 1), kind="user")
    g.add_edges(torch.arange(1, n), torch.arange(n - 1), torch.ones(n - 1), kind="user")
    d = np.arange(1, n)
    for apm in (2000, 0):
        counts = {}
        for a in (0.0, 1.0):
            s = GoalPairSampler(distance_power=a, all_pairs_max_vertices=apm, sources_per_batch=n)
            s._rng = torch.Generator().manual_seed(0)
            lengths = np.concatenate([s.sample(g, 4000)[1]["target_length"].numpy() for _ in range(5)])
            counts[a] = np.bincount(lengths.astype(int), minlength=n)[1:] / lengths.size
        expect = {0.0: (n - d) / (n - d).sum(), 1.0: (n - d) / d / ((n - d) / d).sum()}
        for a in (0.0, 1.0):
            np.testing.assert_allclose(counts[a][:5], expect[a][:5], atol=0.02)
        assert counts[1.0][:3].sum() > 2.5 * counts[0.0][:3].sum()  # short pairs much more often
    with pytest.raises(ValueError, match="distance_power must be finite and >= 0, got -1"):
        GoalPairSampler(distance_power=-1)


def test_dumps_loads_and_state_dict_round_trip(tmp_path):
    rng = np.random.default_rng(6)
    rb = make_rb(30, num_masks=2, fail_threshold=2)
    rb.extend(make_td(rng, 50))
    g = rb.storage
    src, dst, _, _ = g.edge_list()
    g.prune(src[:3], dst[:3])
    g.prune(src[:1], dst[:1])
    g.mark_visited(src[3:6], dst[3:6], mask_id=1)
    rb.dumps(tmp_path / "rb")
    rb2 = make_rb(30, num_masks=2, fail_threshold=2)
    rb2.loads(tmp_path / "rb")
    assert_same_graph(g, rb2.storage)
    assert rb2.storage.edge_version != 0 and rb2.writer._write_count == rb.writer._write_count
    rb3 = make_rb(30, num_masks=2, fail_threshold=2)
    rb3.load_state_dict(rb.state_dict())
    assert_same_graph(g, rb3.storage)
    # the restored graphs keep evolving exactly like the original
    more = make_td(rng, 20, episode=0, step0=50)
    for r in (rb, rb2, rb3):
        r.extend(more)
    assert_same_graph(rb.storage, rb2.storage)
    assert_same_graph(rb.storage, rb3.storage)
    check_invariants(rb2.storage)
    # loading into a graph of another shape is refused
    with pytest.raises(ValueError, match="max_degree"):
        make_rb(30, num_masks=2, max_degree=3).load_state_dict(rb.state_dict())


def test_plain_replay_buffer_composition():
    rng = np.random.default_rng(7)
    rb = ReplayBuffer(storage=EpisodicMemoryGraph(50, max_degree=6, r_max=0.7), writer=DensityEvictionWriter(),
                      sampler=GoalPairSampler(), batch_size=8)
    idx = rb.extend(make_td(rng, 70))
    assert idx.shape == (70,) and len(rb) == 50 and rb.storage.num_vertices == 50
    data, info = rb.sample(return_info=True)
    assert data.batch_size == (8,) and set(info) >= {"goal_index", "target_length", "target_hops", "index"}
    assert torch.equal(data["embedding"], rb.storage.vertex_data("embedding", info["index"]))
    # a TorchRL round-robin writer also works with the graph (set() links edges at the given slots)
    from torchrl.data import RoundRobinWriter

    rr = ReplayBuffer(storage=EpisodicMemoryGraph(20, max_degree=4, r_max=0.7), writer=RoundRobinWriter(),
                      batch_size=4)
    rr.extend(make_td(rng, 30))
    check_invariants(rr.storage)
    assert rr.storage.num_vertices == 20


def test_bad_input_leaves_graph_unchanged():
    rng = np.random.default_rng(8)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match=str(bad)):
            EpisodicMemoryGraph(bad)
    with pytest.raises(ValueError, match="r_min"):
        EpisodicMemoryGraph(5, r_min=2.0, r_max=1.0)
    with pytest.raises(ValueError, match="metric"):
        EpisodicMemoryGraph(5, metric="cosine")
    with pytest.raises(ValueError, match="p must"):
        DensityEvictionWriter(p=-1)
    rb = make_rb(20, fail_threshold=2)
    rb.extend(make_td(rng, 25))
    g = rb.storage
    before = graph_state(g)

    def unchanged():
        arrays, storage = before
        for k, v in arrays.items():
            np.testing.assert_array_equal(v, g._arrays[k], err_msg=k)
        assert (storage == g._storage).all()

    td = make_td(rng, 3)
    with pytest.raises(ValueError, match="width 5"):
        rb.extend(make_td(rng, 3, dim=5))
    with pytest.raises(TypeError, match="float64"):
        rb.extend(td.clone().set("embedding", td["embedding"].double()))
    with pytest.raises(TypeError, match="int64"):
        rb.extend(td.clone().set("embedding", td["embedding"].long()))
    for v in (math.nan, math.inf):
        t = td.clone()
        t["embedding"][1, 0] = v
        with pytest.raises(ValueError, match="NaN or inf"):
            rb.extend(t)
    live = g.live_indices().numpy()
    for w in (math.nan, math.inf, -1.0):
        with pytest.raises(ValueError, match="weight"):
            g.add_edges(live[:2], live[1:3], [0.5, w])
    with pytest.raises(IndexError, match="99"):
        g.add_edges([live[0]], [99], [0.5])
    with pytest.raises(IndexError, match="99"):
        g.prune([99], [live[0]])
    with pytest.raises(IndexError, match="-1"):
        g.neighbors(-1)
    with pytest.raises(ValueError, match="shape"):
        g.update_embeddings(live[:2], torch.zeros(3, D))
    with pytest.raises(ValueError, match="NaN"):
        g.update_embeddings(live[:1], torch.full((1, D), math.nan))
    with pytest.raises(ValueError, match="shape"):
        g.rebuild_metric_edges(torch.zeros(3, D))
    with pytest.raises(ValueError, match="mask_id"):
        g.mark_visited(live[:1], live[1:2], mask_id=4)
    with pytest.raises(ValueError, match="unknown priority"):
        g.plan(live[:1], live[1:2], "a*")
    unchanged()
    # evicted vertex: indices of removed slots are rejected
    g.remove_vertex(live[:1])
    with pytest.raises(IndexError, match="not a live vertex"):
        g.neighbors(live[0])
    with pytest.raises(IndexError, match="not a live vertex"):
        g.plan(live[:1], live[1:2], "dijkstra")
    with pytest.raises(IndexError, match="not a live vertex"):
        g.remove_vertex(live[:1])


# ---------------------------------------------------------------------------------------------- public read API
def small_graph(**kw):
    kw = {"max_degree": 2, "trajectory_degree": 1, "r_max": 1.5, "num_masks": 2, **kw}
    g = EpisodicMemoryGraph(6, **kw)
    x = torch.tensor([[0.0], [1.0], [2.0], [3.0]])
    g.set(torch.arange(4), TensorDict(embedding=x, observation=x * 10, episode=torch.zeros(4, dtype=torch.long),
                                      step=torch.arange(4), batch_size=[4]))
    return g


def test_vertex_data_keys_and_errors():
    empty = EpisodicMemoryGraph(3)
    assert empty.vertex_keys() == [] and not empty.has_vertex_key("embedding")
    with pytest.raises(RuntimeError, match="empty graph"):
        empty.vertex_data("embedding")
    g = small_graph()
    assert set(g.vertex_keys()) == {"embedding", "observation", "episode", "step"}
    assert g.has_vertex_key("observation") and not g.has_vertex_key("pixels")
    obs = g.vertex_data("observation")
    assert obs.shape == (6, 1) and obs is g._storage.get("observation")
    assert torch.equal(g.vertex_data("observation", torch.tensor([2, 0])), torch.tensor([[20.0], [0.0]]))
    assert torch.equal(g.vertex_data("observation", np.array([1])), torch.tensor([[10.0]]))
    assert g.vertex_data("observation", 3).item() == 30.0
    with pytest.raises(KeyError, match=r"pixels.*observation"):
        g.vertex_data("pixels")


def test_live_mask_is_live_and_counts():
    g = small_graph()
    m = g.live_mask()
    assert m.tolist() == [True] * 4 + [False] * 2
    m[0] = False  # a copy
    assert g.live_mask()[0]
    g.remove_vertex([1])
    assert g.is_live(torch.tensor([0, 1, 5])).tolist() == [True, False, False]
    assert g.is_live(np.array([[0, 2]])).shape == (1, 2) and bool(g.is_live(0)) and not bool(g.is_live(1))
    with pytest.raises(IndexError, match="6"):
        g.is_live([0, 6])
    with pytest.raises(IndexError, match="-1"):
        g.is_live(-1)
    assert g.live_indices().tolist() == [0, 2, 3] and g.num_vertices == 3


def test_vertex_version_bumps():
    rng = np.random.default_rng(0)
    g = small_graph()
    seen = [g.vertex_version]

    def bumped():
        assert g.vertex_version > seen[-1]
        seen.append(g.vertex_version)

    ev = g.edge_version
    g.prune([0], [1])
    g.add_edges([0], [2], [0.5])
    g.mark_visited([1], [2])
    g.rebuild_metric_edges()
    assert g.vertex_version == seen[-1] and g.edge_version > ev  # edges only
    g.set([4], TensorDict(embedding=torch.tensor([[4.0]]), observation=torch.tensor([[40.0]]),
                          episode=torch.zeros(1, dtype=torch.long), step=torch.tensor([4]), batch_size=[1]))
    bumped()
    g.remove_vertex([4])
    bumped()
    g.update_embeddings([0], torch.tensor([[0.5]]))
    bumped()
    g.rebuild_metric_edges(torch.tensor([[0.0], [1.0], [2.0], [3.0]]))
    bumped()
    g.load_state_dict(g.state_dict())
    bumped()
    rb = make_rb(20)
    v = rb.storage.vertex_version
    rb.extend(make_td(rng, 30))  # writer inserts (with evictions)
    assert rb.storage.vertex_version > v
    v = rb.storage.vertex_version
    rb.add(make_td(rng, 1)[0])
    assert rb.storage.vertex_version > v
    b = make_rb(20)
    v = b.storage.vertex_version
    b.storage.bulk_load(make_td(rng, 5))
    assert b.storage.vertex_version > v
    nov = make_rb(20, writer=NoveltyWriter(0.5))
    nov.extend(make_td(rng, 3))
    v = nov.storage.vertex_version
    again = nov.storage.vertex_data("embedding", nov.storage.live_indices()[:1]).clone()
    assert (nov.extend(TensorDict(embedding=again, batch_size=[1])) == -1).all()
    assert nov.storage.vertex_version == v  # nothing novel: nothing written


def test_num_edges_edge_list_kinds():
    from uvpn_rl.graph import KIND_METRIC, KIND_TRAJECTORY, KIND_USER

    assert (KIND_METRIC, KIND_TRAJECTORY, KIND_USER) == (0, 1, 2)
    g = small_graph(fail_threshold=1)
    nbr, kind = g._arrays["nbr"], g._arrays["kind"]
    assert g.num_edges() == int((nbr >= 0).sum()) == 9  # 6 metric (a path of 4) + 3 trajectory
    assert g.num_edges(kind="metric") == 6 and g.num_edges(kind="trajectory") == 3 and g.num_edges(kind="user") == 0
    g.prune([0], [1], soft=True)  # disabled (threshold 1): the metric and the trajectory edge 0 -> 1
    assert g.num_edges() == 9 and g.num_edges(include_disabled=False) == 7
    assert g.num_edges(include_disabled=False, kind="trajectory") == 2
    s, d, w, a = g.edge_list()
    assert s.numel() == 7 and not ((s == 0) & (d == 1)).any()
    s, d, w, a, k = g.edge_list(include_disabled=True, return_kind=True)
    m = nbr >= 0
    assert torch.equal(k, torch.from_numpy(kind[m])) and k.dtype == torch.int8 and s.numel() == 9
    s, d, w, a, k = g.edge_list(kind="trajectory", return_kind=True)
    assert (k == KIND_TRAJECTORY).all() and sorted(zip(s.tolist(), d.tolist())) == [(1, 2), (2, 3)]
    with pytest.raises(ValueError, match="kind 'wall'"):
        g.edge_list(kind="wall")
    with pytest.raises(ValueError, match="kind"):
        g.num_edges(kind="wall")


def test_edge_usable_matches_the_arrays():
    g = small_graph(fail_threshold=1, trajectory_edges=False)
    u, v = np.array([0, 1, 1, 0, 2, 5]), np.array([1, 0, 2, 2, 3, 0])
    assert g.edge_usable(u, v).tolist() == [True, True, True, False, True, False]
    g.prune([1], [0], soft=True)
    g.mark_visited([1], [2], mask_id=1)
    assert g.edge_usable(u, v).tolist() == [True, False, True, False, True, False]
    assert g.edge_usable(torch.from_numpy(u), torch.from_numpy(v), mask_id=1).tolist() == [
        True, False, False, False, True, False]
    assert g.edge_usable(u, v, mask_id=0).tolist() == g.edge_usable(u, v).tolist()
    a = g._arrays  # the reference expression it replaces
    for mid in (None, 1):
        usable = (a["nbr"][u] == v[:, None]) & ~a["dis"][u] & np.isfinite(a["wgt"][u])
        if mid is not None:
            usable &= ~a["visited"][mid][u]
        np.testing.assert_array_equal(g.edge_usable(u, v, mask_id=mid), usable.any(-1))
    with pytest.raises(IndexError, match="6"):
        g.edge_usable([0], [6])
    with pytest.raises(ValueError, match="mask_id 2"):
        g.edge_usable([0], [1], mask_id=2)
    with pytest.raises(ValueError, match="same length"):
        g.edge_usable([0, 1], [1])


def test_edge_action_reads_the_walked_action():
    g = small_graph(fail_threshold=1, trajectory_edges=False)  # metric edges along the path 0 - 1 - 2 - 3
    g.add_edges([0, 1], [1, 2], [1.0, 1.0], action=[4, 6], kind="trajectory")  # walked 0 -> 1 (4), 1 -> 2 (6)
    g.add_edges([2], [3], [1.0], kind="trajectory")  # proposed, never walked: no action
    u, v = np.array([0, 1, 2, 1, 0]), np.array([1, 2, 3, 0, 2])
    assert g.edge_action(u, v).tolist() == [4, 6, -1, -1, -1]  # 1 -> 0 and 2 -> 3: metric / unwalked
    g.mark_visited([1], [2], mask_id=1)
    assert g.edge_action(u, v, mask_id=1).tolist() == [4, -1, -1, -1, -1]
    assert g.edge_action(torch.from_numpy(u), torch.from_numpy(v), mask_id=0).tolist() == [4, 6, -1, -1, -1]
    g.prune([0], [1], soft=True)  # disabled: its action is no longer offered
    assert g.edge_action(u, v).tolist() == [-1, 6, -1, -1, -1]
    with pytest.raises(IndexError, match="6"):
        g.edge_action([0], [6])
    with pytest.raises(ValueError, match="mask_id 2"):
        g.edge_action([0], [1], mask_id=2)
    with pytest.raises(ValueError, match="same length"):
        g.edge_action([0, 1], [1])


def test_set_num_masks():
    g = small_graph()
    g.mark_visited([0], [1], mask_id=1)
    g.set_num_masks(5)
    assert g.num_masks == 5 and g._arrays["visited"].shape == (5, 6, 3) and not g._arrays["visited"].any()
    g.mark_visited([0], [1], mask_id=4)
    assert not g.edge_usable([0], [1], mask_id=4)[0] and g.edge_usable([0], [1], mask_id=3)[0]
    sd = g.state_dict()
    assert sd["graph_meta"]["num_masks"] == 5 and sd["graph"]["visited"].shape[0] == 5
    other = small_graph()
    with pytest.raises(ValueError, match="num_masks=5.*set_num_masks"):
        other.load_state_dict(sd)
    other.set_num_masks(5)
    other.load_state_dict(sd)
    assert other._arrays["visited"][4, 0].any()
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match=f"n={bad!r}"):
            g.set_num_masks(bad)
    g._empty()  # emptying keeps the mask count
    assert g._arrays["visited"].shape[0] == 5


def test_embed_vertices_equals_the_chunked_expression():
    rng = np.random.default_rng(3)
    rb = make_rb(40)
    rb.extend(make_td(rng, 35))
    g = rb.storage
    lin = torch.nn.Linear(D, 3)
    obs = g.vertex_data("observation")
    # (both under no_grad; the 5 never-written slots hold uninitialised memory, NaN included: equal_nan)
    for cs in (4096, 7, 1):
        with torch.no_grad():
            want = torch.cat([lin(obs[i:i + cs]) for i in range(0, obs.shape[0], cs)])
        got = g.embed_vertices(lin, "observation", chunk_size=cs)
        torch.testing.assert_close(got, want, rtol=0, atol=1e-6, equal_nan=True)  # dead slots: any bits
        assert not got.requires_grad
    live = g.live_indices()
    sub = obs[live]
    with torch.no_grad():
        want = torch.cat([lin(sub[i:i + 4]) for i in range(0, sub.shape[0], 4)])
    torch.testing.assert_close(g.embed_vertices(lin, "observation", chunk_size=4, index=live), want, rtol=0, atol=1e-6)
    assert g.embed_vertices(lin, "observation", index=torch.zeros(0, dtype=torch.long)).shape == (0, 3)
    with pytest.raises(ValueError, match="chunk_size"):
        g.embed_vertices(lin, "observation", chunk_size=0)
    with pytest.raises(KeyError, match="pixels"):
        g.embed_vertices(lin, "pixels")


def test_writer_and_sampler_json_state(tmp_path):
    import json

    w = DensityEvictionWriter(p=3.0, r_min=0.1)
    s = GoalPairSampler(min_distance=0.2, sources_per_batch=3, return_path=True)
    rb = make_rb(20, writer=w, sampler=s)
    rb.extend(make_td(np.random.default_rng(0), 25))
    w.dumps(tmp_path)
    s.dumps(tmp_path)
    assert json.loads((tmp_path / "writer.json").read_text()) == {
        "_cursor": w._cursor, "_write_count": w._write_count, "p": 3.0, "r_min": 0.1}
    assert json.loads((tmp_path / "sampler.json").read_text()) == {
        "min_distance": 0.2, "sources_per_batch": 3, "all_pairs_max_vertices": 2000, "return_path": True,
        "include_self": False, "distance_power": 0.0}
    w2, s2 = DensityEvictionWriter(p=3.0), GoalPairSampler()
    w2.loads(tmp_path)
    s2.loads(tmp_path)
    assert (w2._cursor, w2._write_count) == (w._cursor, w._write_count) and s2.state_dict() == s.state_dict()


# ------------------------------------------------------------------------------------- persistent edge knowledge
def _strip_graph(**kw):
    from torchrl.data import TensorDictReplayBuffer

    g = EpisodicMemoryGraph(60, max_degree=4, r_max=0.35, **kw)
    rb = TensorDictReplayBuffer(storage=g, writer=DensityEvictionWriter(), batch_size=4)
    x = torch.linspace(0, 1, 11)
    pts = torch.stack(torch.meshgrid(x, x[:3], indexing="ij"), -1).reshape(-1, 2)
    rb.extend(TensorDict(observation=pts, embedding=pts.float(), batch_size=[len(pts)]))
    src, dst, _, _ = g.edge_list(kind="metric")
    return g, rb, int(src[0]), int(dst[0])


def _usable(g, u, v):
    return bool(g.edge_usable(np.array([u]), np.array([v]))[0])


def test_pruned_edges_stay_pruned_through_rebuild_and_dumps(tmp_path):
    g, _, u, v = _strip_graph()
    ids = g.vertex_ids([u, v])
    assert (ids >= 0).all() and g.vertex_ids().unique().numel() == g.num_vertices + 1  # ids unique (+ the -1)
    g.prune(u, v)
    assert not _usable(g, u, v) and g.pruned_events == 1 and g.edge_record(u, v) == (1, 0)
    g.rebuild_metric_edges()
    assert not _usable(g, u, v)  # a rebuild never brings a failed edge back
    g.dumps(tmp_path / "g")
    g2 = EpisodicMemoryGraph(60, max_degree=4, r_max=0.35)
    g2.loads(tmp_path / "g")
    g2.rebuild_metric_edges()
    assert not _usable(g2, u, v) and g2.num_blocked_pairs == 1 and torch.equal(g2.vertex_ids([u, v]), ids)
    g3 = EpisodicMemoryGraph(60, max_degree=4, r_max=0.35)
    g3.load_state_dict(g.state_dict())
    g3.rebuild_metric_edges()
    assert not _usable(g3, u, v)
    # a success (here reported by id, as collector workers do) restores it for good
    assert g.report_traversals(ids[:1], ids[1:], success=True) == 1
    g.rebuild_metric_edges()
    assert _usable(g, u, v) and g.restored_events == 1 and g.num_blocked_pairs == 0
    # without persistent pruning a rebuild relinks the pair (the old behaviour)
    h, _, u2, v2 = _strip_graph(persistent_pruning=False)
    h.prune(u2, v2)
    h.rebuild_metric_edges()
    assert _usable(h, u2, v2)


def test_walks_restore_failed_pairs_only_and_exact_vertices_name_bad_input():
    """A walk (one env step from a vertex's exact observation to another's) is a traversal that succeeded: a pair
    blocked by the planner's failures comes back, a pair without failures is left alone (no record is made)."""
    g, _, u, v = _strip_graph(fail_threshold=2)
    obs = g.vertex_data("observation", torch.tensor([u, v]))
    far = torch.tensor([[9.0, 9.0]])
    assert g.exact_vertices("observation", torch.cat([obs, far])).tolist() == [u, v, -1]
    assert g.exact_vertices("no_such_key", far).tolist() == [-1]
    with pytest.raises(ValueError, match=r"float64.*cannot match the stored torch.float32"):
        g.exact_vertices("observation", far.double())
    assert not g.has_failures()
    ids = g.vertex_ids([u, v])
    assert g.report_walks(ids[:1], ids[1:]) == 0 and len(g.records) == 0  # nothing failed: nothing changes
    g.prune(u, v)
    g.prune(u, v)
    assert not _usable(g, u, v) and g.num_blocked_pairs == 1 and g.has_failures()
    g.rebuild_metric_edges()
    assert not _usable(g, u, v)
    edges = g.num_edges()
    assert g.report_walks(ids[:1], ids[1:]) == 1
    assert _usable(g, u, v) and g.num_blocked_pairs == 0 and g.restored_events == 1 and g.num_edges() == edges
    g.rebuild_metric_edges()
    assert _usable(g, u, v) and not g.has_failures()
    # one failure of two (not yet blocked) is reset by a walk too; unknown ids and self-walks are ignored
    g.prune(u, v)
    assert g.edge_record(u, v) == (1, 1)
    assert g.report_walks(torch.tensor([int(ids[0]), 10_000, int(ids[1])]), torch.tensor([int(ids[1]), int(ids[1]),
                                                                                          int(ids[1])])) == 1
    assert g.edge_record(u, v) == (0, 2) and not g.has_failures()


def test_soft_records_and_eviction_forgets():
    g, rb, u, v = _strip_graph(fail_threshold=2)
    g.prune(u, v)
    g.rebuild_metric_edges()
    assert _usable(g, u, v) and g.num_blocked_pairs == 0  # one failure of two: still usable
    g.prune(u, v)
    assert not _usable(g, u, v) and g.num_blocked_pairs == 1
    g.rebuild_metric_edges()
    nb, _, _, _ = g.neighbors(u, include_disabled=True)
    assert v in nb.tolist() and not _usable(g, u, v)  # soft mode: relinked, but disabled
    vid_v = int(g.vertex_ids([v]))
    g.remove_vertex(v)
    assert g.num_blocked_pairs == 0 and int(g.slots_of([vid_v])) == -1  # evicting a vertex forgets its records
    # a new vertex in the freed slot gets a new id: no inherited records
    rb.extend(TensorDict(observation=torch.tensor([[0.5, 0.5]]), embedding=torch.tensor([[0.5, 0.5]]),
                         batch_size=[1]))
    assert int(g.vertex_ids().max()) > vid_v


def test_snapshot_round_trip_plans_the_same():
    g, _, u, v = _strip_graph()
    g.prune(u, v)
    c = EpisodicMemoryGraph(60, max_degree=4, r_max=0.35, num_masks=3)
    c.load_snapshot(g.snapshot_arrays(), {k: g.vertex_data(k) for k in ("observation", "embedding")})
    assert c.num_vertices == g.num_vertices and not _usable(c, u, v)
    assert torch.equal(c.vertex_ids(), g.vertex_ids())
    live = g.live_indices()
    a, b = g.plan(live[:5], live[-5:]), c.plan(live[:5], live[-5:])
    assert torch.equal(a["path_length"], b["path_length"])


# ------------------------------------------------------------------------------ TorchRL semantics with evicted slots
def _half_removed(sampler, cap=20, batch_size=10):
    from torchrl.data import RandomSampler  # noqa: F401  (samplers are passed in)

    rb = TensorDictReplayBuffer(storage=EpisodicMemoryGraph(cap, max_degree=4, r_max=0.6),
                                writer=DensityEvictionWriter(), sampler=sampler, batch_size=batch_size)
    rb.extend(make_td(np.random.default_rng(11), cap))
    rb.storage.remove_vertex(torch.arange(0, cap, 2))  # 10 of 20 removed: holes below the high-water mark
    return rb


def test_len_and_contains_count_live_vertices_only():
    from torchrl.data import RandomSampler

    rb = _half_removed(RandomSampler())
    g = rb.storage
    assert len(rb) == len(g) == g.num_vertices == 10
    assert g._len == 20  # TorchRL's internal high-water mark: its reads still reach every written slot
    assert not any(g.contains(i) for i in range(0, 20, 2)) and all(g.contains(i) for i in range(1, 20, 2))
    assert not g.contains(20) and not g.contains(-2) and g.contains(-1)  # -1 is slot 19, as storage[-1]
    got = g.contains(torch.tensor([0, 1, 2, 3, 25]))
    assert got.dtype == torch.bool and got.tolist() == [False, True, False, True, False]
    assert g.contains(np.array([[1, 2]])).tolist() == [[True, False]]
    with pytest.raises(TypeError, match="contains"):
        g.contains(1.5)
    # TorchRL's own reads (sliced by _len) keep working: the highest live slot, a slice, shape, iteration
    assert torch.equal(g[19]["embedding"], g.vertex_data("embedding", [19])[0])
    assert g.get(slice(None)).shape == (20,) and g.shape == (20,)
    assert [int(td["step"]) for td in g] == list(range(1, 20, 2))
    # a TorchRL writer that derives _len from len(storage) cannot cut live vertices off the reads
    g._len = len(g)
    assert g._len == 20
    assert torch.equal(g[19]["embedding"], g.vertex_data("embedding", [19])[0])
    # state_dict / dumps keep the high-water mark
    g2 = EpisodicMemoryGraph(20, max_degree=4, r_max=0.6)
    g2.load_state_dict(g.state_dict())
    assert g2._len == 20 and len(g2) == 10 and not g2.contains(0) and g2.contains(19)
    g.remove_vertex(g.live_indices())
    assert len(rb) == 0
    with pytest.raises(RuntimeError, match="empty storage"):
        rb.sample()
    rb.empty()
    assert len(rb) == 0 and g._len == 0


def test_random_and_live_without_replacement_samplers_draw_no_dead_slot():
    from torchrl.data import RandomSampler

    from uvpn_rl.graph.storage import LiveSamplerWithoutReplacement

    for sampler in (RandomSampler(), LiveSamplerWithoutReplacement(), LiveSamplerWithoutReplacement(shuffle=False)):
        rb = _half_removed(sampler)
        g = rb.storage
        drawn = torch.cat([rb.sample(return_info=True)[1]["index"] for _ in range(200)])
        assert drawn.numel() == 2000
        assert int((~g.is_live(drawn)).sum()) == 0, type(sampler).__name__
        assert set(drawn.tolist()) == set(g.live_indices().tolist())
        if isinstance(sampler, LiveSamplerWithoutReplacement):  # each epoch (10 live) draws each vertex once
            for e in range(0, 2000, 10):
                assert sorted(drawn[e:e + 10].tolist()) == g.live_indices().tolist()
    # a change of the live set starts a new epoch over the new live slots
    rb = _half_removed(LiveSamplerWithoutReplacement(), batch_size=3)
    rb.sample()
    rb.storage.remove_vertex([1, 3])
    drawn = torch.cat([rb.sample(return_info=True)[1]["index"] for _ in range(20)])
    assert int((~rb.storage.is_live(drawn)).sum()) == 0
    with pytest.raises(ValueError, match="live vertices"):
        _half_removed(LiveSamplerWithoutReplacement(drop_last=True), batch_size=11).sample()


def test_stock_samplers_that_cannot_skip_evicted_slots_raise():
    from torchrl.data import RandomSampler, SamplerWithoutReplacement
    from torchrl.data.replay_buffers.samplers import ConsumingSampler, SliceSampler

    for sampler in (SamplerWithoutReplacement(), ConsumingSampler(), SliceSampler(num_slices=2)):
        with pytest.raises(TypeError, match=f"{type(sampler).__name__} is not supported on an EpisodicMemoryGraph"
                                            ".*LiveSamplerWithoutReplacement"):
            _half_removed(sampler)
    # swapped in later: refused at the next read
    rb = _half_removed(RandomSampler())
    rb.set_sampler(SamplerWithoutReplacement())
    with pytest.raises(TypeError, match="SamplerWithoutReplacement is not supported"):
        rb.sample()


def test_memory_applies_walks_after_reports_latest_in_time_wins():
    """``Memory.apply_reports``: a collected step between two vertices' exact observations restores their pair,
    unless a failure of that pair was reported later in the batch (and the other way round)."""
    from torchrl.data import LazyTensorStorage

    from uvpn_rl.trainers.memory import Memory

    def batch(walk_t, fail_t, ids):
        # one env, 3 steps: the walk u -> v at step walk_t (elsewhere: stays at a far place), a failure at fail_t
        o, nx = torch.full((1, 3, 2), 9.0), torch.full((1, 3, 2), 9.0)
        o[0, walk_t], nx[0, walk_t] = obs[0], obs[1]
        fs, fd = torch.full((1, 3, 1), -1), torch.full((1, 3, 1), -1)
        fs[0, fail_t], fd[0, fail_t] = ids[0], ids[1]
        return TensorDict({"observation": o, ("next", "observation"): nx,
                           ("graph_report", "failed_src"): fs, ("graph_report", "failed_dst"): fd,
                           ("graph_report", "reached_src"): torch.full((1, 3, 1), -1),
                           ("graph_report", "reached_dst"): torch.full((1, 3, 1), -1)}, batch_size=[1, 3])

    for restore in (True, False):
        g, rb, u, v = _strip_graph(fail_threshold=1)
        obs = g.vertex_data("observation", torch.tensor([u, v]))
        ids = g.vertex_ids([u, v])
        mem = Memory(rb, TensorDictReplayBuffer(storage=LazyTensorStorage(8)), GoalPairSampler(return_path=True),
                     restore_walked=restore)
        out = mem.apply_reports(batch(walk_t=0, fail_t=2, ids=ids))  # walked, then failed: blocked
        assert out == {"reports_failed": 1, "reports_reached": 0, "walks_restored": 0}
        assert not _usable(g, u, v) and g.num_blocked_pairs == 1
        out = mem.apply_reports(batch(walk_t=2, fail_t=0, ids=ids))  # failed, then walked: restored
        assert out["walks_restored"] == int(restore) and g.num_blocked_pairs == int(not restore)
        g.rebuild_metric_edges()
        assert _usable(g, u, v) is restore


def test_shortcut_filter_unlinks_short_circuits_and_keeps_the_local_edges():
    """A metric that is right but for a few pairs of far places it puts close (wormholes): the graph's shortest
    paths run through them; the shortcut filter unlinks them and keeps the local edges and the path lengths."""
    rng = np.random.default_rng(0)
    n = 300
    xy = torch.from_numpy(rng.uniform(0, 5, (n, 2))).float()  # places about 0.3 apart, as a run's vertices
    xy[0], xy[1] = torch.tensor([0.0, 0.0]), torch.tensor([5.0, 5.0])
    emb = torch.cat([xy, torch.arange(n, dtype=torch.float32)[:, None]], 1)  # [x, y, vertex id]
    worm = set()
    while len(worm) < 12:
        i, j = (int(x) for x in rng.integers(0, n, 2))
        if float((xy[i] - xy[j]).norm()) > 2.5:
            worm |= {(i, j), (j, i)}
    wi, wj = torch.tensor([p[0] for p in worm]), torch.tensor([p[1] for p in worm])

    def metric(a, b):  # Euclidean on the places, 0.25 for the wormhole pairs
        d = torch.cdist(a[:, :2].double(), b[:, :2].double()).to(a.dtype)
        ia, ib = a[:, 2].round().long(), b[:, 2].round().long()
        hit = ((ia[:, None, None] == wi) & (ib[None, :, None] == wj)).any(-1)
        return torch.where(hit, torch.full_like(d, 0.25), d)

    far_corner = {}
    for jac in (0.0, 0.2):
        g = EpisodicMemoryGraph(n, max_degree=16, r_max=1.5, metric=metric, trajectory_edges=False,
                                shortcut_jaccard=jac)
        rb = TensorDictReplayBuffer(storage=g, writer=DensityEvictionWriter(), batch_size=4)
        rb.extend(TensorDict(embedding=emb, observation=emb.clone(), batch_size=[n]))
        g.rebuild_metric_edges()
        check_invariants(g)
        ids = g.vertex_data("embedding")[:, 2].round().long()
        src, dst, _, _ = g.edge_list(kind="metric")
        length = (xy[ids[src]] - xy[ids[dst]]).norm(dim=-1)
        worm_edges, local_edges = int((length > 2.5).sum()), int((length < 1.0).sum())
        slot = {int(v): s for s, v in enumerate(ids.tolist())}
        dist, _, _ = g.shortest_lengths_from([slot[0]])
        far_corner[jac] = (worm_edges, local_edges, float(dist[0, slot[1]]), g.shortcuts_filtered)
    euclid = float((xy[0] - xy[1]).norm())
    (w0, l0, d0, f0), (w1, l1, d1, f1) = far_corner[0.0], far_corner[0.2]
    print(f"\n[shortcut filter] wormhole edges {w0} -> {w1}, local edges {l0} -> {l1} ({f1} unlinked); "
          f"corner-to-corner path {d0:.2f} -> {d1:.2f} (straight line {euclid:.2f})")
    assert w0 >= 12 and f0 == 0 and d0 < 0.7 * euclid  # the short circuits carry the paths
    assert w1 == 0 and l1 >= 0.85 * l0  # the local edges unlinked are the longest, whose neighbourhoods overlap least
    assert euclid <= d1 <= 1.1 * euclid
    with pytest.raises(ValueError, match=r"shortcut_jaccard must be a number in \[0, 1\), got 1.5"):
        EpisodicMemoryGraph(4, shortcut_jaccard=1.5)
    with pytest.raises(ValueError, match="passes must be an int >= 1, got 0"):
        g.filter_shortcuts(0.2, passes=0)


def _graph_state(g):
    """Everything the graph stores: its arrays, counters and (when initialized) every vertex entry."""
    state = {k: v.copy() for k, v in g.edge_arrays().items()}
    state["counters"] = np.array([g.high_water_mark, len(g), g.edge_version, g.vertex_version, g.next_vertex_id])
    if g.initialized:
        state.update({("v", k): g.vertex_data(k).clone().numpy() for k in g.vertex_keys()})
    return state


def _same_state(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("bad, what", [
    (lambda n: torch.rand(n, 2), r"float32"),  # a continuous action: was rounded, column 0 kept as the edge action
    (lambda n: torch.rand(n), r"float32"),
    (lambda n: torch.ones(n, dtype=torch.bool), r"torch\.bool"),  # a bool index
    (lambda n: torch.ones(n, 3, dtype=torch.long), r"not one-hot"),  # several 1s per row
    (lambda n: torch.zeros(n, 3, dtype=torch.long), r"not one-hot"),  # no 1
    (lambda n: 2 * torch.eye(3, dtype=torch.long)[torch.arange(n) % 3], r"not one-hot"),  # a 2, not a 1
    (lambda n: torch.zeros(n, 2, 2, dtype=torch.long), r"int64"),  # no index, no one-hot
])
def test_bad_actions_raise_naming_key_shape_dtype_and_store_nothing(bad, what):
    n = 6
    rb = make_rb()
    rb.extend(make_td(np.random.default_rng(0), 10))
    g = rb.storage
    before = _graph_state(g)
    data = make_td(np.random.default_rng(1), n, episode=1)
    data["action"] = bad(n)
    for store, rows in ((rb.extend, n), (lambda d: rb.add(d[0]), 1), (lambda d: g.set(torch.arange(n) + 20, d), n),
                        (g.bulk_load, n)):
        shape = [rows, *data["action"].shape[1:]]
        with pytest.raises(ValueError, match=rf"action 'action' of shape {re.escape(str(shape))} and dtype "
                                             rf"{re.escape(str(data['action'].dtype))}") as err:
            store(data)
        assert re.search(what, str(err.value))
        assert _same_state(_graph_state(g), before)
    # nothing written on a fresh graph either: it stays uninitialized
    fresh = EpisodicMemoryGraph(20, max_degree=4)
    with pytest.raises(ValueError, match="action 'action'"):
        fresh.bulk_load(data)
    with pytest.raises(ValueError, match="action 'action'"):
        TensorDictReplayBuffer(storage=fresh, writer=DensityEvictionWriter()).extend(data)
    assert not fresh.initialized and len(fresh) == 0 and fresh.next_vertex_id == 0


@pytest.mark.parametrize("encode", [
    lambda a: a[:, None],  # an index [N, 1]
    lambda a: torch.nn.functional.one_hot(a, 5),  # TorchRL's OneHot spec: int64 [N, num_actions]
    lambda a: torch.nn.functional.one_hot(a, 5).bool(),
])
def test_index_column_and_one_hot_actions_store_the_same_edges_as_an_index(encode):
    ref = make_rb(trajectory_edges=True)
    got = make_rb(trajectory_edges=True)
    for b in range(3):
        data = make_td(np.random.default_rng(b), 20, episode=b)
        ref.extend(data)
        data["action"] = encode(data["action"])
        got.extend(data)
    ga, ra = got.storage.edge_arrays(), ref.storage.edge_arrays()
    assert ga.keys() == ra.keys() and all(np.array_equal(ga[k], ra[k]) for k in ga)
    assert got.storage.num_edges(kind="trajectory") > 0
    # the vertex data keeps the action as given; the edges and the graph's checks read its index
    assert torch.equal(got.storage.vertex_data("action"), encode(ref.storage.vertex_data("action")))
    assert check_invariants_msgs(got.storage) == []
    bulk_ref, bulk = EpisodicMemoryGraph(40, max_degree=5), EpisodicMemoryGraph(40, max_degree=5)
    data = make_td(np.random.default_rng(7), 30)
    bulk_ref.bulk_load(data)
    data["action"] = encode(data["action"])
    bulk.bulk_load(data)
    assert np.array_equal(bulk.edge_arrays()["vert_action"], bulk_ref.edge_arrays()["vert_action"])


def test_graph_package_interface_and_old_import_paths():
    import uvpn_rl.graph as graph
    import uvpn_rl.graph.storage as storage

    assert storage.LiveSamplerWithoutReplacement is graph.LiveSamplerWithoutReplacement
    for name in graph.__all__:
        assert getattr(graph, name) is not None
    rb = make_rb()
    rb.extend(make_td(np.random.default_rng(0), 10))
    g = rb.storage
    assert g.high_water_mark == g._len == 10 and g.next_vertex_id == 10
    with pytest.raises(TypeError):
        g.edge_arrays()["nbr"] = None  # a read-only view of the graph's own arrays
    assert g.edge_arrays()["nbr"] is g._arrays["nbr"]
    assert dict(g.trajectory_index()) == {(0, s): s for s in range(10)}
    with pytest.raises(IndexError, match="start 10 is not a live vertex"):
        g.check_live(np.array([0, 10]), "start")


@pytest.fixture(scope="module")
def graph_dump(tmp_path_factory):
    """The files of a dumped graph (pruned edges, records): name -> bytes."""
    rb = make_rb(30, fail_threshold=2)
    rb.extend(make_td(np.random.default_rng(3), 50))
    src, dst, _, _ = rb.storage.edge_list()
    rb.storage.prune(src[:3], dst[:3])
    path = tmp_path_factory.mktemp("dump") / "g"
    rb.storage.dumps(path)
    return {p.name: p.read_bytes() for p in path.iterdir()}


def _mutate_npz(raw: bytes, data) -> bytes:
    import io

    with np.load(io.BytesIO(raw)) as z:
        arrays = {k: z[k].copy() for k in z.files}
    key = data.draw(st.sampled_from(sorted(arrays)))
    a = arrays[key]
    how = data.draw(st.sampled_from(["value", "shape", "dtype", "drop"]))
    if how == "value" and a.size:
        flat = a.reshape(-1)
        i = data.draw(st.integers(0, flat.size - 1))
        if a.dtype.kind in "iu":  # a value the array's integer type holds (10**9 becomes int8's 127)
            info = np.iinfo(a.dtype)
            flat[i] = min(max(data.draw(st.sampled_from([-7, -1, 1, 29, 30, 10**9])), info.min), info.max)
        else:
            flat[i] = data.draw(st.sampled_from([np.nan, np.inf, -1.0, 1e12])) if a.dtype.kind == "f" else not flat[i]
    elif how == "shape":
        arrays[key] = a.reshape(-1)[: data.draw(st.integers(0, a.size))]
    elif how == "dtype":
        arrays[key] = a.astype(data.draw(st.sampled_from([np.float16, np.int8, np.bool_])))
    else:
        del arrays[key]
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_fuzzed_graph_snapshots_load_or_fail_naming_the_directory(tmp_path_factory, graph_dump, data):
    """A mutated snapshot either loads into a graph that passes every invariant, or raises one ValueError naming
    the directory and leaves the graph that tried to load it as it was."""
    import json
    import time

    files = dict(graph_dump)
    name = data.draw(st.sampled_from(sorted(files)))
    kind = data.draw(st.sampled_from(["truncate", "flip", "splice", "json", "npz", "missing"]))
    raw = bytearray(files[name])
    if kind == "json" and name.endswith(".json"):
        obj = json.loads(raw)
        key = data.draw(st.sampled_from(sorted(obj)))
        obj[key] = data.draw(st.sampled_from([None, "x", -1, 10**12, 3.5, [1, 2]]))
        raw = bytearray(json.dumps(obj).encode())
    elif kind == "npz" and name.endswith(".npz"):
        raw = bytearray(_mutate_npz(bytes(raw), data))
    elif kind == "missing":
        raw = None
    else:
        raw = mutate_bytes(bytes(raw), data, kind if kind in BYTE_MUTATIONS else "splice", max_insert=32)
    path = tmp_path_factory.mktemp("fuzz") / "g"
    path.mkdir()
    for k, v in files.items():
        if k != name or raw is not None:
            (path / k).write_bytes(bytes(raw) if k == name else v)
    rb = make_rb(30, fail_threshold=2)  # a graph already holding other vertices
    rb.extend(make_td(np.random.default_rng(4), 40))
    g = rb.storage
    before = ({k: v.copy() for k, v in g._arrays.items()}, g._storage.clone(), len(g))
    t0 = time.perf_counter()
    try:
        g.loads(path)
    except ValueError as e:
        assert str(path) in str(e) and "\n" not in str(e), e
        for k, v in before[0].items():
            np.testing.assert_array_equal(g._arrays[k], v, err_msg=k)
        assert (g._storage == before[1]).all() and len(g) == before[2]
    else:
        assert check_invariants_msgs(g) == []
    assert time.perf_counter() - t0 < 5


@settings(max_examples=200, deadline=None)
@given(state=st.dictionaries(st.sampled_from(["min_distance", "sources_per_batch", "all_pairs_max_vertices",
                                              "return_path", "include_self", "distance_power", "_cache", "x"]),
                             st.one_of(st.none(), st.booleans(), st.integers(-3, 10**6), st.text(max_size=3),
                                       st.floats(allow_nan=True, allow_infinity=True))))
def test_sampler_state_loads_or_fails_naming_the_key(state):
    sampler = GoalPairSampler(min_distance=0.5, sources_per_batch=4)
    before = sampler.state_dict()
    try:
        sampler.load_state_dict(state)
    except ValueError as e:
        assert sampler.state_dict() == before and any(repr(k) in str(e) for k in state), e
    else:
        after = sampler.state_dict()
        assert after["sources_per_batch"] >= 1 and math.isfinite(after["min_distance"])
        assert all(after[k] == before[k] for k in before if k not in state)
