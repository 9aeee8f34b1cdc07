"""The adaptation protocol (paper section 4) on a hand-built grid memory of c_maze with an oracle low level:
fast and deterministic. The separation of four_rooms cuts the remembered route; pruning lets the agent around."""

import json

import numpy as np
import pytest
import torch

from uvpn_rl.envs.geodesic import GeodesicOracle
from uvpn_rl.envs.layout import load_layout
from uvpn_rl.experiments.adaptation import SUMMARY_KEYS, adaptation_pairs, plot_adaptation, run_adaptation

from test_planners import Embed, TowardTarget, grid_graph

PLANNER = {"priority": "dijkstra", "fail_steps": 2, "reach_radius": 0.3}
N, SWITCH, STEPS = 6, 3, 120


@pytest.fixture(scope="module")
def memory():
    _, g, _ = grid_graph("c_maze", num_masks=1)  # fewer masks than episodes: the copy gets its own
    return g


@pytest.fixture(scope="module")
def runs(memory):
    before = memory.state_dict()
    out = {}
    for prune in (True, False):
        out[prune] = run_adaptation(graph=memory, embed=Embed(), low_level=TowardTarget(), planner=PLANNER,
                                    num_episodes=N, switch_step=SWITCH, max_steps=STEPS, prune=prune, seed=0)
    return out, before


def test_pairs_cross_the_separation_and_stay_connected():
    s, g, info = adaptation_pairs(16, seed=3, keep_away=0.41)
    assert s.shape == g.shape == (16, 2)
    assert (s[:, 1] > 0.5).all() and (g[:, 1] < -0.5).all()  # top-left room -> bottom-left room
    after = GeodesicOracle.for_layout(load_layout("four_rooms")).distance(s.double().numpy(), g.double().numpy())
    assert np.isfinite(after).all()  # four_rooms still connects them
    assert (info["geodesic_after"] >= info["geodesic_before"] + 0.01).all()  # the c_maze route is cut
    walls = torch.tensor([[-0.1, 0.45, 0.1, 1.0], [-0.1, -1.0, 0.1, -0.45]])
    dx = torch.maximum(walls[:, 0] - s[:, None, 0], s[:, None, 0] - walls[:, 2]).clamp_min(0)
    dy = torch.maximum(walls[:, 1] - s[:, None, 1], s[:, None, 1] - walls[:, 3]).clamp_min(0)
    assert (torch.hypot(dx, dy) > 0.41).all()  # the agent cannot be inside a new block when it appears
    s2, g2, _ = adaptation_pairs(16, seed=3, keep_away=0.41)
    assert torch.equal(s, s2) and torch.equal(g, g2)  # seeded


def test_pruning_adapts_and_no_pruning_does_not(runs):
    (on, off), _ = (runs[0][True], runs[0][False]), runs[1]
    for r in (on, off):
        assert set(SUMMARY_KEYS) <= set(r)
        assert r["plans_cross_new_walls"] == 1.0  # every remembered route ran through the new blocks
        assert r["success_before_switch"] == 0.0
    assert on["success_after_switch"] >= 5 / 6  # reaches the goals after the wall insertion
    assert on["edges_pruned_total"] >= 1 and len(on["pruned_edges"]) == on["edges_pruned_total"]
    assert off["edges_pruned_total"] == 0 and not off["pruned_edges"]
    assert off["success"] < on["success"]  # the stale memory keeps it pushing into the wall
    # the pruned edges are the ones through the new walls (or around a corner the agent could not follow)
    steps = [e["step"] for e in on["pruned_edges"]]
    assert min(steps) >= SWITCH


def test_log_has_one_row_per_step_and_consistent_counts(runs):
    on = runs[0][True]
    log = on["log"]
    assert len(log) == STEPS and [row["step"] for row in log] == list(range(STEPS))
    assert [row["layout"] for row in log[SWITCH - 1:SWITCH + 1]] == ["c_maze", "four_rooms"]
    rates = [row["success_rate"] for row in log]
    assert rates == sorted(rates) and rates[-1] == pytest.approx(on["success"])  # cumulative
    assert log[-1]["edges_pruned_total"] == sum(row["edges_pruned"] for row in log) == on["edges_pruned_total"]
    assert all(row["active"] == round(N * (1 - (log[i - 1]["success_rate"] if i else 0.0)))
               for i, row in enumerate(log))
    # the recorded episode's plan: from near the agent to near the goal, one per step while it travels
    assert len(on["plans"]) == STEPS and len(on["trajectory"]) == STEPS + 1
    first = np.asarray(on["plans"][0])
    assert np.linalg.norm(first[0] - np.asarray(on["starts"][0])) < 0.1
    assert np.linalg.norm(first[-1] - np.asarray(on["goals"][0])) < 0.1
    json.dumps(on, allow_nan=True)  # the raw log is JSON-serialisable


def test_the_memory_is_not_changed(memory, runs):
    before = runs[1]
    after = memory.state_dict()
    assert memory.num_masks == 1
    for k, v in before["graph"].items():
        assert torch.equal(v, after["graph"][k]), k


def test_figure(runs, tmp_path):
    path = plot_adaptation(runs[0][True], runs[0][False], tmp_path / "adaptation.png")
    assert (tmp_path / "adaptation.png").stat().st_size > 10_000, path


def test_bad_input(memory):
    pieces = dict(graph=memory, embed=Embed(), low_level=TowardTarget(), planner=PLANNER)
    with pytest.raises(ValueError, match="switch_step"):
        run_adaptation(**pieces, switch_step=150, max_steps=150)
    with pytest.raises(ValueError, match="num_episodes"):
        run_adaptation(**pieces, num_episodes=0)
    with pytest.raises(ValueError, match="record_plans_of"):
        run_adaptation(**pieces, num_episodes=4, record_plans_of=4)
    with pytest.raises(ValueError, match="needs a run.s parts or the pieces"):
        run_adaptation(graph=memory)
    with pytest.raises(ValueError, match="env.kind='maze'"):
        run_adaptation(**pieces, env={"kind": "dmc"})
    with pytest.raises(ValueError, match="unknown maze layout 'five_rooms'"):
        run_adaptation(**pieces, after="five_rooms")
    with pytest.raises(ValueError, match="found only"):
        adaptation_pairs(4, start_box=(-0.95, 0.5, -0.9, 0.55), keep_away=5.0)
