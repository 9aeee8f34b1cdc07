"""Planner-driven collection on any TorchRL collector (single, multi-process, Ray): the think-act loop of paper 2.3.

How the workers see the learner's graph: a :class:`GraphMirror` holds a snapshot of it in fixed-shape buffers
(edge arrays, vertex ids, the observations and local-metric embeddings of the vertices). The buffers are part
of :class:`PlanCollectionPolicy`, so the collector's weight sync carries the snapshot to the workers together
with the networks, once per iteration (:meth:`GraphMirror.capture` on the learner, then
``collector.update_policy_weights_()``). Each worker plans on its own copy of the snapshot, prunes it at once when
a traversal fails, and reports the failed and the completed traversals back *by persistent vertex id* in the
collected batch (``("graph_report", "failed_src" | "failed_dst" | "reached_src" | "reached_dst")``, -1 padded).
The learner owns the graph and applies the reports (:meth:`EpisodicMemoryGraph.report_traversals`).

Which episodes follow plans: each env row draws, whenever its goal changes, whether it follows plans (with
probability ``fraction``) or the learned policy for that episode. Actions of plan rows are epsilon-uniform under
the ``RANDOM`` exploration type (collectors' default) or outside any ``set_exploration_type`` block, and plain plan
following under ``DETERMINISTIC`` / ``MODE`` (the learned policy, called inside the same block, is then greedy too).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from ..graph import EpisodicMemoryGraph
from .policies import explores

__all__ = ["GraphMirror", "PlanCollectionPolicy", "FollowerFactory", "REPORT_KEYS"]

#: Keys of the traversal reports a :class:`PlanCollectionPolicy` writes (under ``"graph_report"``).
REPORT_KEYS = ("failed_src", "failed_dst", "reached_src", "reached_dst")


class GraphMirror(nn.Module):
    """A graph snapshot in buffers of fixed shape (so that weight sync schemes carry it).

    Args:
        graph: the learner's graph (its capacity and degrees fix the shapes; it may still be empty).
        vertex_specs: ``{key: (shape, dtype)}`` of the per-vertex entries a planner reads (observations, the
            local-metric embedding).
    """

    def __init__(self, graph: EpisodicMemoryGraph, vertex_specs: dict) -> None:
        super().__init__()
        self._array_names = []
        for k, v in graph.snapshot_arrays().items():
            self.register_buffer(f"a_{k}", torch.zeros_like(v))
            self._array_names.append(k)
        self._vertex_keys = []
        for i, (key, (shape, dtype)) in enumerate(vertex_specs.items()):
            self.register_buffer(f"v_{i}", torch.zeros((graph.capacity, *shape), dtype=dtype))
            self._vertex_keys.append(key)
        self.register_buffer("version", torch.zeros((), dtype=torch.int64))
        self.graph_kwargs = dict(capacity=graph.capacity, max_degree=graph.max_degree,
                                 trajectory_degree=graph.trajectory_degree, r_min=graph.r_min, r_max=graph.r_max,
                                 fail_threshold=graph.fail_threshold, embedding_key=graph.embedding_key,
                                 trajectory_weight=graph.trajectory_weight)

    @torch.no_grad()
    def capture(self, graph: EpisodicMemoryGraph) -> None:
        """Copy ``graph`` into the buffers (in place) and bump :attr:`version`."""
        if graph.num_vertices < 2:
            return
        for k, v in graph.snapshot_arrays().items():
            getattr(self, f"a_{k}").copy_(v)
        for i, key in enumerate(self._vertex_keys):
            getattr(self, f"v_{i}").copy_(graph.vertex_data(key))
        self.version += 1

    def restore(self, num_masks: int) -> EpisodicMemoryGraph:
        """A new graph holding the snapshot (``num_masks`` visited masks)."""
        g = EpisodicMemoryGraph(num_masks=num_masks, **self.graph_kwargs)
        g.load_snapshot({k: getattr(self, f"a_{k}") for k in self._array_names},
                        {key: getattr(self, f"v_{i}") for i, key in enumerate(self._vertex_keys)})
        return g


class PlanCollectionPolicy(TensorDictModuleBase):
    """The collection policy: per episode, plan following on the mirrored graph or the learned policy.

    Args:
        learned: the learned goal-conditioned policy (e.g. a :class:`~uvpn_rl.planners.GoalReachingPolicy`).
        mirror: the graph snapshot (:class:`GraphMirror`).
        make_follower: ``(graph, num_envs) -> PlanFollowingPolicy`` on a restored snapshot; it must be picklable
            (e.g. a :func:`functools.partial` of a module-level function) and use the networks registered here.
        networks: the modules the follower uses (registered, so weight sync and ``state_dict`` reach them).
        fraction: probability that an episode follows plans (0: never; the learned policy alone).
        epsilon: uniform-action probability on plan rows (only when the exploration type is ``RANDOM`` or unset;
            none under ``DETERMINISTIC`` / ``MODE``; ``MEAN`` / ``MEDIAN`` raise ``ValueError``).
        max_reports: failed traversals reported per row and step (more are dropped).
    """

    def __init__(self, learned: TensorDictModuleBase, mirror: GraphMirror, make_follower, *,
                 networks: dict | None = None, fraction: float = 0.5, epsilon: float = 0.0,
                 max_reports: int = 4) -> None:
        super().__init__()
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"fraction must be in [0, 1], got {fraction!r}")
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon!r}")
        self.learned, self.mirror = learned, mirror
        self.networks = nn.ModuleDict(networks or {})
        self.make_follower = make_follower
        self.fraction, self.epsilon, self.max_reports = float(fraction), float(epsilon), int(max_reports)
        self.in_keys = list(learned.in_keys)
        self.out_keys = list(learned.out_keys) + ["plan_row"] + [("graph_report", k) for k in REPORT_KEYS]
        # bumped by start_epoch() (a buffer: weight sync carries it to the workers)
        self.register_buffer("epoch", torch.zeros((), dtype=torch.int64))
        self._reset_local()

    def _reset_local(self) -> None:
        object.__setattr__(self, "_follower", None)
        object.__setattr__(self, "_graph", None)
        self._loaded = -1
        self._epoch_seen = -1
        self._rows: torch.Tensor | None = None
        self._goal: torch.Tensor | None = None

    def start_epoch(self) -> None:
        """Mark a reset point: each process drops its local state (plans in progress, which episodes follow
        plans) at its next call after the new :attr:`epoch` reached it (``update_policy_weights_()``). The trainer
        calls it at each iteration, where it also resets the envs, so that what the previous calls left (even a
        collector's probing call at construction) never shapes the next batch."""
        self.epoch += 1

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_follower"] = state["_graph"] = None  # local state stays in each process
        state["_loaded"] = state["_epoch_seen"] = -1
        return state

    @property
    def follower(self):
        """The plan follower of this process (None until a snapshot was loaded)."""
        return self._follower

    def _sync(self, n: int) -> None:
        v = int(self.mirror.version)
        if v == self._loaded and self._follower is not None and self._follower.num_envs == n:
            return
        graph = self.mirror.restore(num_masks=max(n, 1))
        object.__setattr__(self, "_graph", graph)
        object.__setattr__(self, "_follower", self.make_follower(graph, n))
        self._loaded = v

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        unbatched = tensordict.batch_dims == 0
        td = tensordict.unsqueeze(0) if unbatched else tensordict
        if td.batch_dims != 1:
            raise ValueError(f"PlanCollectionPolicy expects a batch [B] or [], got {list(tensordict.batch_size)}")
        n = td.batch_size[0]
        if int(self.epoch) != self._epoch_seen:
            self._reset_local()
            self._epoch_seen = int(self.epoch)
        key = self.learned.out_keys[0]
        explore = explores(type(self).__name__)
        action = self.learned(td.copy()).get(key)
        rows = torch.zeros(n, dtype=torch.bool)
        reports = {k: torch.full((n, self.max_reports if k.startswith("failed") else 1), -1, dtype=torch.int64)
                   for k in REPORT_KEYS}
        if self.fraction > 0 and int(self.mirror.version) > 0:
            self._sync(n)
            rows = self._plan_rows(td.get(self.in_keys[1]))
            follower, graph = self._follower, self._graph
            ftd = td.copy().set("plan_active", rows)
            vid = graph.vertex_ids()  # before acting: a vertex evicted at this step must still be reported by id
            plan_action = follower(ftd).get(follower.action_key)
            if explore and self.epsilon > 0:
                rand = torch.rand(n) < self.epsilon
                plan_action = torch.where(rand, torch.randint_like(plan_action, self.learned.num_actions), plan_action)
            action = torch.where(rows, plan_action.to(action.dtype), action)
            self._write_reports(reports, vid, follower)
        td.set(key, action)
        td.set("plan_row", rows)
        for k, v in reports.items():
            td.set(("graph_report", k), v)
        return tensordict if not unbatched else tensordict.update(td.squeeze(0))

    def _plan_rows(self, goal: torch.Tensor) -> torch.Tensor:
        n = goal.shape[0]
        if self._rows is None or self._rows.shape[0] != n:
            self._rows = torch.rand(n) < self.fraction
        elif self._goal is not None:
            new = ~(goal.reshape(n, -1) == self._goal.reshape(n, -1)).all(-1)
            if new.any():
                self._rows = torch.where(new, torch.rand(n) < self.fraction, self._rows)
        self._goal = goal.clone()
        return self._rows.clone()

    def _write_reports(self, reports: dict, vid: torch.Tensor, follower) -> None:
        """The traversals of this step by persistent vertex id, packed row-major into the report slots."""
        n, k = reports["failed_src"].shape
        for i, (u, w) in enumerate(follower.last_pruned[: n * k]):
            reports["failed_src"][i // k, i % k], reports["failed_dst"][i // k, i % k] = vid[u], vid[w]
        for i, (u, w) in enumerate(follower.last_reached[:n]):
            reports["reached_src"][i, 0], reports["reached_dst"][i, 0] = vid[u], vid[w]


class FollowerFactory:
    """Picklable ``(graph, num_envs) -> PlanFollowingPolicy`` from the ``planner`` config slice and networks."""

    def __init__(self, planner_cfg, embed, value, low_level, *, observation_key="observation", goal_key="goal",
                 chunk_size: int = 4096) -> None:
        self.cfg, self.embed, self.value, self.low_level = planner_cfg, embed, value, low_level
        self.observation_key, self.goal_key, self.chunk_size = observation_key, goal_key, int(chunk_size)

    def __call__(self, graph: EpisodicMemoryGraph, num_envs: int):
        from .factory import make_plan_following, make_planner

        planner = make_planner(self.cfg, graph, self.embed, value=self.value, observation_key=self.observation_key,
                               goal_key=self.goal_key, chunk_size=self.chunk_size)
        return make_plan_following(self.cfg, planner, self.low_level, num_envs=num_envs, active_key="plan_active")
