"""The HNSW index of ``knn_index="usearch"`` (the [ann] extra): kept in step with insertion, eviction, removal,
refreshed embeddings and loads, and its metric edges those of the exact scan to within a few per cent."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer

from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler
from uvpn_rl.graph.invariants import check_invariants

pytest.importorskip("usearch", reason="usearch is not installed (optional extra uvpn_rl[ann])")

DIM = 16


def rows(rng, proj, n, episode, step0):
    """Points of the unit square mapped into R^16 (what a learned metric's embeddings look like: a low-dimensional
    manifold), one episode of consecutive steps."""
    emb = torch.from_numpy((rng.uniform(0, 1, (n, 2)) @ proj).astype(np.float32))
    return TensorDict(embedding=emb, episode=torch.full((n,), episode), step=torch.arange(step0, step0 + n),
                      action=torch.from_numpy(rng.integers(0, 8, n)), batch_size=[n])


def metric_edges(g):
    s, d, _, _ = g.edge_list(kind="metric")
    return set(zip(s.tolist(), d.tolist()))


def test_the_index_follows_the_graph_and_finds_the_exact_edges(tmp_path):
    rng = np.random.default_rng(0)
    proj = rng.normal(size=(2, DIM)) / np.sqrt(DIM / 2)
    cap = 3000  # three of the kernel's 1024-slot blocks of the densest-vertex search
    g = EpisodicMemoryGraph(cap, max_degree=12, r_max=0.1, knn_index="usearch")
    rb = TensorDictReplayBuffer(storage=g, writer=DensityEvictionWriter(p=2.0), sampler=GoalPairSampler(),
                                batch_size=64)
    g.bulk_load(rows(rng, proj, cap, 0, 0))
    for i in range(6):  # batches into the full graph: every row evicts the densest vertex
        rb.extend(rows(rng, proj, 200, 1, 200 * i))
    for r in rows(rng, proj, 40, 2, 0).unbind(0):  # one at a time
        rb.add(r)
    g.remove_vertex(g.live_indices()[:25])
    assert check_invariants(g) == []
    ann = g._ann_index()
    assert np.array_equal(ann.keys >= 0, g.edge_arrays()["live"])  # exactly the live slots are indexed ...
    live = g.live_indices().numpy()
    indexed = np.asarray(ann.index.get(ann.keys[live].astype(np.uint64)))
    assert np.array_equal(indexed, g.vertex_data("embedding")[live].numpy())  # ... with their current embeddings

    def recall():  # edges of a rebuild through the index vs an exact rebuild of the same vertices
        g.rebuild_metric_edges()
        approx = metric_edges(g)
        g.knn_index = type(g.knn_index).exact
        g.rebuild_metric_edges()
        exact = metric_edges(g)
        g.knn_index = type(g.knn_index).usearch
        return len(approx & exact) / len(exact)

    assert recall() >= 0.95
    # refreshed embeddings (a new metric): the index is rebuilt from them before its next use
    live = g.live_indices()
    g.rebuild_metric_edges(g.vertex_data("embedding")[live] * 1.5)
    assert check_invariants(g) == []
    assert recall() >= 0.95
    # a loaded graph: the index is rebuilt from the loaded embeddings
    rb.dumps(tmp_path / "g")
    rb2 = TensorDictReplayBuffer(storage=EpisodicMemoryGraph(cap, max_degree=12, r_max=0.1, knn_index="usearch"),
                                 writer=DensityEvictionWriter(p=2.0), sampler=GoalPairSampler(), batch_size=64)
    rb2.loads(tmp_path / "g")
    rb2.extend(rows(rng, proj, 100, 3, 0))
    assert check_invariants(rb2.storage) == []
    assert np.array_equal(rb2.storage._ann_index().keys >= 0, rb2.storage.edge_arrays()["live"])


def test_knn_index_choices_are_checked():
    with pytest.raises(ValueError, match="knn_index"):
        EpisodicMemoryGraph(10, knn_index="faiss")
    with pytest.raises(ValueError, match="metric must be 'l2'"):
        EpisodicMemoryGraph(10, knn_index="usearch", metric=lambda a, b: torch.cdist(a, b))
