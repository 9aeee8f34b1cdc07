"""GRED (goal-relabelled expert distillation, paper 2.5) as the collecting policy: UVPN's losses, with the GRED
goal policy distilled from planned paths collecting instead of the advantage head."""

from __future__ import annotations

from .base import register_method
from .uvpn import UVPN

__all__ = ["GRED"]


@register_method
class GRED(UVPN):
    """Collects with ``softmax(beta pi_GRED)``."""

    name = "gred"

    def collect_head(self, nets):
        return nets.goal_policy
