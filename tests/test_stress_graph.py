"""The graph stress test (scripts/stress_graph.py) at 10^4 operations, and the invariant checker itself.

The 10^4-operation run uses capacity 200 (r_max 0.7, so vertices keep a few metric edges at that size) instead
of the script's default 1000: at capacity 1000 a metric rebuild (~30-55 ms) and a dumps/loads round trip
(~20-35 ms) are a quarter of the uniform mix and 10^4 operations take ~100-170 s on 2 shared cores. Capacity
below ~200 gains nothing: a dumps/loads round trip costs ~10-13 ms whatever the size, so the run takes ~35-45 s
there (~310 ops/s without any check, ~230-290 ops/s with them)."""

import importlib.util
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer

from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph
from uvpn_rl.graph.invariants import check_invariants

logging.getLogger("torchrl").setLevel(logging.WARNING)
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "stress_graph.py"


@pytest.fixture(scope="module")
def stress():
    spec = importlib.util.spec_from_file_location("stress_graph", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.filterwarnings("ignore:last_cursor is None")
@pytest.mark.slow
def test_stress_10k_operations(stress):
    out = stress.run(10_000, seed=0, capacity=200, dim=8, r_max=0.7)
    assert out["ops"] == 10_000
    assert out["violations"] == 0
    assert out["queries_checked"] >= 100
    assert out["ops_per_s"] > 0


@pytest.mark.filterwarnings("ignore:last_cursor is None")
def test_stress_cli_json_and_soft_mode(stress, tmp_path):
    f = tmp_path / "stress.json"
    assert stress.main(["--ops", "300", "--seed", "1", "--capacity", "100", "--r-max", "0.8", "--fail-threshold",
                        "2", "--out", str(f)]) == 0
    out = json.loads(f.read_text())
    assert set(out) == {"ops", "ops_per_s", "violations", "queries_checked", "wall_time_s", "seed", "capacity",
                        "dim"}
    assert out["ops"] == 300 and out["violations"] == 0 and out["queries_checked"] == 3 * 8
    assert (out["seed"], out["capacity"], out["dim"]) == (1, 100, 8)


@pytest.mark.filterwarnings("ignore:last_cursor is None")
def test_stress_detects_a_planted_bug(stress, monkeypatch):
    """A rebuild that forgets the blocked pairs (no persistent pruning) is caught, and the exit code says so."""
    monkeypatch.setattr(EpisodicMemoryGraph, "_enforce_records", lambda self: None)
    out = stress.run(200, seed=2, capacity=100, r_max=0.8)
    assert out["violations"] > 0
    assert stress.main(["--ops", "200", "--seed", "2", "--capacity", "100", "--r-max", "0.8", "--max-print",
                        "0"]) == 1


def _graph():
    rng = np.random.default_rng(0)
    g = EpisodicMemoryGraph(60, max_degree=5, r_max=0.6)
    rb = TensorDictReplayBuffer(storage=g, writer=DensityEvictionWriter(), batch_size=4)
    for ep in range(3):
        x = torch.from_numpy(rng.uniform(0, 1, (30, 4)).astype(np.float32))
        rb.extend(TensorDict(embedding=x, episode=torch.full((30,), ep), step=torch.arange(30),
                             action=torch.from_numpy(rng.integers(0, 5, 30)), batch_size=[30]))
    return g


def test_check_invariants_holds_and_reports_corruption():
    g = _graph()
    kw = dict(weights_match_embeddings=True, blocked_any_kind=True)
    assert check_invariants(g, **kw) == []
    src, dst, _, _ = g.edge_list(kind="metric")
    u, v = int(src[0]), int(dst[0])
    g.prune(u, v, soft=False)
    g.rebuild_metric_edges()
    assert check_invariants(g, after_rebuild=True, **kw) == []
    a = g._arrays

    def broken(f, match):
        saved = {k: x.copy() for k, x in a.items()}
        index, records = dict(g._traj_index), g.records.to_tensor()
        f()
        msgs = check_invariants(g, after_rebuild=True, **kw)
        g._arrays.update(saved)
        g._traj_index, _ = index, g.records.load_tensor(records)
        assert any(match in m for m in msgs), msgs

    live = np.nonzero(a["live"])[0]
    w = int(live[0])
    k = int(np.nonzero(a["nbr"][w] >= 0)[0][0])
    broken(lambda: a["density"].__setitem__(w, a["density"][w] * (1 + 1e-9)), "density_from_scratch")
    broken(lambda: a["vid"].__setitem__(int(live[1]), a["vid"][int(live[2])]), "several live vertices")
    broken(lambda: a["nbr"].__setitem__((w, k), w), "self loop")
    broken(lambda: a["wgt"].__setitem__((w, k), a["wgt"][w, k] * 1.01), "L2 distance")
    broken(lambda: a["in_next"].__setitem__(int(a["in_head"][int(a["nbr"][w, k])]),
                                            int(a["in_head"][int(a["nbr"][w, k])])), "twice")
    broken(lambda: a["live"].__setitem__(w, False), "out of a dead slot")
    broken(lambda: a["kind"].__setitem__((w, k), 1) if k < g.max_degree else a["kind"].__setitem__((w, k), 0),
           "kind")
    broken(lambda: a["dis"].__setitem__((w, k), True), "disabled flag")
    broken(lambda: a["in_stack"].__setitem__(w, not a["in_stack"][w]), "in_stack")
    broken(lambda: g._traj_index.pop(next(iter(g._traj_index))), "missing from the (episode, step) index")
    x, y = int(src[1]), int(dst[1])
    if not g.edge_usable([x], [y])[0]:  # pick an enabled metric edge to "block" by its records only
        x, y = (int(t) for t in np.argwhere((a["nbr"][:, :g.max_degree] >= 0) & ~a["dis"][:, :g.max_degree])[0])
        y = int(a["nbr"][x, y])
    broken(lambda: g.records.load_tensor(torch.tensor([[int(a["vid"][x]), int(a["vid"][y]), 1, 0]])),
           "blocked pair")


def test_check_invariants_on_empty_and_emptied_graphs():
    assert check_invariants(EpisodicMemoryGraph(8)) == []
    g = _graph()
    src, dst, _, _ = g.edge_list()
    g.prune(src[:3], dst[:3])
    g.remove_vertex(g.live_indices())
    assert g.num_vertices == 0 and check_invariants(g, after_rebuild=True, weights_match_embeddings=True) == []
