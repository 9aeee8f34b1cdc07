"""The street domain: real street networks as views, the env, its oracle, and the paper's goal test."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import networkx as nx
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import check_env_specs

pytest.importorskip("momepy")
pytest.importorskip("pyrosm")

from tests.fuzzing import BYTE_MUTATIONS, mutate_bytes
from uvpn_rl.envs import STREET_GYM_ID, StreetEnv, make_env  # noqa: E402
from uvpn_rl.envs.streets import load_street_map  # noqa: E402
from uvpn_rl.graph import EpisodicMemoryGraph  # noqa: E402


def _grid_graphml(path, n=4, block=50.0, offset=(0.0, 0.0), crs="+proj=utm +zone=18 +units=m"):
    """An n x n street grid (blocks of ``block`` metres) as an OSMnx-style GraphML file."""
    G = nx.MultiDiGraph(crs=crs)
    for i in range(n):
        for j in range(n):
            G.add_node(f"{i}_{j}", x=str(offset[0] + i * block), y=str(offset[1] + j * block))
    for i in range(n):
        for j in range(n):
            for di, dj, name in ((1, 0, f"street {j}"), (0, 1, f"avenue {i}")):
                if i + di < n and j + dj < n:
                    G.add_edge(f"{i}_{j}", f"{i + di}_{j + dj}", name=name, length=str(block))
                    G.add_edge(f"{i + di}_{j + dj}", f"{i}_{j}", name=name, length=str(block))
    nx.write_graphml(G, path)
    return str(path)


def test_shipped_cities_and_user_files(tmp_path):
    m = load_street_map("manhattan", 10.0)
    assert 600 <= m.num_views <= 1000, m.num_views
    lens = m.lengths[m.neighbours >= 0]
    assert lens.min() >= 4.9 and lens.max() <= 16.0  # views about 10 m apart along the streets
    assert np.isfinite(m.distances_from([0])).all()  # one connected component
    h = load_street_map("helsinki", 10.0, 1500)
    assert 1300 <= h.num_views <= 1900, h.num_views
    # a user's GraphML: a 4 x 4 grid of 50 m blocks holds 24 streets of 5 views' spacing
    g = load_street_map(_grid_graphml(tmp_path / "grid.graphml"), 10.0)
    assert g.num_views == 16 + 24 * 4
    assert math.isclose(g.total_length(), 24 * 50.0, rel_tol=1e-9)
    # the oracle is the shortest path along the streets: L1 on a grid
    a, _ = g.nearest(np.array([[0.0, 0.0]]))
    b, _ = g.nearest(np.array([[150.0, 100.0]]))
    assert g.geodesic(a, b)[0] == pytest.approx(250.0)
    with pytest.raises(ValueError, match="unknown street map 'atlantis'"):
        load_street_map("atlantis")


def test_every_street_link_can_be_walked_both_ways():
    """Two streets 20 degrees apart leave a junction within one heading's bin: the junction's headings are then
    assigned one to each street, so the oracle's every link is a move (else one street is never entered there)."""
    from uvpn_rl.envs.streets import StreetMap

    angles = (0, 20, 90, 135, 180, 270)
    xy = {"c": (0.0, 0.0), **{f"e{a}": (30 * math.cos(math.radians(a)), 30 * math.sin(math.radians(a)))
                              for a in angles}}
    edges = [("c", f"e{a}", np.array([xy["c"], xy[f"e{a}"]]), f"street {a}") for a in angles]
    m = StreetMap.build("star", xy, edges, spacing=10.0)
    T = m.transitions(8)
    links = [(i, int(j)) for i in range(m.num_views) for j in m.neighbours[i] if j >= 0]
    assert len(links) == 2 * len(angles) * 3
    assert all((T[i] == j).any() for i, j in links)
    junction = int(np.argmax((m.neighbours >= 0).sum(1)))
    assert sorted(set(T[junction].tolist()) - {junction}) == sorted(int(j) for j in m.neighbours[junction] if j >= 0)


def test_every_process_builds_the_same_views():
    # workers and learner build their maps in separate processes: the views must not depend on hash seeds
    import hashlib
    import os
    import subprocess
    import sys

    code = ("import hashlib; from uvpn_rl.envs.street import StreetEnv; e = StreetEnv('manhattan'); "
            "print(hashlib.md5(e._obs_table.numpy().tobytes()).hexdigest())")
    out = {subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONHASHSEED": str(h)},
                          capture_output=True, text=True, check=True).stdout.strip() for h in (1,)}
    local = StreetEnv("manhattan")
    assert out == {hashlib.md5(local._obs_table.numpy().tobytes()).hexdigest()}


def test_env_specs_actions_and_observations_without_coordinates(tmp_path):
    for mode in ("state", "pixels"):
        env = make_env({"kind": "street", "city": "manhattan", "obs_mode": mode, "step_size": 10.0, "num_envs": 3})
        check_env_specs(env)
    path = _grid_graphml(tmp_path / "a.graphml")
    shifted = _grid_graphml(tmp_path / "b.graphml", offset=(1234.0, -987.0))
    e1, e2 = StreetEnv(path, batch_size=[2]), StreetEnv(shifted, batch_size=[2])
    # observations are what the agent sees: the same street layout elsewhere looks the same
    assert torch.equal(e1._obs_table, e2._obs_table)
    # 8 bearings x 3 rings x 3 colour channels, for the streets and for the landmarks, plus the street's own colour
    assert e1._obs_table.shape[1] == 147 and e1._obs_table.std(0).mean() > 0.05  # and places differ
    # heading east (action 0) moves one view along the street; south from the bottom row is blocked
    td = e1.reset(TensorDict(position=torch.tensor([[0.0, 0.0], [0.0, 0.0]]),
                             goal_position=torch.tensor([[10.0, 0.0], [150.0, 150.0]]), batch_size=[2]))
    nxt = e1.step(td.set("action", torch.tensor([0, 6])))["next"]
    assert nxt["position"].tolist() == [[10.0, 0.0], [0.0, 0.0]]
    assert nxt["success"].squeeze(-1).tolist() == [True, False] and nxt["reward"].squeeze(-1).tolist() == [0.0, -1.0]
    with pytest.raises(ValueError, match=r"start position \[500.0, 500.0\] \(row 1\) is .* m from the nearest street"):
        e1.reset(TensorDict(position=torch.tensor([[0.0, 0.0], [500.0, 500.0]]), batch_size=[2]))
    with pytest.raises(ValueError, match="street env.action_mode must be 'discrete'"):
        make_env({"kind": "street", "action_mode": "continuous"})
    g = gym.make(STREET_GYM_ID, city=path)
    obs, info = g.reset(seed=0)
    assert obs["observation"].shape == (147,) and obs["goal"].shape == (147,)
    obs, r, term, trunc, info = g.step(0)
    assert r in (-1.0, 0.0)


def test_paper_goal_test_stops_when_the_goal_is_generated():
    # 0 -> 1 -> 3 (the goal) and 0 -> 2, unit edges: popping the goal first expands 2 as well
    g = EpisodicMemoryGraph(4, max_degree=4, r_min=0.0, r_max=0.0)
    g.set(torch.arange(4), TensorDict(embedding=torch.zeros(4, 2), batch_size=[4]))
    g.add_edges(np.array([0, 0, 1]), np.array([1, 2, 3]), np.ones(3), kind="metric")
    s, t = torch.tensor([0, 2]), torch.tensor([3, 2])
    pop = g.plan(s, t, "dijkstra", record=True)
    gen = g.plan(s, t, "dijkstra", goal_test="generate", record=True)
    assert pop["path"][0].tolist() == gen["path"][0].tolist() == [0, 1, 3]
    assert pop["nodes_expanded"].tolist() == [3, 0] and gen["nodes_expanded"].tolist() == [2, 0]
    assert gen["path_hops"].tolist() == [2, 0] and gen["path_length"][0] == 2.0
    assert gen["search_state"][0].tolist() == [2, 2, 1, 1]  # 0, 1 expanded; 2 and the goal generated only
    assert pop["search_state"][0].tolist() == [2, 2, 2, 1]
    with pytest.raises(ValueError, match="unknown goal_test 'early'"):
        g.plan(s, t, "dijkstra", goal_test="early")


def test_a_shortcut_between_far_views_is_pruned_once_abandoned(tmp_path):
    """Each move lands on a view, so an agent sent through a false shortcut u -> w steps to a neighbour of u,
    re-plans (often through u again) and no waypoint clock reaches fail_steps: only ``prune_abandoned`` charges
    the shortcut, and only it."""
    from uvpn_rl.planners import GraphPlanner, PlanFollowingPolicy

    env = StreetEnv(_grid_graphml(tmp_path / "grid.graphml", n=4, block=50.0), max_steps=200)
    smap, nxt = env.map, torch.as_tensor(env.map.transitions(8))
    pos = torch.as_tensor(smap.positions, dtype=torch.float32)
    V = len(pos)

    class Embed(torch.nn.Module):  # the place itself (an exact metric: one view spacing is one step)
        def embed(self, obs):
            return obs / 10.0

    class Oracle(TensorDictModuleBase):  # the move whose next view lies nearest the target
        in_keys, out_keys = ["observation", "waypoint"], ["scores"]

        def forward(self, td):
            v = torch.as_tensor(smap.nearest(td["observation"].numpy())[0])
            td.set("scores", -(pos[nxt[v]] - td["waypoint"][:, None]).norm(dim=-1))
            return td

    src = torch.tensor([v for v in range(V) for w in set(nxt[v].tolist()) if w != v])
    dst = torch.tensor([w for v in range(V) for w in set(nxt[v].tolist()) if w != v])
    start, goal = int(smap.nearest(np.array([[0.0, 0.0]]))[0][0]), int(smap.nearest(np.array([[150.0, 150.0]]))[0][0])
    u = int(smap.nearest(np.array([[10.0, 0.0]]))[0][0])
    w = int(smap.nearest(np.array([[150.0, 140.0]]))[0][0])  # 280 m along the streets, one "step" in the graph
    outcome = {}
    for abandon in (False, True):
        g = EpisodicMemoryGraph(V, max_degree=8, r_max=0.0, trajectory_edges=False)
        g.set(torch.arange(V), TensorDict(observation=pos, position=pos, embedding=pos / 10.0, batch_size=[V]))
        g.add_edges(src, dst, torch.ones(len(src)), kind="metric")
        g.add_edges([u], [w], [1.0], kind="metric")
        pol = PlanFollowingPolicy(GraphPlanner(g, Embed(), priority="dijkstra"), Oracle(), num_envs=1,
                                  fail_steps=4, reach_radius=0.1, prune_abandoned=abandon)
        td = env.reset(TensorDict(position=pos[[start]], goal_position=pos[[goal]], batch_size=[1]))
        pruned, steps = set(), 0
        while not bool(td["success"]) and steps < 120:
            step = pol(TensorDict(observation=td["position"], goal=td["goal_position"], batch_size=[1]))
            pruned |= set(pol.last_pruned)
            td = env.step(td.set("action", step["action"]))["next"]
            steps += 1
        outcome[abandon] = (bool(td["success"]), steps, pruned, bool(g.edge_usable([u], [w])[0]))
    success, steps, pruned, usable = outcome[True]
    assert success and pruned == {(u, w)} and not usable  # the shortcut, and nothing real, was pruned
    assert steps <= 32  # 300 m of streets: 30 moves, plus the one into the shortcut and back
    assert outcome[False][3] and not outcome[False][2]  # without it the shortcut is never charged


def test_walked_moves_are_taken_with_their_recorded_action(tmp_path):
    """Episodic control (``edge_actions``): a low level that errs on some moves (deterministically, as an argmax
    does) makes the agent fail the same real street link at every attempt, and ``fail_threshold`` attempts later the
    link is pruned for good; the graph's walked edges carry the action that walked them, and taking it costs no
    failure."""
    from uvpn_rl.planners import GraphPlanner, PlanFollowingPolicy

    env = StreetEnv(_grid_graphml(tmp_path / "grid.graphml", n=2, block=50.0), max_steps=100)  # one block, a ring
    smap, T = env.map, env.map.transitions(8)
    pos = torch.as_tensor(smap.positions, dtype=torch.float32)
    V = len(pos)

    class Embed(torch.nn.Module):
        def embed(self, obs):
            return obs / 10.0

    class Wrong(TensorDictModuleBase):  # the move toward the target, but a blocked one at every second view
        in_keys, out_keys = ["observation", "waypoint"], ["scores"]

        def forward(self, td):
            v = torch.as_tensor(smap.nearest(td["observation"].numpy())[0])
            sc = -(pos[torch.as_tensor(T)[v]] - td["waypoint"][:, None]).norm(dim=-1)
            blocked = torch.as_tensor(T)[v] == v[:, None]
            sc = torch.where(blocked & (v % 2 == 0)[:, None], torch.full_like(sc, 1e9), sc)
            td.set("scores", sc)
            return td

    moves = [(v, a, int(T[v, a])) for v in range(V) for a in range(8) if T[v, a] != v]
    start, goal = int(smap.nearest(np.array([[0.0, 0.0]]))[0][0]), int(smap.nearest(np.array([[50.0, 50.0]]))[0][0])
    outcome = {}
    for known in (False, True):
        g = EpisodicMemoryGraph(V, max_degree=8, trajectory_degree=8, r_max=0.0, trajectory_edges=False,
                                fail_threshold=3)
        g.set(torch.arange(V), TensorDict(observation=pos, position=pos, embedding=pos / 10.0, batch_size=[V]))
        g.add_edges([m[0] for m in moves], [m[2] for m in moves], [1.0], action=[m[1] for m in moves],
                    kind="trajectory")
        pol = PlanFollowingPolicy(GraphPlanner(g, Embed(), priority="dijkstra"), Wrong(), num_envs=1, fail_steps=2,
                                  reach_radius=0.1, soft_prune=True, edge_actions=known)
        td = env.reset(TensorDict(position=pos[[start]], goal_position=pos[[goal]], batch_size=[1]))
        steps = 0
        while not bool(td["success"]) and steps < 60:
            step = pol(TensorDict(observation=td["position"], goal=td["goal_position"], batch_size=[1]))
            td = env.step(td.set("action", step["action"]))["next"]
            steps += 1
        outcome[known] = (bool(td["success"]), steps, pol.total_pruned)
    assert outcome[True] == (True, 10, 0)  # 100 m of streets, 10 moves, nothing charged
    assert not outcome[False][0] and outcome[False][2] > 0  # the low level's mistakes cut the ring


@pytest.mark.slow
def test_the_loop_learns_a_small_city(tmp_path):
    from uvpn_rl.trainers import UVPNTrainer

    city = _grid_graphml(tmp_path / "grid.graphml", n=5, block=40.0)  # 145 views
    cfg = {"run_dir": str(tmp_path / "run"), "iterations": 4, "progress": False, "plots": False, "threads": 1,
           "seed": 0,
           "env": {"kind": "street", "city": city, "step_size": 10.0, "num_envs": 8, "max_steps": 30},
           "collector": {"kind": "single", "frames_per_batch": 800},
           "graph": {"capacity": 400, "skip_duplicates": True, "r_max": 1.2, "trajectory_degree": 8,
                     "reverse_trajectory": True, "fail_threshold": 3},  # as env=street_manhattan
           "planner": {"prune_abandoned": True, "stall_steps": 0, "evict_after": 0},
           "algo": {"hidden": 64, "metric_steps": 300, "value_steps": 200, "uvpn_steps": 40, "inverse_steps": 100,
                    "gred_steps": 10, "gred_paths": 8, "batch_size": 128},
           "eval": {"num_pairs": 20, "value_pairs": 300, "max_steps": 100, "priorities": ["dijkstra", "uvpn_star"]}}
    s = UVPNTrainer(cfg).train()
    print({k: round(v, 3) for k, v in s.items() if isinstance(v, float) and not k.startswith("success_at")})
    # measured (seed 0): r 0.94, planner 1.00 (random 0.10), corner plans 1.03x the shortest street path, UVPN*
    # 2.2 nodes expanded per step against Dijkstra's 5.1 (with the novelty writer and the stall rule, as before
    # this config: r 0.82, planner 0.55, plans 1.16x)
    assert s["value_pearson_r"] > 0.85  # V against the street distance
    assert s["success_planner"] >= 0.8 and s["success_planner"] > s["success_random"] + 0.5
    assert s["corner_plan_length_ratio_dijkstra"] < 1.15
    assert s["corner_expanded_per_step_uvpn_star"] < s["corner_expanded_per_step_dijkstra"]
    assert {"corner_expanded_per_step_astar_l1", "corner_expanded_per_step_astar_geodesic",
            "corner_generated_per_step_uvpn_star_generate",
            "embedding_procrustes_error_m"} <= set(s)


@pytest.fixture(scope="module")
def grid_graphml_bytes(tmp_path_factory):
    return Path(_grid_graphml(tmp_path_factory.mktemp("g") / "grid.graphml", n=3, block=40.0)).read_bytes()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_graphml_loads_or_fails_naming_the_file(tmp_path_factory, grid_graphml_bytes, data):
    """A mutated street GraphML (bytes cut, flipped or spliced; a coordinate made huge, NaN or text) either builds a
    valid map or raises one ValueError naming the file, within seconds."""
    import re
    import time

    from uvpn_rl.envs import streets

    text = grid_graphml_bytes.decode()
    kind = data.draw(st.sampled_from(["truncate", "flip", "splice", "coordinate"]))
    if kind in BYTE_MUTATIONS:
        raw = mutate_bytes(grid_graphml_bytes, data, kind, max_insert=32)
    else:
        values = list(re.finditer(r'<data key="d\d+">(-?[0-9.]+)</data>', text))
        m = values[data.draw(st.integers(0, len(values) - 1))]
        new = data.draw(st.sampled_from(["1e300", "nan", "inf", "abc", "-1e12", ""]))
        raw = (text[: m.start(1)] + new + text[m.end(1):]).encode()
    path = tmp_path_factory.mktemp("fuzz") / "city.graphml"
    path.write_bytes(raw)
    t0 = time.perf_counter()
    try:
        smap = streets.load_street_map.__wrapped__(str(path), 10.0)
    except ValueError as e:
        assert str(path) in str(e) and "\n" not in str(e), e
    else:
        assert smap.num_views >= 2 and np.isfinite(smap.positions).all()
    assert time.perf_counter() - t0 < 5
    assert path.read_bytes() == raw
