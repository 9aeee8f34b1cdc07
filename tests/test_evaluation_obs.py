"""Evaluation observability: wall-crossing metric edges, success against the step budget, planning-cost curve,
pruned-edge graph figure."""

import logging
import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer

from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler
from uvpn_rl.trainers.evaluation import SUCCESS_AT, success_at_k, success_curve, wall_crossing_share
from uvpn_rl.trainers.plots import plot_graph, plot_planning_cost_curve, plot_success_vs_steps, pruned_positions

logging.getLogger("torchrl").setLevel(logging.WARNING)

# four vertices at the corners of a square; a vertical wall x in (-0.05, 0.05), y in (-1, 0.2) separates the left
# from the right column below y = 0.2: the bottom edge (0 <-> 1) and both diagonals (0 <-> 3, 1 <-> 2) cross it,
# the top edge (2 <-> 3) passes above, the vertical edges (0 <-> 2, 1 <-> 3) stay on one side.
POS = torch.tensor([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]])
WALLS = np.array([[-0.05, -1.0, 0.05, 0.2]])


def square_td():
    return TensorDict(embedding=POS.clone(), observation=POS.clone(), position=POS.clone(),
                      episode=torch.arange(4), step=torch.zeros(4, dtype=torch.long), batch_size=[4])


def crossing_expected(src, dst):
    cross = {(0, 1), (1, 0), (0, 3), (3, 0), (1, 2), (2, 1)}
    return sum((int(s), int(d)) in cross for s, d in zip(src, dst))


def test_wall_crossing_share_writer_graph():
    g = EpisodicMemoryGraph(8, max_degree=3, r_max=10.0)
    rb = TensorDictReplayBuffer(storage=g, writer=DensityEvictionWriter(), sampler=GoalPairSampler(), batch_size=2)
    rb.extend(square_td())
    src, dst, _, _ = g.edge_list(kind="metric")
    assert src.numel() == 12  # complete directed graph on 4 vertices
    share, count = wall_crossing_share(g, WALLS)
    assert count == 12 and share == pytest.approx(6 / 12)
    # a crossing user edge does not count; a soft-disabled metric edge leaves the count
    share2, count2 = wall_crossing_share(g, torch.tensor(WALLS, dtype=torch.float32))
    assert (share2, count2) == (share, count)
    g.prune([0], [1], soft=True)  # fail_threshold 1: disabled
    share, count = wall_crossing_share(g, WALLS)
    assert count == 11 and share == pytest.approx(5 / 11)
    # no walls: nothing crosses
    assert wall_crossing_share(g, np.zeros((0, 4))) == (0.0, 11)


def test_wall_crossing_share_bulk_load_and_edge_cases():
    g = EpisodicMemoryGraph(8, max_degree=1, r_max=10.0)
    assert math.isnan(wall_crossing_share(g, WALLS)[0])  # empty graph
    g.bulk_load(square_td())
    src, dst, _, _ = g.edge_list(kind="metric")
    share, count = wall_crossing_share(g, WALLS)
    assert count == src.numel() == 4
    assert share == pytest.approx(crossing_expected(src, dst) / count)
    # without a "position" vertex key: NaN, count still reported
    h = EpisodicMemoryGraph(8, max_degree=3, r_max=10.0)
    h.bulk_load(TensorDict(embedding=POS.clone(), batch_size=[4]))
    share, count = wall_crossing_share(h, WALLS)
    assert math.isnan(share) and count == 12


def test_success_at_k_and_curve():
    steps = {"planner": [3, 30, None, 60], "uvpn_policy": [None, None], "gred_policy": [], "inverse_only": [100]}
    out = success_at_k(steps, max_steps=100)
    assert set(out) == {f"success_at_{k}_{p}" for k in SUCCESS_AT for p in steps}
    assert out["success_at_25_planner"] == 0.25
    assert out["success_at_50_planner"] == 0.5
    assert out["success_at_100_planner"] == 0.75
    assert out["success_at_25_uvpn_policy"] == 0.0 and math.isnan(out["success_at_25_gred_policy"])
    assert out["success_at_100_inverse_only"] == 1.0 and out["success_at_50_inverse_only"] == 0.0
    # capped to max_steps: the keys keep k, budgets past max_steps give the success rate
    capped = success_at_k({"planner": [3, 20, None, 7]}, max_steps=20)
    assert capped == {"success_at_25_planner": 0.75, "success_at_50_planner": 0.75, "success_at_100_planner": 0.75}
    curve = success_curve([3, 30, None, 60], 100)
    assert curve.shape == (100,) and curve[1] == 0.0 and curve[2] == 0.25 and curve[29] == 0.5
    assert curve[-1] == 0.75 and np.all(np.diff(curve) >= 0)
    assert success_curve([float("nan"), 2.0], 3).tolist() == [0.0, 0.5, 0.5]


def test_plots_write_pngs(tmp_path):
    history = [{"env_frames": f, "expanded_per_step_dijkstra": 40.0 + f / 100, "expanded_per_step_astar": 10.0,
                "expanded_per_step_uvpn_star": 2.0 if f else float("nan"), "success_planner": 0.5}
               for f in (0, 1000, 2000)]
    p = plot_planning_cost_curve(history, tmp_path / "planning_cost_curve.png")
    assert p.exists() and p.stat().st_size > 1000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_planning_cost_curve([], tmp_path / "empty.png").exists()
    q = plot_success_vs_steps({"planner": [3, 30, None], "inverse_only": [None]}, 50, tmp_path / "succ.png")
    assert q.exists() and q.stat().st_size > 1000


def test_plot_graph_with_pruned(tmp_path):
    from uvpn_rl.envs.maze import MazeEnv

    env = MazeEnv("c_maze", batch_size=[1], image_size=32)
    g = EpisodicMemoryGraph(8, max_degree=3, r_max=10.0)
    g.bulk_load(square_td())
    g.prune([0, 1], [1, 0], soft=True)  # the bottom pair, both directions disabled
    g.prune([2], [3], soft=True)  # one direction only: 3 -> 2 still enabled
    (ps, pd), label = pruned_positions(g)
    if not hasattr(g, "blocked_pairs"):
        assert label == "soft-disabled edges"
        got = {(tuple(a), tuple(b)) for a, b in zip(ps.tolist(), pd.tolist())}
        assert got == {((-0.5, -0.5), (0.5, -0.5)), ((0.5, -0.5), (-0.5, -0.5)), ((-0.5, 0.5), (0.5, 0.5))}
    p = plot_graph(g, None, env, None, None, tmp_path / "graph_pruned.png", pruned=(ps, pd), pruned_label=label)
    assert p.exists() and p.stat().st_size > 1000


def test_run_episodes_first_arrival_steps():
    from uvpn_rl.envs.maze import MazeEnv
    from uvpn_rl.trainers.evaluation import run_episodes

    env = MazeEnv("open", batch_size=[3], max_steps=20)
    starts = torch.tensor([[0.0, 0.0], [0.0, 0.0], [-0.5, 0.3]])
    goals = torch.tensor([[0.45, 0.0], [0.0, 0.5], [0.25, 0.3]])

    def east(td):  # always move +x (direction 0)
        return td.set("action", torch.zeros(td.batch_size, dtype=torch.long))

    res = run_episodes(env, east, TensorDict(position=starts, goal_position=goals, batch_size=[3]), 10)
    steps = res["episode_steps"]
    assert steps[0] == 4 and math.isnan(steps[1]) and steps[2] == 7
    assert res["success"] == pytest.approx(2 / 3) and res["steps"] == pytest.approx(5.5)
    assert res["success_mask"].tolist() == [True, False, True]
    listed = [None if not np.isfinite(v) else int(v) for v in steps.tolist()]
    assert success_at_k({"east": listed}, 10, ks=(5, 25)) == {"success_at_5_east": pytest.approx(1 / 3),
                                                               "success_at_25_east": pytest.approx(2 / 3)}
