"""Planning on the episodic memory graph as a TensorDict module (paper sections 3.1, 6.3).

:class:`GraphPlanner` localises an observation and a goal on the graph and plans between them with one of the
priorities of :class:`~uvpn_rl.graph.Priority`. Acting on the plan (re-planning, pruning, visited masks) is
:class:`~uvpn_rl.planners.PlanFollowingPolicy`'s job.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from .._config import Choice
from ..graph import EpisodicMemoryGraph, Priority
from ..graph.search import GoalTest

__all__ = ["GraphPlanner", "HeuristicGoal", "PLAN_KEYS"]

#: Keys a planner writes (besides the waypoint observation).
PLAN_KEYS = ("waypoint_index", "start_index", "goal_index", "plan_hops", "plan_length", "reachable",
             "nodes_expanded", "nodes_generated")


class HeuristicGoal(Choice):
    """What the value heuristic of ``uvpn`` / ``uvpn_star`` measures toward (``planner.heuristic_goal``)."""

    vertex = "vertex"  # the goal vertex, where the search ends (its phi is cached with every vertex's)
    observation = "observation"  # the goal observation itself


class _Embed(nn.Module):
    """Wraps a plain callable ``obs -> psi`` so that the planner always holds a module with ``embed``."""

    def __init__(self, fn) -> None:
        super().__init__()
        self.fn = fn

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        return self.fn(obs)


class GraphPlanner(TensorDictModuleBase):
    """Plan from the observation to the goal on an :class:`~uvpn_rl.graph.EpisodicMemoryGraph`.

    Both are localised on the nearest vertex by the local metric (its embedding ``psi``, cached per vertex in the
    graph's ``embedding_key``). The heuristic toward the goal vertex (:attr:`Priority.heuristic`):

    * ``bfs``, ``dijkstra``: none;
    * ``greedy``, ``astar``: the local-metric distance ``||psi_v - psi_goal||``;
    * ``uvpn``, ``uvpn_star``: the learned value ``V(v, goal) = ||phi_v - phi_goal||`` of a
      :class:`~uvpn_rl.modules.DistanceValue`, from value embeddings ``phi`` cached for all vertices in one batched
      pass (recomputed when the graph's vertices change, or on :meth:`refresh`). ``phi_goal`` is the goal
      observation's (``heuristic_goal="observation"``, the default) or the goal vertex's (``"vertex"``: the search
      ends there, so the heuristic then estimates the path length to it, as the local-metric heuristic does).

    The networks are sub-modules (``metric``, ``value``), so ``state_dict()``, ``.to()`` and weight sync reach them.

    In keys: ``[observation_key, goal_key]`` (``[*B, *obs]``). Out keys: ``waypoint_key`` (the next vertex's
    observation, ``[*B, *obs]``), ``"waypoint_index"``, ``"start_index"``, ``"goal_index"``, ``"plan_hops"`` (int64),
    ``"plan_length"`` (float32, sum of edge weights; inf when unreachable), ``"reachable"`` (bool),
    ``"nodes_expanded"`` and ``"nodes_generated"`` (int64), all ``[*B]``. When the start vertex is the goal vertex
    the waypoint is the goal vertex itself.

    Args:
        graph: the graph (vertex data must hold ``vertex_observation_key`` and the local-metric embedding).
        embed: the local metric (a module with ``embed``) or a callable ``obs -> psi``.
        value: a value network with ``embed`` and ``distance_from_embeddings``; needed by ``uvpn``/``uvpn_star``.
        priority: a :class:`~uvpn_rl.graph.Priority` or its name.
        heuristic_weight: ``w`` in ``D + w * H``.
        heuristic_goal: ``"observation"`` (default) or ``"vertex"``: what the value heuristic measures toward.
        goal_test: ``"pop"`` (stop when the goal is popped: exact) or ``"generate"`` (as soon as it is generated,
            the paper's Fig. 5 step 4); see :class:`~uvpn_rl.graph.search.GoalTest`.
        mask_key: optional key of an int64 ``[*B]`` entry choosing the visited-edge mask of each row.
        chunk_size: vertices per value-network call when caching ``phi``.
    """

    def __init__(self, graph: EpisodicMemoryGraph, embed, *, value=None, priority: str | Priority = "uvpn_star",
                 heuristic_weight: float = 1.0, observation_key: NestedKey = "observation",
                 goal_key: NestedKey = "goal", waypoint_key: NestedKey = "waypoint",
                 vertex_observation_key: NestedKey = "observation", mask_key: NestedKey | None = None,
                 chunk_size: int = 4096, goal_test: str = "pop", heuristic_goal: str = "observation") -> None:
        super().__init__()
        self.heuristic_goal = HeuristicGoal.parse(heuristic_goal, "planner heuristic_goal")
        priority = Priority.parse(priority, "planner priority")
        self.goal_test = GoalTest.parse(goal_test, "planner goal_test")
        if priority.heuristic == "value" and value is None:
            raise ValueError(f"planner priority {priority!r} needs a trained value network (value=None given); "
                             f"use one of {[p.value for p in Priority if p.heuristic != 'value']} without it")
        self.graph = graph
        self.metric = embed if isinstance(embed, nn.Module) and hasattr(embed, "embed") else _Embed(
            embed.embed if hasattr(embed, "embed") else embed)
        self.value = value
        self.priority = priority
        self.heuristic_weight = float(heuristic_weight)
        self.vertex_observation_key = vertex_observation_key
        self.mask_key = mask_key
        self.chunk_size = int(chunk_size)
        self.in_keys = [observation_key, goal_key] + ([mask_key] if mask_key is not None else [])
        self.out_keys = [waypoint_key, *PLAN_KEYS]
        self._phi: torch.Tensor | None = None
        self._phi_version = None

    # ---------------------------------------------------------------------------------------------- helpers
    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """The local-metric embedding ``psi`` of observations (what the graph caches per vertex)."""
        return self.metric.embed(obs)

    def refresh(self) -> None:
        """Forget cached value embeddings (call after the value network was trained)."""
        self._phi, self._phi_version = None, None

    def vertex_observations(self, index: torch.Tensor | None = None) -> torch.Tensor:
        """Observations stored at the vertex slots (all, or ``index``)."""
        return self.graph.vertex_data(self.vertex_observation_key, index)

    def value_embeddings(self) -> torch.Tensor:
        """``phi`` of every vertex slot ``[capacity, D]`` (dead slots hold stale values and are never reached)."""
        version = self.graph.vertex_data_version  # removals leave the live slots' phi valid
        if self._phi is None or self._phi_version != version:
            self._phi = self.graph.embed_vertices(self.value.embed, self.vertex_observation_key, self.chunk_size)
            self._phi_version = version
        return self._phi

    def localize(self, obs: torch.Tensor) -> torch.Tensor:
        """Nearest vertex ``[Q]`` of each observation ``[Q, *obs]`` by the local metric."""
        with torch.no_grad():
            idx, _ = self.graph.nearest(self.embed(obs))
        return idx[:, 0]

    def heuristic(self, goal_index: torch.Tensor, goal_obs: torch.Tensor) -> torch.Tensor | None:
        """Per-vertex heuristic toward each query's goal ``[Q, capacity]`` (None for bfs/dijkstra)."""
        if self.priority.heuristic == "value":
            phi = self.value_embeddings()
            if self.heuristic_goal == HeuristicGoal.vertex:
                phi_g = phi[goal_index]
            else:
                with torch.no_grad():
                    phi_g = self.value.embed(goal_obs)
            return self.value.distance_from_embeddings(phi.unsqueeze(0), phi_g.unsqueeze(1)).float()
        if self.priority.heuristic == "metric":
            psi = self.graph.vertex_data(self.graph.embedding_key)
            return torch.cdist(psi[goal_index].float(), psi.float())
        return None

    def plan_indices(self, start: torch.Tensor, goal: torch.Tensor, goal_obs: torch.Tensor | None = None,
                     mask_id=None, record: bool = False) -> TensorDictBase:
        """Plan between vertex indices ``[Q]``; ``goal_obs`` defaults to the goal vertices' observations. With
        ``record``, the result also holds ``"search_state"`` (see :func:`uvpn_rl.graph.search.plan`)."""
        if goal_obs is None:
            goal_obs = self.vertex_observations(goal)
        h = self.heuristic(goal, goal_obs)
        return self.graph.plan(start, goal, priority=self.priority, heuristic=h,
                               heuristic_weight=self.heuristic_weight, mask_id=mask_id, goal_test=self.goal_test,
                               record=record)

    # ---------------------------------------------------------------------------------------------- forward
    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.graph.num_vertices == 0:
            raise RuntimeError(f"{type(self).__name__}: the graph is empty (0 of {self.graph.capacity} vertices); "
                             f"insert observations before planning (the trainer plans from its first learn phase)")
        obs, goal = tensordict.get(self.in_keys[0]), tensordict.get(self.in_keys[1])
        batch = tensordict.batch_size
        flat_obs = obs.reshape(-1, *obs.shape[len(batch):])
        flat_goal = goal.reshape(-1, *goal.shape[len(batch):])
        mask = tensordict.get(self.mask_key).reshape(-1) if self.mask_key is not None else None
        s, g = self.localize(flat_obs), self.localize(flat_goal)
        res = self.plan_indices(s, g, flat_goal, mask_id=mask)
        hops = res["path_hops"]
        path = res["path"]
        nxt = torch.where(hops >= 1, path[:, 1] if path.shape[1] > 1 else g, g)
        nxt = torch.where(res["reachable"], nxt, g)
        wp_obs = self.vertex_observations(nxt)
        tensordict.set(self.out_keys[0], wp_obs.reshape(*batch, *wp_obs.shape[1:]))
        values = {"waypoint_index": nxt, "start_index": s, "goal_index": g, "plan_hops": hops,
                  "plan_length": res["path_length"].float(), "reachable": res["reachable"],
                  "nodes_expanded": res["nodes_expanded"], "nodes_generated": res["nodes_generated"]}
        for k, v in values.items():
            tensordict.set(k, v.reshape(batch))
        return tensordict
