"""Planners on the episodic memory graph (TensorDict modules) and the policies that act on their plans."""

from .graph_planner import PLAN_KEYS, GraphPlanner, PlanFollowingPolicy
from .policies import ExploringPlanPolicy, GoalReachingPolicy, make_baseline_policy

__all__ = ["GraphPlanner", "PlanFollowingPolicy", "PLAN_KEYS", "GoalReachingPolicy", "ExploringPlanPolicy",
           "make_baseline_policy"]
