"""uvpn_rl.modules: encoders and TensorDict networks (local metric, distance value, advantage, inverse, GRED).

Sign convention: values are distances (``V(o, g) = ||phi(o) - phi(g)||_p >= 0``); the paper's value is the negative.
"""

from uvpn_rl.modules.baselines import VAE, ConvDecoder, ReachabilityNetwork, make_decoder
from uvpn_rl.modules.encoders import (ENCODER_KINDS, AddCoords, ConvEncoder, Encoder, EnsembleEncoder,
                                     KeypointEncoder, MLPEncoder, PairEncoder, PairFusion, ResNet18Encoder,
                                     make_encoder, resolve_encoder, resolve_pair_fusion)
from uvpn_rl.modules.networks import (
    AdvantageHead,
    DistanceValue,
    EmbeddingDistance,
    GoalPolicy,
    InverseModel,
    LatentModel,
    LocalMetric,
    PairHead,
    UVPNPolicy,
    at_rest,
    check_same_shape,
    make_categorical_policy,
)

__all__ = [
    "ENCODER_KINDS", "Encoder", "EmbeddingDistance", "AddCoords", "ConvEncoder", "KeypointEncoder", "MLPEncoder",
    "ResNet18Encoder", "make_encoder", "resolve_encoder",
    "PairEncoder", "PairFusion", "resolve_pair_fusion", "EnsembleEncoder",
    "AdvantageHead", "DistanceValue", "GoalPolicy", "InverseModel", "LatentModel", "LocalMetric", "PairHead",
    "UVPNPolicy",
    "at_rest", "check_same_shape", "make_categorical_policy", "VAE", "ConvDecoder", "ReachabilityNetwork",
    "make_decoder",
]
