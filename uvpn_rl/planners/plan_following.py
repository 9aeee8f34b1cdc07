"""Acting on plans over the episodic memory graph (paper sections 2.3 and 4): re-plan every step, prune the edges
the agent fails to traverse (causal structure learning), mark traversed edges visited, reset the visited mask
with the goal."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from ..modules.networks import at_rest
from .graph_planner import GraphPlanner

__all__ = ["PlanFollowingPolicy"]


class PlanFollowingPolicy(TensorDictModuleBase):
    """Re-plan every step, act toward the next waypoint, and repair the graph when an edge fails.

    Per env row ``b`` (``num_envs`` rows, one visited-edge mask each):

    1. localise on the graph and plan to the goal (a cached plan is reused when the agent is on it and none of
       its remaining edges changed: this *repair* skips the search; a pruned edge on the path forces a re-plan);
    2. if the agent was heading for waypoint ``w`` from vertex ``u`` for ``fail_steps`` steps without reaching it
       (its nearest vertex is not ``w``, and it is still localised at ``u`` or farther than ``reach_radius`` from
       ``w`` in the local metric), the
       edge ``u -> w`` is pruned in the shared graph at once (``soft_prune``: counted, disabled after the graph's
       ``fail_threshold`` failures) and the row re-plans;
       With ``stall_steps > 0``, a row whose remaining plan length has not shortened for that many steps (the
       agent oscillates between vertices, e.g. stale ones inside a new wall) also prunes its plan's first edge:
       the "no progress" test. With ``prune_radius > 0`` a failure also prunes the other out-edges of ``u``
       ending within that local-metric distance of ``w``. With ``evict_after = k > 0`` a vertex that the agent
       failed to reach from ``k`` different vertices is removed from the graph (a memory of a place that a new
       wall now covers; the agent would otherwise keep localising onto it). With ``prune_abandoned`` (for worlds of
       discrete moves, where each move lands on a vertex: street views), an attempt at ``u -> w`` also fails
       when the agent left ``u``, is not at ``w`` and its next plan does not head on to ``w``: a shortcut the
       metric proposed between places that look alike (the agent steps to a neighbouring view, re-plans,
       often through the shortcut again, and no clock ever reaches ``fail_steps``; the stall rule would then
       prune whichever edge is first at that moment, often a real one).
    3. an edge reached in time is marked visited in the row's mask (so plans do not cycle) and, in soft mode,
       recorded as a success;
    4. the action comes from ``low_level(observation, target)`` (an inverse model or an advantage head: the
       argmax of its scores); with no path, toward the goal itself. With ``edge_actions`` (episodic control, for
       worlds of discrete moves where one move lands on a vertex: street views), a plan whose first edge
       ``u -> w`` was walked, i.e. carries the action that walked it (the graph's tabular transition model,
       :meth:`~uvpn_rl.graph.EpisodicMemoryGraph.edge_action`), takes that action instead: the low level's
       mistakes on known moves then cost no failure (a deterministic low level repeats its mistake at each
       attempt, and ``fail_threshold`` attempts later a real street link is pruned for good). The target is the
       waypoint ``w`` (the next vertex) or, with ``horizon > 0``, the farthest vertex of the plan within that path
       length (local-metric units) from the agent's vertex: a target about one step away suits an inverse model
       trained on one-step transitions better than a vertex a fraction of a step away. Failure then means not
       reaching the target, and the edge pruned is still the plan's first edge ``u -> w``. With ``target_rest_dims``
       those observation dims of a vertex target are zeroed (dm-control state observations: the velocities, so that the
       low level heads for the vertex's place at rest, as it does for a goal); with ``target_rest_frames`` k > 1
       a target of k stacked frames is taken at rest (every frame its latest, :func:`~uvpn_rl.modules.at_rest`).

    Cached plans are dropped when vertices are written; after ``rebuild_metric_edges`` call :meth:`reset_state`.
    The mask of a row is reset when its goal changes. In keys: the planner's. Out keys: the planner's plus
    ``action_key`` (int64 ``[B]``), ``"edges_pruned"`` (int64 ``[B]``: pruned at this step) and
    ``"plan_reused"`` (bool ``[B]``); :attr:`last_pruned` lists the ``(u, w)`` pruned at the last step.
    Counters: :attr:`total_pruned`, :attr:`total_expanded`, :attr:`total_generated`, :attr:`plans_reused`,
    :attr:`plans_made`.
    """

    def __init__(self, planner: GraphPlanner, low_level: TensorDictModuleBase, *, num_envs: int,
                 fail_steps: int = 4, reach_radius: float = 0.5, horizon: float = 0.0, stall_steps: int = 0,
                 prune: bool = True, prune_radius: float = 0.0, evict_after: int = 0,
                 soft_prune: bool = False, prune_abandoned: bool = False, cache_plans: bool = True,
                 mark_visited: bool = True, edge_actions: bool = False,
                 target_rest_dims: tuple = (), target_rest_frames: int = 1, action_key: NestedKey = "action",
                 active_key: NestedKey | None = None) -> None:
        super().__init__()
        if planner.graph.num_masks < num_envs:
            raise ValueError(f"the graph has {planner.graph.num_masks} visited-edge masks, fewer than "
                             f"num_envs={num_envs}: build it with num_masks >= num_envs")
        if fail_steps < 1:
            raise ValueError(f"fail_steps must be >= 1, got {fail_steps!r}")
        self.planner, self.low_level = planner, low_level
        self.num_envs = int(num_envs)
        self.fail_steps, self.reach_radius, self.horizon = int(fail_steps), float(reach_radius), float(horizon)
        self.stall_steps, self.prune_radius = int(stall_steps), float(prune_radius)
        self.evict_after = int(evict_after)
        self.prune, self.soft_prune, self.prune_abandoned = bool(prune), bool(soft_prune), bool(prune_abandoned)
        self.cache_plans, self.mark_visited = bool(cache_plans), bool(mark_visited)
        self.edge_actions = bool(edge_actions)
        self.target_rest_dims = tuple(int(d) for d in target_rest_dims)
        if int(target_rest_frames) < 1:
            raise ValueError(f"target_rest_frames must be >= 1, got {target_rest_frames!r}")
        self.target_rest_frames = int(target_rest_frames)
        self.in_keys = list(planner.in_keys)
        self.out_keys = list(planner.out_keys) + [action_key, "edges_pruned", "plan_reused"]
        self.action_key = action_key
        self.active_key = active_key
        self.reset_state()

    def reset_state(self) -> None:
        """Forget every row's goal, target edge and cached plan (and the counters)."""
        n = self.num_envs
        self._goal: torch.Tensor | None = None
        self._src = np.full(n, -1, np.int64)
        self._wp = np.full(n, -1, np.int64)
        self._target = np.full(n, -1, np.int64)
        self._best = np.full(n, np.inf)
        self._stall = np.zeros(n, np.int64)
        self._since = np.zeros(n, np.int64)
        self._paths: list[np.ndarray | None] = [None] * n
        self._cache_version = None
        self.total_pruned = self.total_expanded = self.total_generated = 0
        self.plans_made = self.plans_reused = 0
        self.vertices_evicted = 0
        self._vertex_failures = {}
        self.last_pruned = []
        self.last_reached = []

    def _prune(self, u: int, w: int) -> int:
        """Prune ``u -> w`` and, with ``prune_radius``, every other out-edge of ``u`` whose end lies within that
        local-metric distance of ``w`` (behind the same obstacle, most likely). Returns the number pruned."""
        graph = self.planner.graph
        targets = [w]
        if self.prune_radius > 0:
            dst = graph.neighbors(u)[0]
            if len(dst):
                emb = graph.vertex_data(graph.embedding_key)
                near = (emb[dst] - emb[w]).norm(dim=-1) <= self.prune_radius
                targets += [int(x) for x in dst[near] if int(x) != w]
        n = 0
        for x in targets:
            if self._edge_ok(np.array([u]), np.array([x]))[0]:
                graph.prune(u, x, soft=self.soft_prune)
                self.last_pruned.append((u, x))
                n += 1
        if self.evict_after > 0:  # unreachable from several places: most likely a stale memory inside a wall
            sources = self._vertex_failures.setdefault(w, set())
            sources.add(u)
            if len(sources) >= self.evict_after and graph.num_vertices > 2 and bool(graph.is_live(w)):
                current = self._cache_version == graph.vertex_version
                graph.remove_vertex(w)
                if current:  # our own eviction: forward() re-plans every row, the failure records stay valid
                    self._cache_version = graph.vertex_version
                self.vertices_evicted += 1
                del self._vertex_failures[w]
        return n

    def current_plan(self, row: int) -> np.ndarray | None:
        """The vertex path row ``row`` is following (from its vertex to the goal vertex), or None."""
        return self._paths[row]

    # ------------------------------------------------------------------------------------------- internals
    def _edge_ok(self, u: np.ndarray, v: np.ndarray, mask_id: int | None = None) -> np.ndarray:
        """Bool per edge ``u -> v``: present, enabled, finite, and (with ``mask_id``) not visited in that mask."""
        return self.planner.graph.edge_usable(u, v, mask_id=mask_id)

    def _reusable(self, b: int, s: int) -> np.ndarray | None:
        path = self._paths[b]
        if path is None:
            return None
        hit = np.nonzero(path == s)[0]
        if len(hit) == 0:
            return None
        rest = path[hit[0]:]
        # the search skips pruned and visited edges: a reused plan must too, or the agent cycles on an edge
        if len(rest) > 1 and not self._edge_ok(rest[:-1], rest[1:], mask_id=b if self.mark_visited else None).all():
            return None
        return rest

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        planner = self.planner
        obs, goal = tensordict.get(planner.in_keys[0]), tensordict.get(planner.in_keys[1])
        n = obs.shape[0]
        if n != self.num_envs or tensordict.batch_dims != 1:
            raise ValueError(f"PlanFollowingPolicy expects a batch [{self.num_envs}], got "
                             f"{list(tensordict.batch_size)}")
        self._reset_rows_with_new_goal(goal)  # 0. goal changed -> reset the row
        active = np.ones(n, bool)
        if self.active_key is not None and tensordict.get(self.active_key, None) is not None:
            active = tensordict.get(self.active_key).reshape(n).numpy().astype(bool)
            idle = np.nonzero(~active)[0]  # rows acting otherwise: no target edge, no plan, no clock
            self._wp[idle], self._src[idle], self._since[idle] = -1, -1, 0
            self._best[idle], self._stall[idle] = np.inf, 0
            for b in idle:
                self._paths[b] = None
        self._active = active
        s, g = planner.localize(obs).numpy(), planner.localize(goal).numpy()
        pruned = np.zeros(n, np.int64)
        self.last_pruned: list[tuple[int, int]] = []  # (u, w) pruned at this step
        self.last_reached: list[tuple[int, int]] = []  # (u, w) traversed at this step
        evicted_before = self.vertices_evicted
        self._check_progress(obs, s, pruned)  # 1-3. progress on the current target edge
        if self.vertices_evicted != evicted_before:  # a vertex was removed: localise again
            s, g = planner.localize(obs).numpy(), planner.localize(goal).numpy()
            self._paths = [None] * n
        paths, reused, stats = self._plans(s, g, goal)  # 1. plans: reuse where possible, search the rest
        wp, target, hops_out, length = self._follow(paths, s, g, pruned)
        self.total_pruned += int(pruned.sum())
        self.total_expanded += int(stats["expanded"].sum())
        self.total_generated += int(stats["generated"].sum())
        # 4. low-level action toward the target (toward the goal when no path)
        wp_t = torch.as_tensor(wp)
        wp_obs = planner.vertex_observations(wp_t).to(obs.dtype)
        tgt_obs = planner.vertex_observations(torch.as_tensor(target)).to(obs.dtype)
        tgt_obs = at_rest(tgt_obs, self.target_rest_dims, self.target_rest_frames)  # unchanged when neither is set
        reachable = stats["reachable"]
        tgt_obs = torch.where(torch.as_tensor(reachable).reshape(n, *[1] * (obs.ndim - 1)), tgt_obs, goal)
        ll_in = tensordict.empty().set(self.low_level.in_keys[0], obs).set(self.low_level.in_keys[1], tgt_obs)
        scores = self.low_level(ll_in).get(self.low_level.out_keys[0])
        tensordict.set(planner.out_keys[0], wp_obs)
        out = {"waypoint_index": wp_t, "start_index": torch.as_tensor(s), "goal_index": torch.as_tensor(g),
               "plan_hops": torch.as_tensor(hops_out), "plan_length": torch.as_tensor(length),
               "reachable": torch.as_tensor(reachable), "nodes_expanded": torch.as_tensor(stats["expanded"]),
               "nodes_generated": torch.as_tensor(stats["generated"]), "edges_pruned": torch.as_tensor(pruned),
               "plan_reused": torch.as_tensor(reused)}
        for k, v in out.items():
            tensordict.set(k, v)
        action = scores.argmax(-1)
        if self.edge_actions:
            action = self._walked_actions(paths, action)
        tensordict.set(self.action_key, action)
        return tensordict

    def _walked_actions(self, paths, action: torch.Tensor) -> torch.Tensor:
        """``action`` with each row whose plan's first edge carries its walked action set to that action."""
        rows = [b for b, p in enumerate(paths) if p is not None and len(p) > 1]  # idle rows have no plan
        if not rows:
            return action
        u = np.array([paths[b][0] for b in rows], np.int64)
        w = np.array([paths[b][1] for b in rows], np.int64)
        walked = self.planner.graph.edge_action(u, w)
        known = walked >= 0
        if known.any():
            action = action.clone()
            idx = torch.as_tensor(np.asarray(rows)[known])
            action[idx] = torch.as_tensor(walked[known], dtype=action.dtype)
        return action

    def _reset_rows_with_new_goal(self, goal: torch.Tensor) -> None:
        """Rows whose goal changed start over (visited mask, target edge, plan); vertex writes drop every plan."""
        graph, n = self.planner.graph, self.num_envs
        if self._goal is None:
            new_goal = np.ones(n, bool)
        else:
            new_goal = ~(goal.reshape(n, -1) == self._goal.reshape(n, -1)).all(-1).numpy()
        self._goal = goal.clone()
        if new_goal.any():
            rows = np.nonzero(new_goal)[0]
            graph.reset_visited(rows)
            self._src[rows], self._wp[rows], self._target[rows], self._since[rows] = -1, -1, -1, 0
            self._best[rows], self._stall[rows] = np.inf, 0
            for b in rows:
                self._paths[b] = None
        version = graph.vertex_version
        if self._cache_version != version:  # vertices written: cached plans and failure records are stale
            self._paths = [None] * n
            self._vertex_failures = {}
            self._cache_version = version

    def _check_progress(self, obs: torch.Tensor, s: np.ndarray, pruned: np.ndarray) -> None:
        """Rows heading for waypoint ``w`` from ``u``: reached -> mark ``u -> w`` visited (and a success in soft
        mode); not reached within ``fail_steps`` -> prune ``u -> w`` and re-plan."""
        has = self._wp >= 0
        if not has.any():
            return
        graph = self.planner.graph
        psi = self.planner.embed(obs)
        emb = graph.vertex_data(graph.embedding_key)
        rows = np.nonzero(has)[0]
        tgt = self._target[rows]
        d_wp = (psi[rows] - emb[tgt]).norm(dim=-1).numpy()
        # Near the target only counts once the agent has left u: a stale vertex inside a new wall is "near"
        # an agent pressed against that wall, which would otherwise never fail (and never prune) the edge.
        left = s[rows] != self._src[rows]
        reached = (s[rows] == tgt) | (s[rows] == self._wp[rows]) | ((d_wp <= self.reach_radius) & left)
        for b, ok in zip(rows, reached):
            u, w = int(self._src[b]), int(self._wp[b])
            if ok:
                if u >= 0 and u != w:
                    self.last_reached.append((u, w))
                if self.mark_visited and u >= 0 and u != w and self._edge_ok(np.array([u]), np.array([w]))[0]:
                    graph.mark_visited(u, w, mask_id=int(b))
                    if self.soft_prune:
                        graph.record_success(u, w)
                self._wp[b], self._since[b] = -1, 0
            else:
                self._since[b] += 1
                if self._since[b] >= self.fail_steps:
                    if self.prune and u >= 0 and u != w:
                        pruned[b] += self._prune(u, w)
                    self._wp[b], self._since[b], self._paths[b] = -1, 0, None

    def _plans(self, s: np.ndarray, g: np.ndarray, goal: torch.Tensor):
        """Each row's plan: the cached one while it stays valid, else one batched search for the rest."""
        n = self.num_envs
        paths: list[np.ndarray | None] = [None] * n
        need = []
        for b in range(n):
            if not self._active[b]:
                continue
            rest = self._reusable(b, int(s[b])) if self.cache_plans else None
            if rest is not None and rest[-1] == g[b]:
                paths[b] = rest
            else:
                need.append(b)
        reused = np.array([paths[b] is not None for b in range(n)])
        stats = {"expanded": np.zeros(n, np.int64), "generated": np.zeros(n, np.int64),
                 "reachable": np.ones(n, bool)}
        if need:
            idx = torch.as_tensor(need)
            res = self.planner.plan_indices(torch.as_tensor(s[need]), torch.as_tensor(g[need]),
                                            goal.reshape(n, *goal.shape[1:])[idx], mask_id=idx)
            self.plans_made += len(need)
            for k, b in enumerate(need):
                stats["expanded"][b] = int(res["nodes_expanded"][k])
                stats["generated"][b] = int(res["nodes_generated"][k])
                stats["reachable"][b] = bool(res["reachable"][k])
                if stats["reachable"][b]:
                    hops = int(res["path_hops"][k])
                    paths[b] = res["path"][k, :hops + 1].numpy()
        self.plans_reused += int(reused.sum())
        return paths, reused, stats

    def _follow(self, paths, s: np.ndarray, g: np.ndarray, pruned: np.ndarray):
        """Per row: the waypoint (next vertex), the low-level target within the horizon, the stall rule, and the
        clock of a new first edge. Returns ``(waypoint, target, hops, length)`` arrays."""
        graph, n = self.planner.graph, self.num_envs
        wp = np.empty(n, np.int64)
        target = np.empty(n, np.int64)
        hops_out = np.zeros(n, np.int64)
        length = np.zeros(n, np.float32)
        for b in range(n):
            p = paths[b]
            self._paths[b] = p
            if p is None:
                wp[b] = target[b] = g[b]
                length[b] = np.inf
                continue
            hops_out[b] = len(p) - 1
            wp[b] = target[b] = p[1] if len(p) > 1 else p[0]
            if len(p) > 1:
                cum = np.cumsum(graph.path_edge_weights(p))
                length[b] = float(cum[-1])
                if self.horizon > 0:
                    k = int(np.searchsorted(cum, self.horizon, side="right"))  # edges within the horizon
                    target[b] = p[max(k, 1)]
                if self.stall_steps:  # no progress along the plan: its first edge is pruned
                    if length[b] < self._best[b] - 1e-6:
                        self._best[b], self._stall[b] = length[b], 0
                    else:
                        self._stall[b] += 1
                        if self._stall[b] >= self.stall_steps:
                            if self.prune:
                                pruned[b] += self._prune(int(p[0]), int(p[1]))
                            self._best[b], self._stall[b], self._paths[b] = np.inf, 0, None
            # a new first edge starts its clock
            if wp[b] != self._wp[b]:
                u_old, w_old = int(self._src[b]), int(self._wp[b])
                if (self.prune_abandoned and self.prune and u_old >= 0 and w_old >= 0 and u_old != w_old
                        and int(s[b]) not in (u_old, w_old)):  # left u for w, missed w, heads elsewhere now
                    pruned[b] += self._prune(u_old, w_old)
                self._src[b], self._wp[b], self._since[b] = int(s[b]), int(wp[b]), 0
            self._target[b] = target[b]
        return wp, target, hops_out, length
