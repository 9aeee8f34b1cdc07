"""uvpn_rl.objectives: TorchRL LossModules for UVPN (local metric, value distillation, advantage, inverse, GRED)
and the value-learning baselines of the paper's comparison (VAE, SPTM reachability, NCE, plan2vec).

Sign convention: V is a distance (>= 0); the paper's value is its negative. The advantage target is
``A*(a|o,g) = V(o,g) - V(o,o') - V(o',g) <= 0`` (0 on a geodesic). See :mod:`uvpn_rl.objectives.losses`.
"""

from uvpn_rl.objectives.baselines import NCELoss, Plan2VecLoss, SPTMReachabilityLoss, VAELoss
from uvpn_rl.objectives.losses import LocalMetricLoss, UVPNLoss, ValueDistillationLoss, relabel_goals
from uvpn_rl.objectives.transitions import GREDLoss, InverseModelLoss, LatentModelLoss

__all__ = ["GREDLoss", "InverseModelLoss", "LatentModelLoss", "LocalMetricLoss", "UVPNLoss", "ValueDistillationLoss",
           "relabel_goals", "VAELoss", "SPTMReachabilityLoss", "NCELoss", "Plan2VecLoss"]
