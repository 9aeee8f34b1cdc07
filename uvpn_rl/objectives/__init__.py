"""uvpn_rl.objectives: TorchRL LossModules for UVPN (local metric, value distillation, advantage, inverse, GRED).

Sign convention: V is a distance (>= 0); the paper's value is its negative. The advantage target is
``A*(a|o,g) = V(o,g) - V(o,o') - V(o',g) <= 0`` (0 on a geodesic). See :mod:`uvpn_rl.objectives.losses`.
"""

from uvpn_rl.objectives.losses import (
    GREDLoss,
    InverseModelLoss,
    LocalMetricLoss,
    UVPNLoss,
    ValueDistillationLoss,
    relabel_goals,
)

__all__ = ["GREDLoss", "InverseModelLoss", "LocalMetricLoss", "UVPNLoss", "ValueDistillationLoss", "relabel_goals"]
