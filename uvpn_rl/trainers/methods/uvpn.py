"""UVPN (the paper's method): the local metric and the graph it links, V distilled from the graph's shortest
paths (Eq. 1), the advantage head (Eq. 3-4) that collects, and, as evaluated baselines, the stand-alone inverse
model and GRED (paper 2.4-2.5); the latent model where ``algo.model_steps > 0``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from ...objectives import (GREDLoss, InverseModelLoss, LatentModelLoss, LocalMetricLoss, UVPNLoss,
                           ValueDistillationLoss)
from ...planners import Baseline
from .base import LossEntry, Method, register_method

if TYPE_CHECKING:  # pragma: no cover
    from ..memory import Memory
    from ..parts import EnvSpec, Networks

__all__ = ["UVPN", "calibrate_metric", "closing"]


CLOSING_FIT = 5  # a policy head's closing fit when its algo.final_*_steps is null: this many iterations' steps


def closing(final_steps: int | None, steps: int) -> int:
    """A closing fit's steps: ``final_steps``, or ``CLOSING_FIT x steps`` for null."""
    return CLOSING_FIT * int(steps) if final_steps is None else int(final_steps)


def calibrate_metric(metric, memory: "Memory", spec: "EnvSpec", batches: int = 4) -> float:
    """Put the local metric in env steps (:meth:`~uvpn_rl.modules.LocalMetric.calibrate_` on ``batches`` replay
    batches of transitions); returns the scale."""
    rows = [memory.transitions() for _ in range(batches)]
    obs = torch.cat([r.get(spec.obs_key) for r in rows])
    nxt = torch.cat([r.get(spec.next_obs_key) for r in rows])
    return metric.calibrate_(obs, nxt)


@register_method
class UVPN(Method):
    """Collects with ``softmax(beta A)`` of the UVPN advantage head."""

    name = "uvpn"

    def collect_head(self, nets: "Networks"):
        return nets.advantage

    def evaluated(self) -> dict:
        return {Baseline.uvpn: "uvpn", Baseline.gred: "gred", Baseline.inverse: "inverse", Baseline.model: "model",
                Baseline.random: None}

    @property
    def calibrates_metric(self) -> bool:
        """Whether the local metric is rescaled to env steps after its steps (``algo.metric_calibration``; null: on
        with the contrastive objective, whose unit is arbitrary)."""
        a = self.cfg
        return a.metric_objective.value == "contrastive" if a.metric_calibration is None else bool(a.metric_calibration)

    def upgrade_checkpoint(self, state: dict) -> None:
        if "metric" in state.get("nets", {}):  # saved before the local metric's calibration existed
            state["nets"]["metric"].setdefault("local_metric_params.scale", torch.ones(()))

    def losses(self, nets: "Networks", spec: "EnvSpec", memory: "Memory") -> dict[str, LossEntry]:
        a = self.cfg
        o, g, nxt = spec.obs_key, spec.goal_key, spec.next_obs_key
        losses = {
            "metric": LocalMetricLoss(nets.metric, objective=a.metric_objective.value, failure_coef=a.failure_coef,
                                      margin=a.metric_margin, failure_margin=a.failure_margin),
            "value": ValueDistillationLoss(nets.value),
            "uvpn": UVPNLoss(nets.advantage, nets.value, beta=a.beta, advantage_clip=a.advantage_clip,
                             min_step_cost=a.min_step_cost, target_value_network=a.target_value, relabel_goals=True,
                             awr_coef=a.awr_coef, awr_beta=a.awr_beta, near_goal_fraction=a.near_goal_fraction,
                             near_goal_k=a.near_goal_k, goal_rest_dims=tuple(a.goal_rest_dims),
                             goal_rest_frames=a.goal_rest_frames, goals_per_transition=a.goals_per_transition,
                             stay_cost=a.stay_cost),
            "inverse": InverseModelLoss(nets.inverse),
            "gred": GREDLoss(nets.goal_policy, nets.inverse, relabel=a.gred_relabel.value,
                             goal_stride=a.gred_goal_stride),
        }
        if nets.model is not None:
            losses["model"] = LatentModelLoss(nets.model)
            losses["model"].set_keys(observation=o, next_observation=nxt)
        losses["metric"].set_keys(observation=o, next_observation=nxt)
        losses["value"].set_keys(observation=o, goal=g)
        losses["uvpn"].set_keys(goal=g, observation=o, next_observation=nxt)
        losses["inverse"].set_keys(observation=o, next_observation=nxt)
        losses["gred"].set_keys(observation=o, next_observation=nxt)
        trained = {"metric": nets.metric, "value": nets.value, "uvpn": nets.advantage, "inverse": nets.inverse,
                   "gred": nets.goal_policy}
        if nets.model is not None:
            trained["model"] = nets.model.delta  # V inside the model is trained by the value loss only
        optims = {k: torch.optim.Adam(m.parameters(), lr=a.lr) for k, m in trained.items()}
        target_update = None
        if a.target_value:
            from torchrl.objectives import SoftUpdate

            target_update = SoftUpdate(losses["uvpn"], tau=a.target_tau).step
        metric_bs, value_bs = a.metric_batch_size or a.batch_size, a.value_batch_size or a.batch_size

        def refresh() -> dict:  # 3. after the metric's steps: its unit, then embeddings and metric edges
            out = {}
            if self.calibrates_metric and memory.ready:
                out["train/metric/scale"] = calibrate_metric(nets.metric, memory, spec)
            memory.refresh(nets.metric.embed)
            return out

        entries = {
            "metric": LossEntry(losses["metric"], optims["metric"], a.metric_steps,
                                lambda: memory.metric_batch(metric_bs), phase="metric", after_fit=refresh,
                                final_steps=a.final_metric_steps, final_key="algo.final_metric_steps"),
            "value": LossEntry(losses["value"], optims["value"], a.value_steps, lambda: memory.value_batch(value_bs),
                               phase="value", final_steps=a.final_value_steps, final_key="algo.final_value_steps"),
            "uvpn": LossEntry(losses["uvpn"], optims["uvpn"], a.uvpn_steps, memory.transitions, target_update,
                              final_steps=closing(a.final_uvpn_steps, a.uvpn_steps), final_key="algo.final_uvpn_steps"),
            "inverse": LossEntry(losses["inverse"], optims["inverse"], a.inverse_steps, memory.transitions),
            "gred": LossEntry(losses["gred"], optims["gred"], a.gred_steps,
                              lambda: memory.path_batch(a.gred_paths, a.gred_spacing),
                              final_steps=closing(a.final_gred_steps, a.gred_steps), final_key="algo.final_gred_steps"),
        }
        if nets.model is not None:
            entries["model"] = LossEntry(losses["model"], optims["model"], a.model_steps, memory.transitions,
                                         final_steps=a.final_model_steps, final_key="algo.final_model_steps")
        return entries
