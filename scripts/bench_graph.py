"""Benchmark of the episodic memory graph: insertion with eviction, planning queries, value targets.

    python scripts/bench_graph.py [--quick] [--out results/bench_graph.json]

Prints a table and writes a flat JSON object of numbers. Keys:
``insert_10k_b256_per_s``, ``insert_10k_b1_per_s``, ``insert_100k_b256_per_s`` (steady-state insertion with
density eviction into a full graph, embedding dim 32, through ``ReplayBuffer.extend`` / ``add``),
``query_10k_ms_<priority>`` (latency of one planning query on a 10k-vertex graph, ``graph.plan`` call
included, the heuristic row computed before it: ``query_heuristic_in_timing`` 0), ``dijkstra_10k_ms_scipy_full``
(scipy's full single-source Dijkstra from the same starts) and ``dijkstra_10k_ratio_to_scipy_full`` (ours, with
its early exit at the goal, over it), ``astar_10k_ms_networkx`` (networkx's A* on the same queries),
``matmul_gflops_before`` / ``_after`` (2048^2 float32 matmul, the machine's speed), ``targets_per_s``
(``GoalPairSampler``), ``expanded_per_step_<priority>`` (nodes expanded per step of the returned path on a 100x100
grid graph with a Euclidean heuristic), plus ``generated_per_step_<priority>``; the scaling table
``scaling_<N>_<exact|usearch>_<build_s|insert_per_s|query_ms_astar|rss_mb|edge_recall>`` at N = 1k, 10k, 100k
and 1M vertices (``--quick``: 1k, 10k; needs the [ann] extra).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

# absolute targets hold for a machine at >= 150 GFLOP/s (2048^2 float32 matmul, ``matmul_gflops_*``); on a slower
# one, judge the rows against the references measured in the same run (scipy's and networkx's searches)
TARGETS = {
    "insert_10k_b256_per_s": (">=", 30_000),
    "insert_10k_b1_per_s": (">=", 5_000),
    "insert_100k_b256_per_s": (">=", 5_000),
    "query_10k_ms_astar": ("<=", 0.1),
    "query_10k_ms_uvpn_star": ("<=", 0.1),
    "dijkstra_10k_ratio_to_scipy_full": ("<=", 0.5),
    "targets_per_s": (">=", 1_000_000),
}
DIM = 32


def embed(rng, n, proj):
    """Points of the unit square (intrinsic dim 2) mapped into R^32 (an isometry up to scale)."""
    xy = rng.uniform(0, 1, (n, 2))
    return torch.from_numpy((xy @ proj).astype(np.float32))


def batch(rng, n, proj, ep, step0):
    e = embed(rng, n, proj)
    return TensorDict(embedding=e, episode=torch.full((n,), ep, dtype=torch.long),
                      step=torch.arange(step0, step0 + n), action=torch.from_numpy(rng.integers(0, 8, n)),
                      batch_size=[n])


def make_rb(cap, r_max):
    from torchrl.data import TensorDictReplayBuffer

    from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler

    g = EpisodicMemoryGraph(cap, max_degree=16, r_max=r_max)
    return TensorDictReplayBuffer(storage=g, writer=DensityEvictionWriter(p=2.0), sampler=GoalPairSampler(),
                                  batch_size=256)


def fill(rb, rng, proj, cap):
    """Fill the graph (one batched kNN build), then run it to steady state with a few evicting batches."""
    rb.storage.bulk_load(batch(rng, cap, proj, 0, 0))
    for i in range(4):
        rb.extend(batch(rng, 256, proj, 0, cap + 256 * i))
    return cap + 1024


def bench_insert(cap, bs, n_insert, rng, proj, r_max, rb=None, ep=1):
    """Inserts/s into a full graph (every insertion evicts the densest vertex)."""
    if rb is None:
        rb = make_rb(cap, r_max)
        step = fill(rb, rng, proj, cap)
    else:
        step = 0
    if bs == 1:
        tds = batch(rng, n_insert, proj, ep, 0).unbind(0)
        rb.add(tds[0])
        t0 = time.perf_counter()
        for i in range(1, n_insert):
            rb.add(tds[i])
        dt = time.perf_counter() - t0
        return (n_insert - 1) / dt, rb
    tds = [batch(rng, bs, proj, ep, step + i * bs) for i in range(n_insert // bs + 1)]
    rb.extend(tds[0])
    t0 = time.perf_counter()
    for td in tds[1:]:
        rb.extend(td)
    dt = time.perf_counter() - t0
    return (len(tds) - 1) * bs / dt, rb


def bench_queries(g, rng, n_queries):
    from uvpn_rl.graph import PRIORITIES

    live = g.live_indices().numpy()
    emb = g.vertex_data("embedding")
    s = live[rng.integers(0, live.size, n_queries)]
    t = live[rng.integers(0, live.size, n_queries)]
    # per-vertex heuristic toward the goal (the Euclidean embedding distance: consistent for L2 weights);
    # computed once per goal in one batched pass, as a planner would
    hs = [torch.linalg.vector_norm(emb - emb[int(q)], dim=-1).double() for q in t]
    out = {}
    for p in PRIORITIES:
        g.plan(s[:1], t[:1], p, heuristic=hs[0])  # warm
        times = []
        for i in range(n_queries):
            t0 = time.perf_counter()
            g.plan(s[i:i + 1], t[i:i + 1], p, heuristic=hs[i])
            times.append(time.perf_counter() - t0)
        out[f"query_10k_ms_{p}"] = 1e3 * float(np.median(times))
    out.update(bench_references(g, s, t, hs))
    out["dijkstra_10k_ratio_to_scipy_full"] = out["query_10k_ms_dijkstra"] / out["dijkstra_10k_ms_scipy_full"]
    out["query_heuristic_in_timing"] = 0.0  # each goal's heuristic row is computed before the timed call
    return out


def bench_references(g, s, t, hs):
    """The same queries by scipy (full single-source Dijkstra from each start, in C) and networkx (A* with the
    same heuristic), on the graph's usable edges: references measured in the same run, for machines of other
    speeds."""
    import networkx as nx
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    src, dst, w, _ = g.edge_list()
    N = g.capacity
    pairs = {}
    for a, b, c in zip(src.tolist(), dst.tolist(), w.tolist()):  # the lightest edge per pair (csgraph sums repeats)
        if c < pairs.get((a, b), np.inf):
            pairs[(a, b)] = c
    a, b = np.array([k[0] for k in pairs]), np.array([k[1] for k in pairs])
    csr = sp.csr_matrix((np.fromiter(pairs.values(), float), (a, b)), shape=(N, N))
    dijkstra(csr, indices=int(s[0]))
    times = []
    for q in s:
        t0 = time.perf_counter()
        dijkstra(csr, indices=int(q))
        times.append(time.perf_counter() - t0)
    G = nx.DiGraph()
    G.add_weighted_edges_from((k[0], k[1], c) for k, c in pairs.items())
    nx_times = []
    for i in range(min(len(s), 20)):
        h = hs[i].numpy()
        t0 = time.perf_counter()
        try:
            nx.astar_path(G, int(s[i]), int(t[i]), heuristic=lambda u, v, h=h: h[u], weight="weight")
        except nx.NetworkXNoPath:
            pass
        nx_times.append(time.perf_counter() - t0)
    return {"dijkstra_10k_ms_scipy_full": 1e3 * float(np.median(times)),
            "astar_10k_ms_networkx": 1e3 * float(np.median(nx_times))}


def bench_targets(g, reps):
    from uvpn_rl.graph import GoalPairSampler

    smp = GoalPairSampler(sources_per_batch=8, all_pairs_max_vertices=0)
    smp.sample(g, 1024)
    bs = 65536
    t0 = time.perf_counter()
    for _ in range(reps):
        smp.sample(g, bs)
    return reps * bs / (time.perf_counter() - t0)


def bench_grid(rng, n_queries, side=100):
    from uvpn_rl.graph import PRIORITIES, EpisodicMemoryGraph

    xy = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1).reshape(-1, 2)
    xy = torch.from_numpy(xy.astype(np.float32))
    g = EpisodicMemoryGraph(side * side, max_degree=8, r_max=1.5, trajectory_edges=False)  # 8-connected grid
    g.set(torch.arange(side * side), TensorDict(embedding=xy, batch_size=[side * side]))
    n = side * side
    s, t = rng.integers(0, n, n_queries), rng.integers(0, n, n_queries)
    keep = s != t
    s, t = s[keep], t[keep]
    h = torch.cdist(xy[torch.from_numpy(t)].double(), xy.double())  # [Q, N] Euclidean heuristic
    out = {}
    for p in PRIORITIES:
        r = g.plan(s, t, p, heuristic=h)
        steps = r["path_hops"].double().clamp_min(1)
        out[f"expanded_per_step_{p}"] = float((r["nodes_expanded"] / steps).mean())
        out[f"generated_per_step_{p}"] = float((r["nodes_generated"] / steps).mean())
    return out


def rss_mb() -> float:
    """Resident memory of this process now (MiB)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def sampled_edge_recall(g, rng, n: int = 1000) -> float:
    """Share of the exact metric edges (each sampled live vertex's ``max_degree`` nearest live vertices within
    ``(r_min, r_max)``, by a full scan) that the graph has as metric out-edges."""
    live = g.live_indices()
    emb = g.vertex_data("embedding")[live]
    pick = torch.from_numpy(rng.choice(live.numel(), min(n, live.numel()), replace=False))
    nbr = g.edge_arrays()["nbr"][:, :g.max_degree]
    hit = tot = 0
    for c in range(0, pick.numel(), 100):
        q = pick[c:c + 100]
        d = torch.cdist(emb[q], emb)
        d[torch.arange(q.numel()), q] = float("inf")
        d[(d <= g.r_min) | (d >= g.r_max)] = float("inf")
        dv, di = torch.topk(d, g.max_degree, largest=False)
        for r in range(q.numel()):
            want = set(live[di[r][torch.isfinite(dv[r])]].tolist())
            have = set(nbr[int(live[q[r]])].tolist()) - {-1}
            hit += len(want & have)
            tot += len(want)
    return hit / max(tot, 1)


def bench_scaling(sizes, rng, proj, r_max_10k):
    """Per graph size N and candidate search (exact scan / HNSW index): a bulk load of N vertices (one batched
    kNN; its metric-edge recall against an exact scan, sampled), steady-state insertion with eviction (batches of
    256), one A* query and the process's resident memory. The exact scan stops at 100k (its bulk kNN is
    O(N^2)). Keys ``scaling_<N>_<knn>_<figure>``."""
    from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler
    from torchrl.data import TensorDictReplayBuffer

    out = {}
    for n in sizes:
        r_max = r_max_10k * (10_000 / n) ** 0.5  # about as many neighbours within r_max at every size
        for knn in ("exact", "usearch"):
            if knn == "exact" and n > 100_000:
                continue
            key = f"scaling_{n}_{knn}"
            g = EpisodicMemoryGraph(n, max_degree=16, r_max=r_max, knn_index=knn)
            rb = TensorDictReplayBuffer(storage=g, writer=DensityEvictionWriter(p=2.0), sampler=GoalPairSampler(),
                                        batch_size=256)
            t0 = time.perf_counter()
            g.bulk_load(batch(rng, n, proj, 0, 0))
            out[f"{key}_build_s"] = time.perf_counter() - t0
            out[f"{key}_edge_recall"] = sampled_edge_recall(g, rng)  # the rebuild's edges: the kNN within r_max
            tds = [batch(rng, 256, proj, 1, 256 * i) for i in range(9)]
            rb.extend(tds[0])
            t0 = time.perf_counter()
            for td in tds[1:]:
                rb.extend(td)
            out[f"{key}_insert_per_s"] = 8 * 256 / (time.perf_counter() - t0)
            live = g.live_indices().numpy()
            emb = g.vertex_data("embedding")
            times = []
            for _ in range(10):
                s, t = live[rng.integers(0, live.size, 2)]
                h = torch.linalg.vector_norm(emb - emb[int(t)], dim=-1).double()
                t0 = time.perf_counter()
                g.plan([s], [t], "astar", heuristic=h)
                times.append(time.perf_counter() - t0)
            out[f"{key}_query_ms_astar"] = 1e3 * float(np.median(times))
            out[f"{key}_rss_mb"] = rss_mb()
            print(f"[scaling {n} {knn}: build {out[f'{key}_build_s']:.1f} s, insert {out[f'{key}_insert_per_s']:.0f}/s,"
                  f" A* {out[f'{key}_query_ms_astar']:.2f} ms, rss {out[f'{key}_rss_mb']:.0f} MiB, edge recall "
                  f"{out[f'{key}_edge_recall']:.3f}]", flush=True)
            del rb, g
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (< 1 minute), same keys")
    ap.add_argument("--out", default="results/bench_graph.json")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    rng = np.random.default_rng(args.seed)
    proj = rng.normal(size=(2, DIM)) / np.sqrt(DIM / 2)
    r_max = 0.05  # ~ a few dozen neighbours inside r_max at 10k points of the unit square; 16 kept
    q = args.quick
    from uvpn_rl._timing import matmul_gflops

    res = {"matmul_gflops_before": matmul_gflops()}
    t_all = time.perf_counter()
    sec = time.perf_counter()
    res["insert_10k_b256_per_s"], rb10k = bench_insert(10_000, 256, 5_120 if q else 25_600, rng, proj, r_max)
    res["insert_10k_b1_per_s"], _ = bench_insert(10_000, 1, 1_000 if q else 5_000, rng, proj, r_max, rb=rb10k, ep=2)
    res["insert_100k_b256_per_s"], _ = bench_insert(100_000, 256, 1_024 if q else 5_120, rng, proj, r_max / 3)
    print(f"[insert benchmarks: {time.perf_counter() - sec:.1f} s]", flush=True)
    res.update(bench_queries(rb10k.storage, rng, 50 if q else 300))
    res["targets_per_s"] = bench_targets(rb10k.storage, 3 if q else 20)
    res.update(bench_grid(rng, 50 if q else 300))
    try:
        import usearch  # noqa: F401
        res.update(bench_scaling((1_000, 10_000) if q else (1_000, 10_000, 100_000, 1_000_000), rng, proj, r_max))
    except ImportError:
        print("[scaling table skipped: usearch is not installed (pip install 'uvpn_rl[ann]')]")
    res["wall_s"] = time.perf_counter() - t_all
    res["matmul_gflops_after"] = matmul_gflops()
    res["graph_10k_mean_out_degree"] = rb10k.storage.num_edges() / rb10k.storage.capacity
    res["threads_torch"] = torch.get_num_threads()
    import numba

    res["threads_numba"] = numba.config.NUMBA_NUM_THREADS
    res["cpu_count"] = os.cpu_count()

    print(f"{'metric':34s} {'value':>14s}  target")
    for k, v in res.items():
        tgt = TARGETS.get(k)
        mark = ""
        if tgt:
            ok = v >= tgt[1] if tgt[0] == ">=" else v <= tgt[1]
            mark = f"{tgt[0]} {tgt[1]:g}  {'ok' if ok else 'MISSED'}"
        print(f"{k:34s} {v:14.4g}  {mark}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({k: float(v) for k, v in res.items()}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
