"""Planner factories from the ``planner`` config slice: one place that turns :class:`PlannerConfig` into a
:class:`GraphPlanner` or a :class:`PlanFollowingPolicy` (evaluation, planner-driven collection, experiments)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List

from .._config import Choice, as_config, check
from ..graph import EpisodicMemoryGraph, Priority
from ..graph.search import GoalTest
from .graph_planner import GraphPlanner, HeuristicGoal
from .plan_following import PlanFollowingPolicy

__all__ = ["LowLevel", "PlannerConfig", "make_planner", "make_plan_following"]


class LowLevel(Choice):
    """Waypoint -> action network of plan following (``planner.low_level``)."""

    inverse = "inverse"  # the inverse model
    advantage = "advantage"  # the UVPN advantage head
    model = "model"  # greedy through the latent model, in V's or the local metric's embedding (algo.model_space;
    #                   algo.model_steps > 0)


@dataclass
class PlannerConfig:
    """Planning and plan following (``planner``; its options are the priorities)."""

    priority: Priority = Priority.uvpn_star  # bfs | dijkstra | greedy | astar | uvpn | uvpn_star
    heuristic_weight: float = 1.0  # w in D + w * H
    heuristic_goal: HeuristicGoal = HeuristicGoal.observation  # uvpn / uvpn_star: V toward the goal observation
    #   (observation) or toward the goal vertex, where the search ends (vertex: fewer expansions, but collection
    #   planned so gave a lower planner success on the C-maze, docs/acting.md)
    goal_test: GoalTest = GoalTest.pop  # stop the search when the goal is: pop (popped, exact) |
    #   generate (paper Fig. 5)
    low_level: LowLevel = LowLevel.inverse  # waypoint -> action: inverse (inverse model) | advantage (UVPN head) |
    #   model (one-step greedy through the latent model, modules.LatentModel, in V's embedding or the local metric's:
    #   algo.model_space; needs algo.model_steps > 0)
    fail_steps: int = 4  # a waypoint not reached within this many steps: the edge is pruned
    reach_radius: float = 0.5  # local-metric distance that counts as reaching a waypoint
    prune_radius: float = 0.0  # a failure also prunes u's other out-edges ending this close to w (0: only u->w)
    evict_after: int = 2  # a vertex the agent failed to reach from this many vertices is removed (0: never);
    #                       evaluation restores the graph afterwards; collection workers evict in their own copy only
    stall_steps: int = 6  # no shorter remaining plan for this many steps: prune its first edge (0: off)
    horizon: float = 1.0  # low-level target: the farthest plan vertex within this path length (0: next vertex)
    prune: bool = True  # prune failed edges in the shared graph
    soft_prune: bool = False  # count failures, disable after graph.fail_threshold, restore on success
    prune_abandoned: bool = False  # an attempt at u -> w also fails when the agent left u, missed w, and its next
    #   plan does not head on to w (worlds of discrete moves: streets, where a shortcut between look-alike views
    #   is otherwise never charged, since each move lands on a view and the waypoint clock restarts)
    cache_plans: bool = True  # reuse the cached plan while the agent follows it (repair instead of re-plan)
    mark_visited: bool = True  # mark traversed edges visited (mask reset with the goal)
    edge_actions: bool = False  # a plan's first edge that was walked is taken with its recorded action, not the
    #   low level's (episodic control; worlds of discrete moves, where one move lands on a vertex: streets)
    target_rest_dims: List[int] = field(default_factory=list)  # observation dims zeroed in the low-level target
    #   (dm-control state: the velocities; goals are given at rest, so the low level heads for the vertex's place)
    target_rest_frames: int = 1  # k > 1: a low-level target of k stacked frames (env.frame_stack) taken at rest,
    #   every frame its latest (dm-control pixels, as target_rest_dims for states)

    def __post_init__(self) -> None:
        self.priority = Priority.parse(self.priority, "planner.priority")
        self.goal_test = GoalTest.parse(self.goal_test, "planner.goal_test")
        self.low_level = LowLevel.parse(self.low_level, "planner.low_level")
        self.heuristic_goal = HeuristicGoal.parse(self.heuristic_goal, "planner.heuristic_goal")
        check(self.fail_steps >= 1, f"planner.fail_steps must be >= 1, got {self.fail_steps}")
        check(self.heuristic_weight >= 0, f"planner.heuristic_weight must be >= 0, got {self.heuristic_weight}")
        for k in ("reach_radius", "prune_radius", "horizon"):
            check(getattr(self, k) >= 0, f"planner.{k} must be >= 0, got {getattr(self, k)}")
        check(self.target_rest_frames >= 1, f"planner.target_rest_frames must be >= 1, got {self.target_rest_frames}")
        for k in ("evict_after", "stall_steps"):
            check(getattr(self, k) >= 0, f"planner.{k} must be >= 0, got {getattr(self, k)}")


def make_planner(cfg: Any, graph: EpisodicMemoryGraph, embed, *, value=None, priority: str | Priority | None = None,
                 observation_key="observation", goal_key="goal", chunk_size: int = 4096,
                 goal_test: str | GoalTest | None = None) -> GraphPlanner:
    """A :class:`GraphPlanner` on ``graph`` from the ``planner`` slice (``priority`` and ``goal_test`` override
    the config's). Vertices store the observations under ``observation_key``."""
    p = as_config(cfg, PlannerConfig)
    return GraphPlanner(graph, embed, value=value, priority=priority or p.priority,
                        heuristic_weight=p.heuristic_weight, observation_key=observation_key, goal_key=goal_key,
                        vertex_observation_key=observation_key, chunk_size=chunk_size,
                        goal_test=goal_test or p.goal_test, heuristic_goal=p.heuristic_goal)


def make_plan_following(cfg: Any, planner: GraphPlanner, low_level, *, num_envs: int, active_key=None,
                        **overrides) -> PlanFollowingPolicy:
    """A :class:`PlanFollowingPolicy` over ``planner`` from the ``planner`` slice; ``overrides`` replace single
    arguments (e.g. ``prune=False``). ``low_level``: the network :attr:`PlannerConfig.low_level` names."""
    p = as_config(cfg, PlannerConfig)
    kwargs = dict(fail_steps=p.fail_steps, reach_radius=p.reach_radius, horizon=p.horizon, stall_steps=p.stall_steps,
                  prune=p.prune, prune_radius=p.prune_radius, evict_after=p.evict_after, soft_prune=p.soft_prune,
                  prune_abandoned=p.prune_abandoned, cache_plans=p.cache_plans, mark_visited=p.mark_visited,
                  edge_actions=p.edge_actions,
                  target_rest_dims=tuple(p.target_rest_dims), target_rest_frames=p.target_rest_frames)
    unknown = sorted(set(overrides) - set(kwargs))
    if unknown:
        raise ValueError(f"unknown plan-following arguments {unknown}; expected some of {sorted(kwargs)}")
    kwargs.update(overrides)
    return PlanFollowingPolicy(planner, low_level, num_envs=num_envs, active_key=active_key, **kwargs)
