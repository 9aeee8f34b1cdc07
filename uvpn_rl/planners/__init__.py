"""Planners on the episodic memory graph (TensorDict modules) and the policies that act on their plans."""

from .collection import REPORT_KEYS, FollowerFactory, GraphMirror, PlanCollectionPolicy
from .factory import LowLevel, PlannerConfig, make_plan_following, make_planner
from .graph_planner import PLAN_KEYS, GraphPlanner, HeuristicGoal
from .plan_following import PlanFollowingPolicy
from .policies import BASELINES, Baseline, GoalReachingPolicy, make_baseline_policy

__all__ = ["GraphPlanner", "HeuristicGoal", "PlanFollowingPolicy", "PLAN_KEYS", "PlannerConfig", "LowLevel",
           "make_planner", "make_plan_following", "GraphMirror", "PlanCollectionPolicy", "FollowerFactory",
           "REPORT_KEYS", "GoalReachingPolicy", "Baseline", "BASELINES", "make_baseline_policy"]
