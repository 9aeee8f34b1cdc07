"""The adaptation protocol (paper section 4) on a hand-built grid memory of c_maze with an oracle low level:
fast and deterministic. The separation of four_rooms cuts the remembered route; pruning lets the agent around.
Three repair mechanisms (prune + evict, prune only, neither), each in the single-agent protocol (an episode per
copy of the memory) and with one memory shared by all episodes."""

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from uvpn_rl.envs.geodesic import GeodesicOracle, segment_blocked
from uvpn_rl.envs.layout import load_layout
from uvpn_rl.experiments.adaptation import MODES, SUMMARY_KEYS, adaptation_pairs, plot_adaptation, run_adaptation
from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph

from test_planners import SCALE, Embed, TowardTarget, grid_graph

PLANNER = {"priority": "dijkstra", "fail_steps": 2, "reach_radius": 0.3}
N, SWITCH, STEPS = 6, 3, 120


@pytest.fixture(scope="module")
def memory():
    _, g, _ = grid_graph("c_maze", num_masks=1)  # fewer masks than episodes: the copy gets its own
    return g


def pieces(graph, **kw):
    return dict(graph=graph, embed=Embed(), low_level=TowardTarget(), planner={**PLANNER, **kw.pop("planner", {})},
                **kw)


@pytest.fixture(scope="module")
def runs(memory):
    """``{(mode, shared_memory): result}`` on the same seeded pairs, and the memory's state before."""
    before = memory.state_dict()
    out = {(mode, shared): run_adaptation(**pieces(memory), num_episodes=N, switch_step=SWITCH, max_steps=STEPS,
                                          mode=mode, shared_memory=shared, seed=0)
           for mode in MODES for shared in (False, True)}
    return out, before


def test_pairs_cross_the_separation_and_stay_connected():
    s, g, info = adaptation_pairs(16, seed=3, keep_away=0.41)
    assert s.shape == g.shape == (16, 2)
    assert (s[:, 1] > 0.5).all() and (g[:, 1] < -0.5).all()  # top-left room -> bottom-left room
    after = GeodesicOracle.for_layout(load_layout("four_rooms")).distance(s.double().numpy(), g.double().numpy())
    assert np.isfinite(after).all()  # four_rooms still connects them
    assert (info["geodesic_after"] >= info["geodesic_before"] + 0.01).all()  # the c_maze route is cut
    # the two separation blocks four_rooms adds to c_maze, one move (0.1) thick, doorways at |y| in (0.05, 0.45)
    blocks = [(-0.05, 0.45, 0.05, 1.0), (-0.05, -1.0, 0.05, -0.45)]
    added = set(load_layout("four_rooms").walls) - set(load_layout("c_maze").walls)
    assert {tuple(float(v) for v in w) for w in added} == set(blocks)
    walls = torch.tensor(blocks)
    dx = torch.maximum(walls[:, 0] - s[:, None, 0], s[:, None, 0] - walls[:, 2]).clamp_min(0)
    dy = torch.maximum(walls[:, 1] - s[:, None, 1], s[:, None, 1] - walls[:, 3]).clamp_min(0)
    assert (torch.hypot(dx, dy) > 0.41).all()  # the agent cannot be inside a new block when it appears
    assert (s[:, 0] < -0.05 - 0.41).all()  # the starts lie left of the separation, in the top-left room
    s2, g2, _ = adaptation_pairs(16, seed=3, keep_away=0.41)
    assert torch.equal(s, s2) and torch.equal(g, g2)  # seeded


def test_the_modes_differ_as_expected(runs):
    res = runs[0]
    for (mode, shared), r in res.items():
        assert set(SUMMARY_KEYS) <= set(r)
        assert r["mode"] == mode and r["shared_memory"] is shared
        assert r["plans_cross_new_walls"] == 1.0  # every remembered route ran through the new blocks
        assert r["success_before_switch"] == 0.0
        assert len(r["pruned_edges"]) == r["edges_pruned_total"] == sum(r["edges_pruned_per_episode"])
        assert all(e["step"] >= SWITCH for e in r["pruned_edges"])  # nothing fails before the new walls
        # false prunes: recomputed from the pruned segments and the layout in force (four_rooms after the switch)
        walls = np.asarray(r["walls_after"], np.float64)
        false = [not segment_blocked(np.array(e["src"]), np.array(e["dst"]), walls) for e in r["pruned_edges"]]
        assert r["false_prunes"] == sum(false) == sum(e["false"] for e in r["pruned_edges"])
        assert r["false_prunes"] == sum(row["false_prunes"] for row in r["log"])
        assert r["false_prune_rate"] == pytest.approx(r["false_prunes"] / max(r["edges_pruned_total"], 1))
    for shared in (False, True):
        pe, p, none = (res[m, shared] for m in MODES)
        assert none["edges_pruned_total"] == none["vertices_evicted"] == none["false_prunes"] == 0
        assert none["success"] == 0.0  # the stale memory keeps it pushing into the wall
        assert p["vertices_evicted"] == 0 and p["evict_after"] == 0 and p["edges_pruned_total"] >= 1
        assert pe["vertices_evicted"] >= 1 and pe["evict_after"] == 2 and pe["edges_pruned_total"] >= 1
        for r in (pe, p):
            assert r["success_after_switch"] >= 5 / 6  # reaches the goals after the wall insertion
    # sharing one memory, the episodes profit from each other's prunes: fewer each, and sooner there
    for mode in ("prune_evict", "prune"):
        single, shared = res[mode, False], res[mode, True]
        assert shared["edges_pruned_total"] < single["edges_pruned_total"]
        assert shared["steps_after_switch_mean"] < single["steps_after_switch_mean"]
        assert single["edges_pruned_after_arrival"] == 0  # a single-agent episode ends on arrival


def test_single_agent_episodes_do_not_depend_on_each_other(memory, runs):
    res = runs[0]
    s, g = torch.tensor(res["prune", False]["starts"]), torch.tensor(res["prune", False]["goals"])
    kw = dict(switch_step=SWITCH, max_steps=STEPS, mode="prune")
    alone = run_adaptation(**pieces(memory), num_episodes=1, starts=s[1:2], goals=g[1:2], **kw)
    pair = run_adaptation(**pieces(memory), num_episodes=2, starts=s[[1, 4]], goals=g[[1, 4]], **kw)
    six = res["prune", False]
    # the same episode gives the same result alone, beside one other, and beside five others
    assert alone["success_steps"][0] == pair["success_steps"][0] == six["success_steps"][1] is not None
    assert alone["edges_pruned_per_episode"][0] == pair["edges_pruned_per_episode"][0] \
        == six["edges_pruned_per_episode"][1]
    assert pair["success_steps"][1] == six["success_steps"][4]
    assert [e for e in six["pruned_edges"] if e["episode"] == 1] == \
        [{**e, "episode": 1} for e in alone["pruned_edges"]]
    # shared memory: one episode alone is the single-agent protocol; beside others it profits from their prunes
    shared_alone = run_adaptation(**pieces(memory), num_episodes=1, starts=s[1:2], goals=g[1:2], shared_memory=True,
                                  **kw)
    assert shared_alone["success_steps"] == alone["success_steps"]
    assert res["prune", True]["success_steps"][1] < alone["success_steps"][0]
    assert all(e["episode"] is None for e in res["prune", True]["pruned_edges"])


def two_vertex_memory(a, b):
    """A memory of two places ``a`` and ``b`` joined by edges both ways (the metric radius spans them)."""
    pts = torch.tensor([a, b], dtype=torch.float32)
    g = EpisodicMemoryGraph(2, max_degree=4, r_max=20.0, num_masks=1, trajectory_edges=False)
    w = DensityEvictionWriter()
    w.register_storage(g)
    w.extend(TensorDict(observation=pts, position=pts, embedding=pts * SCALE, batch_size=[2]))
    src, dst, *_ = g.edge_list()
    assert sorted(zip(src.tolist(), dst.tolist())) == [(0, 1), (1, 0)]
    return g


@pytest.mark.parametrize("a, b, after, switch, false", [
    ((0.0, 0.3), (0.0, -0.3), "c_maze", 1, 0),  # through the c_maze wall: a true prune
    ((-0.3, 0.7), (0.3, 0.7), "c_maze", 1, 1),  # open floor, only too long for fail_steps=2: a false prune
    ((-0.3, 0.7), (0.3, 0.7), "four_rooms", 0, 0),  # the same edge once the separation is in: a true prune
])
def test_false_prunes_on_a_known_case(a, b, after, switch, false):
    """The agent starts on ``a`` with its goal on ``b``; the edge ``a -> b`` (0.6 long, 6 moves) is not traversed
    within fail_steps=2 moves, so it is pruned at step 2 whether or not a wall is in the way."""
    g = two_vertex_memory(a, b)
    r = run_adaptation(**pieces(g), num_episodes=1, switch_step=switch, max_steps=12, after=after,
                       starts=torch.tensor([a]), goals=torch.tensor([b]), mode="prune")
    assert r["edges_pruned_total"] == 1 and r["vertices_evicted"] == 0
    (e,) = r["pruned_edges"]
    assert e["step"] == 2 and e["src"] == pytest.approx(list(a)) and e["dst"] == pytest.approx(list(b))
    assert r["false_prunes"] == false and e["false"] is bool(false)
    assert r["false_prune_rate"] == float(false)
    assert [row["false_prunes"] for row in r["log"]] == [0, 0, false] + [0] * 9


def test_log_has_one_row_per_step_and_consistent_counts(runs):
    for shared in (False, True):
        on = runs[0]["prune", shared]
        log = on["log"]
        assert len(log) == STEPS and [row["step"] for row in log] == list(range(STEPS))
        assert [row["layout"] for row in log[SWITCH - 1:SWITCH + 1]] == ["c_maze", "four_rooms"]
        rates = [row["success_rate"] for row in log]
        assert rates == sorted(rates) and rates[-1] == pytest.approx(on["success"])  # cumulative
        assert log[-1]["edges_pruned_total"] == sum(row["edges_pruned"] for row in log) == on["edges_pruned_total"]
        assert all(row["active"] == round(N * (1 - (log[i - 1]["success_rate"] if i else 0.0)))
                   for i, row in enumerate(log))
        steps = [s for s in on["success_steps"] if s is not None]
        assert rates[-1] == len(steps) / N and on["steps_mean"] == pytest.approx(np.mean(steps))
        # the recorded episode's plan: from near the agent to near the goal, one per step while it travels
        assert len(on["plans"]) == STEPS and len(on["trajectory"]) == STEPS + 1
        first = np.asarray(on["plans"][0])
        assert np.linalg.norm(first[0] - np.asarray(on["starts"][0])) < 0.1
        assert np.linalg.norm(first[-1] - np.asarray(on["goals"][0])) < 0.1
        arrive = on["success_steps"][0]
        assert np.linalg.norm(np.asarray(on["trajectory"][arrive]) - np.asarray(on["goals"][0])) < 0.15
        json.dumps(on, allow_nan=True)  # the raw log is JSON-serialisable


def test_the_memory_is_not_changed(memory, runs):
    before = runs[1]
    after = memory.state_dict()
    assert memory.num_masks == 1
    for k, v in before["graph"].items():
        assert torch.equal(v, after["graph"][k]), k


def test_figure(runs, tmp_path):
    res = runs[0]
    others = {f"{m} {'shared' if sh else 'single'}": r for (m, sh), r in res.items()}
    path = plot_adaptation(res["prune", False], others, tmp_path / "adaptation.png")
    assert (tmp_path / "adaptation.png").stat().st_size > 10_000, path
    plot_adaptation(res["prune_evict", True], res["none", True], tmp_path / "two.png")  # one other run
    assert (tmp_path / "two.png").stat().st_size > 10_000


def test_bad_input(memory):
    p = pieces(memory)
    with pytest.raises(ValueError, match="switch_step"):
        run_adaptation(**p, switch_step=150, max_steps=150)
    with pytest.raises(ValueError, match="num_episodes"):
        run_adaptation(**p, num_episodes=0)
    with pytest.raises(ValueError, match="record_plans_of"):
        run_adaptation(**p, num_episodes=4, record_plans_of=4)
    with pytest.raises(ValueError, match="needs a run.s parts or the pieces"):
        run_adaptation(graph=memory)
    with pytest.raises(ValueError, match="env.kind='maze'"):
        run_adaptation(**p, env={"kind": "dmc"})
    with pytest.raises(ValueError, match="unknown maze layout 'five_rooms'"):
        run_adaptation(**p, after="five_rooms")
    with pytest.raises(ValueError, match="unknown adaptation mode 'evict'"):
        run_adaptation(**p, mode="evict")
    with pytest.raises(ValueError, match="shared_memory must be a bool"):
        run_adaptation(**p, shared_memory="yes")
    with pytest.raises(ValueError, match="evict_after >= 1"):
        run_adaptation(**pieces(memory, planner={"evict_after": 0}), mode="prune_evict")
    with pytest.raises(ValueError, match="found only"):
        adaptation_pairs(4, start_box=(-0.95, 0.5, -0.9, 0.55), keep_away=5.0)


def test_prune_is_a_deprecated_alias_of_mode(memory):
    kw = dict(num_episodes=1, switch_step=SWITCH, max_steps=8)
    with pytest.warns(DeprecationWarning, match="mode="):
        off = run_adaptation(**pieces(memory), prune=False, **kw)
    with pytest.warns(DeprecationWarning):
        on = run_adaptation(**pieces(memory), prune=True, **kw)
    assert (off["mode"], off["prune"], on["mode"], on["prune"]) == ("none", False, "prune_evict", True)
