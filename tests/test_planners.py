"""Planner modules on a hand-built graph: TensorDict composition, a collector, pruning and plan repair."""

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.collectors import Collector

from uvpn_rl.envs import MazeEnv
from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph
from uvpn_rl.planners import GoalReachingPolicy, GraphPlanner, PlanFollowingPolicy

SCALE = 10.0  # local-metric units per arena unit: one move of 0.1 is one step


class Embed(torch.nn.Module):
    def embed(self, obs):
        return obs * SCALE


class TowardTarget(TensorDictModuleBase):
    """An oracle low level: scores the 8 compass moves by their alignment with (target - observation)."""

    def __init__(self, first="observation", second="waypoint"):
        super().__init__()
        self.in_keys, self.out_keys = [first, second], ["scores"]
        ang = torch.arange(8) * (2 * math.pi / 8)
        self.dirs = torch.stack([ang.cos(), ang.sin()], -1)

    def scores(self, x, y):
        return (y - x) @ self.dirs.T

    def forward(self, td):
        td.set("scores", self.scores(td.get(self.in_keys[0]), td.get(self.in_keys[1])))
        return td


def grid_graph(layout="c_maze", spacing=0.1, r_max=1.5, num_masks=4):
    env = MazeEnv(layout, batch_size=[1])
    xs = torch.arange(-0.95, 0.96, spacing)
    pts = torch.stack(torch.meshgrid(xs, xs, indexing="xy"), -1).reshape(-1, 2)
    pts = pts[env.in_free_space(pts)]
    g = EpisodicMemoryGraph(len(pts), max_degree=8, r_max=r_max, num_masks=num_masks, trajectory_edges=False)
    w = DensityEvictionWriter()
    w.register_storage(g)
    w.extend(TensorDict(observation=pts, position=pts, embedding=pts * SCALE, batch_size=[len(pts)]))
    return env, g, pts


def test_planner_in_sequential_inside_collector():
    env, g, _ = grid_graph("c_maze")
    planner = GraphPlanner(g, Embed(), priority="dijkstra")
    low = TowardTarget()

    class Act(TensorDictModuleBase):
        in_keys, out_keys = ["observation", "waypoint"], ["action"]

        def forward(self, td):
            return td.set("action", low.scores(td["observation"], td["waypoint"]).argmax(-1))

    policy = TensorDictSequential(planner, Act())
    assert set(policy.in_keys) == {"observation", "goal"}
    make = lambda: MazeEnv("c_maze", batch_size=[4], seed=0, max_steps=60)  # noqa: E731
    collector = Collector(make, policy, frames_per_batch=240, total_frames=240)
    batch = next(iter(collector))
    collector.shutdown()
    for k in ("waypoint", "waypoint_index", "plan_hops", "nodes_expanded", "nodes_generated", "reachable"):
        assert k in batch.keys()
    assert batch["reachable"].all()
    assert (batch["nodes_generated"] >= batch["nodes_expanded"]).all()
    assert batch["next", "success"].any(-2).float().mean() >= 0.75  # most episodes reach their goal


def test_priorities_agree_on_reachability_and_value_needs_a_net():
    env, g, pts = grid_graph("c_maze")
    with pytest.raises(ValueError, match="needs a trained value network"):
        GraphPlanner(g, Embed(), priority="uvpn_star")
    with pytest.raises(ValueError, match="unknown planner priority 'dfs'"):
        GraphPlanner(g, Embed(), priority="dfs")
    start, goal = torch.tensor([[-0.5, 0.5]]), torch.tensor([[-0.5, -0.5]])
    lengths = {}
    for prio in ("bfs", "dijkstra", "greedy", "astar"):
        td = GraphPlanner(g, Embed(), priority=prio)(TensorDict(observation=start, goal=goal, batch_size=[1]))
        assert td["reachable"].all()
        lengths[prio] = float(td["plan_length"])
        assert td["nodes_expanded"].item() >= 1
    assert lengths["astar"] == pytest.approx(lengths["dijkstra"])
    assert lengths["dijkstra"] / SCALE >= 2.2  # goes around the wall (the geodesic is ~2.36)


def test_value_heuristic_measures_toward_the_goal_vertex_or_the_goal_observation():
    from uvpn_rl.modules import DistanceValue

    env, g, pts = grid_graph("c_maze")
    value = DistanceValue(torch.nn.Linear(2, 2, bias=False))
    with torch.no_grad():
        value.encoder.weight.copy_(torch.eye(2) * SCALE)  # V = the straight-line distance in steps
    goal = torch.tensor([[-0.47, -0.52]])  # between grid vertices
    td = TensorDict(observation=torch.tensor([[-0.5, 0.5]]), goal=goal, batch_size=[1])
    by_vertex = GraphPlanner(g, Embed(), value=value, priority="uvpn_star", heuristic_goal="vertex")
    by_obs = GraphPlanner(g, Embed(), value=value, priority="uvpn_star")
    gi = by_vertex.localize(goal)
    h_v, h_o = by_vertex.heuristic(gi, goal), by_obs.heuristic(gi, goal)
    assert h_v[0, gi].item() == 0.0 and h_o[0, gi].item() > 0  # the search ends at the vertex: h is 0 there
    torch.testing.assert_close(h_v, value.distance_from_embeddings(pts[None] * SCALE, pts[gi][:, None] * SCALE))
    torch.testing.assert_close(h_o, value.distance_from_embeddings(pts[None] * SCALE, goal[:, None] * SCALE))
    assert float(by_vertex(td.clone())["plan_length"]) == pytest.approx(float(by_obs(td.clone())["plan_length"]))
    with pytest.raises(ValueError, match="unknown planner heuristic_goal 'goal'"):
        GraphPlanner(g, Embed(), value=value, priority="uvpn_star", heuristic_goal="goal")


def test_pruning_makes_the_next_plan_avoid_the_edge():
    env, g, pts = grid_graph("open")
    planner = GraphPlanner(g, Embed(), priority="dijkstra")
    td = TensorDict(observation=torch.tensor([[-0.55, 0.05]]), goal=torch.tensor([[0.55, 0.05]]), batch_size=[1])
    first = planner(td.clone())
    u, w = int(first["start_index"]), int(first["waypoint_index"])
    g.prune(u, w)
    second = planner(td.clone())
    res = planner.plan_indices(second["start_index"], second["goal_index"])
    path = res["path"][0, : int(res["path_hops"][0]) + 1].tolist()
    assert all((a, b) != (u, w) for a, b in zip(path[:-1], path[1:]))
    assert int(second["waypoint_index"]) != w


def test_plan_following_prunes_a_shortcut_through_a_wall_and_arrives():
    env, g, pts = grid_graph("c_maze", num_masks=2)
    # a false shortcut straight through the wall, as a stale memory would give
    top = int(torch.cdist(torch.tensor([[-0.45, 0.15]]), pts).argmin())
    bottom = int(torch.cdist(torch.tensor([[-0.45, -0.15]]), pts).argmin())
    g.add_edges([top, bottom], [bottom, top], [1.0, 1.0], kind="user")
    results = {}
    for prune in (True, False):
        gg = EpisodicMemoryGraph(g.capacity, max_degree=8, r_max=1.5, num_masks=2, trajectory_edges=False)
        gg.load_state_dict(g.state_dict())
        pol = PlanFollowingPolicy(GraphPlanner(gg, Embed(), priority="dijkstra"), TowardTarget(), num_envs=2,
                                  fail_steps=3, reach_radius=0.6, prune=prune)
        env = MazeEnv("c_maze", batch_size=[2], max_steps=200)
        td = env.reset(TensorDict(position=torch.tensor([[-0.45, 0.5], [-0.6, 0.6]]),
                                  goal_position=torch.tensor([[-0.45, -0.5], [-0.6, -0.6]]), batch_size=[2]))
        success = torch.zeros(2, dtype=torch.bool)
        for _ in range(150):
            td = env.step(pol(td))["next"]
            success |= td["success"].squeeze(-1)
        results[prune] = (success.all().item(), pol.total_pruned, pol.plans_reused)
    assert results[True][0] and results[True][1] >= 1  # pruned the shortcut, went around the wall
    assert not results[False][0]  # without pruning the agent keeps pushing into the wall
    assert results[True][2] > 0  # the cached plan was reused while the agent followed it


def test_plan_cache_saves_search_without_changing_the_outcome():
    outcome = {}
    for cache in (True, False):
        env, g, pts = grid_graph("c_maze", num_masks=4)
        pol = PlanFollowingPolicy(GraphPlanner(g, Embed(), priority="dijkstra"), TowardTarget(), num_envs=4,
                                  cache_plans=cache, reach_radius=0.6)
        env = MazeEnv("c_maze", batch_size=[4], max_steps=200, seed=3)
        td = env.reset()
        success = torch.zeros(4, dtype=torch.bool)
        for _ in range(80):
            td = env.step(pol(td))["next"]
            success |= td["success"].squeeze(-1)
        outcome[cache] = (success.float().mean().item(), pol.total_expanded, pol.plans_made)
    assert outcome[True][0] == outcome[False][0]
    assert outcome[True][1] < outcome[False][1] / 2


def test_goal_reaching_policy_random_and_epsilon():
    pol = GoalReachingPolicy(None, 8)
    td = pol(TensorDict(observation=torch.zeros(500, 2), goal=torch.ones(500, 2), batch_size=[500]))
    assert td["action"].unique().numel() == 8
    greedy = GoalReachingPolicy(TowardTarget("observation", "goal"), 8, epsilon=0.0)
    td = greedy(TensorDict(observation=torch.zeros(4, 2), goal=torch.ones(4, 2), batch_size=[4]))
    assert (td["action"] == 1).all()  # north-east
    with pytest.raises(ValueError, match="epsilon"):
        GoalReachingPolicy(None, 8, epsilon=1.5)


def test_cached_plan_is_dropped_when_its_edge_is_marked_visited():
    env, g, pts = grid_graph("open", num_masks=1)
    pol = PlanFollowingPolicy(GraphPlanner(g, Embed(), priority="dijkstra"), TowardTarget(), num_envs=1)
    td = TensorDict(observation=torch.tensor([[-0.55, 0.05]]), goal=torch.tensor([[0.55, 0.05]]), batch_size=[1])
    pol(td.clone())
    assert bool(pol(td.clone())["plan_reused"])  # same place, same goal: the cached plan serves
    path = pol._paths[0]
    g.mark_visited(int(path[0]), int(path[1]), mask_id=0)
    out = pol(td.clone())
    assert not bool(out["plan_reused"])  # the search skips visited edges, so the cache must not reuse it
    assert int(out["waypoint_index"]) != int(path[1])


def test_path_edge_weights_take_the_lightest_enabled_parallel_edge():
    env, g, pts = grid_graph("open")
    u, v = 0, int(g.neighbors(0)[0][0])
    metric_w = float(g.neighbors(0)[1][0])
    g.add_edges([u], [v], [metric_w + 5.0], kind="user")  # a second, heavier edge between the same pair
    assert g.path_edge_weights([u, v]).tolist() == pytest.approx([metric_w])
    assert g.path_edge_weights([u]).size == 0


# ------------------------------------------------------------------------------------ exploration type honoured
def _obs_goal(n=256, seed=0):
    gen = torch.Generator().manual_seed(seed)
    obs = torch.rand(n, 2, generator=gen) * 1.6 - 0.8
    goal = torch.rand(n, 2, generator=gen) * 1.6 - 0.8
    return TensorDict(observation=obs, goal=goal, batch_size=[n])


def test_goal_reaching_policy_honours_the_exploration_type():
    from tensordict.nn import InteractionType, set_interaction_type
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    pol = GoalReachingPolicy(TowardTarget("observation", "goal"), 8, beta=0.5, sample=True, epsilon=0.5)
    td = _obs_goal()
    greedy = TowardTarget("observation", "goal").scores(td["observation"], td["goal"]).argmax(-1)
    for t in (ExplorationType.DETERMINISTIC, ExplorationType.MODE):
        with set_exploration_type(t):
            a1, a2 = pol(td.clone())["action"], pol(td.clone())["action"]
        assert (a1 == a2).float().mean().item() == 1.0 and torch.equal(a1, greedy)
    with set_exploration_type(ExplorationType.RANDOM):
        a1, a2 = pol(td.clone())["action"], pol(td.clone())["action"]
    assert (a1 == a2).float().mean().item() < 0.7  # sampled + epsilon-uniform: the two calls differ
    # outside any block: as configured (sampled), as under RANDOM
    assert not torch.equal(pol(td.clone())["action"], pol(td.clone())["action"])
    # sample=False + epsilon: greedy only under DETERMINISTIC
    eps = GoalReachingPolicy(TowardTarget("observation", "goal"), 8, epsilon=0.5)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(eps(td.clone())["action"], greedy)
    assert not torch.equal(eps(td.clone())["action"], greedy)
    # a categorical action has no mean / median
    for t in (InteractionType.MEAN, InteractionType.MEDIAN):
        with set_interaction_type(t), pytest.raises(ValueError, match=f"exploration type {t.name} is not supported"):
            pol(td.clone())
    # the random baseline has no mode: uniform under every type
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert GoalReachingPolicy(None, 8)(td.clone())["action"].unique().numel() == 8


def test_plan_collection_policy_has_no_epsilon_under_deterministic():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from uvpn_rl.planners import GraphMirror, PlanCollectionPolicy

    _, g, _ = grid_graph("open")
    mirror = GraphMirror(g, {"observation": ((2,), torch.float32), "embedding": ((2,), torch.float32)})
    mirror.capture(g)

    def follower(graph, n):
        return PlanFollowingPolicy(GraphPlanner(graph, Embed(), priority="dijkstra"), TowardTarget(), num_envs=n,
                                   active_key="plan_active")

    def make():  # every row follows plans; heavy epsilon on the plan rows and in the learned policy
        learned = GoalReachingPolicy(TowardTarget("observation", "goal"), 8, sample=True, epsilon=0.5)
        return PlanCollectionPolicy(learned, mirror, follower, fraction=1.0, epsilon=0.9)

    td = _obs_goal(64, seed=1)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        o1, o2 = make()(td.clone()), make()(td.clone())
    assert o1["plan_row"].all()
    assert (o1["action"] == o2["action"]).float().mean().item() == 1.0
    plain = follower(mirror.restore(num_masks=64), 64)(td.clone().set("plan_active", torch.ones(64, dtype=torch.bool)))
    assert torch.equal(o1["action"], plain["action"])  # plain plan following, no uniform actions
    with set_exploration_type(ExplorationType.RANDOM):
        r1, r2 = make()(td.clone()), make()(td.clone())
    assert (r1["action"] == r2["action"]).float().mean().item() < 0.6
