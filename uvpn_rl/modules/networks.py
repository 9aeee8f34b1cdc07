"""TensorDict networks of UVPN: local metric, distance value, advantage head, inverse model, goal policy.

Conventions (shared with :mod:`uvpn_rl.objectives`):

* Distances and values are **non-negative distances** of shape ``[*B]`` (no trailing singleton). The paper
  writes ``V*(o, g) = -d(o, g)``; here ``V(o, g) = d(o, g) >= 0``, so "higher value" in the paper is "smaller
  distance" here.
* Action heads return ``[*B, num_actions]`` scores. Actions are int64 indices into ``range(num_actions)``.
* Every two-input network also offers tensor-level methods (``embed``, ``distance``, ``scores``) so losses and
  the graph can call them without building a TensorDict. All in/out keys are constructor arguments.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import (
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictModuleBase,
)
from tensordict.utils import NestedKey
from torch import nn

from uvpn_rl.modules.encoders import MLPEncoder, PairEncoder, PairFusion

__all__ = [
    "EmbeddingDistance",
    "LocalMetric",
    "DistanceValue",
    "PairHead",
    "AdvantageHead",
    "InverseModel",
    "GoalPolicy",
    "LatentModel",
    "make_categorical_policy",
    "UVPNPolicy",
    "check_same_shape",
    "at_rest",
]


def check_same_shape(a: torch.Tensor, b: torch.Tensor, name_a: str, name_b: str) -> None:
    """Raises ValueError unless ``a`` and ``b`` have the same shape (same batch and observation shape)."""
    if a.shape != b.shape:
        raise ValueError(f"{name_a} has shape {tuple(a.shape)} but {name_b} has shape {tuple(b.shape)}; "
                         "they must match exactly (same batch and observation shape)")


def at_rest(obs: torch.Tensor, dims: Sequence[int] = (), frames: int = 1) -> torch.Tensor:
    """``obs`` as the same configuration at rest (goals are given at rest; the planner's targets are taken so).

    ``dims``: flat observation dims zeroed (dm-control state: the velocities). ``frames`` > 1: image observations
    ``[*B, frames * C, H, W]`` stacking the renders of the last ``frames`` steps (oldest first); at rest each
    frame is the latest one. A copy; ``obs`` itself is left as it is.
    """
    dims, frames = tuple(int(d) for d in dims), int(frames)
    if frames < 1:
        raise ValueError(f"at_rest frames must be >= 1, got {frames}")
    out = obs
    if frames > 1:  # repeat copies
        if obs.dim() < 3 or obs.shape[-3] % frames:
            raise ValueError(f"{frames} stacked frames need image observations [*B, {frames} x C, H, W], got shape "
                             f"{tuple(obs.shape)}")
        c = obs.shape[-3] // frames
        out = obs[..., -c:, :, :].repeat(*[1] * (obs.dim() - 3), frames, 1, 1)
    if dims:
        if obs.dim() < 1 or max(dims) >= obs.shape[-1] or min(dims) < -obs.shape[-1]:
            raise ValueError(f"rest dims {list(dims)} do not fit flat observations of shape {tuple(obs.shape)}")
        out = out.clone() if out is obs else out
        out[..., list(dims)] = 0
    return out


def _embed_pair(encoder: nn.Module, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Siamese encoding of two same-shaped batches in one encoder call."""
    z = encoder(torch.stack([a, b]))
    return z[0], z[1]


def _pdist(za: torch.Tensor, zb: torch.Tensor, p: float) -> torch.Tensor:
    return torch.linalg.vector_norm(za - zb, ord=p, dim=-1)


class EmbeddingDistance(TensorDictModuleBase):
    """A Siamese distance ``d(x, y) = ||f(x) - f(y)||_p`` between two same-shaped inputs.

    The one implementation behind :class:`LocalMetric` and :class:`DistanceValue` (they differ only in their
    keys and in what their embedding is used for). ``embed(x) -> f(x)`` ``[*B, D]``;
    ``distance_from_embeddings(za, zb)`` gives the same distance from cached embeddings (broadcasting allowed,
    e.g. ``[1, D]`` against ``[N, D]``); ``distance(x, y)`` encodes both in one encoder call.

    In keys: ``[first_key, second_key]``; out keys: ``[out_key]``, float ``[*B]`` >= 0.
    """

    _names = ("observation", "other observation")

    def __init__(self, encoder: nn.Module, p: float, first_key: NestedKey, second_key: NestedKey,
                 out_key: NestedKey) -> None:
        super().__init__()
        if not p > 0:
            raise ValueError(f"{type(self).__name__} needs p > 0, got p={p}")
        self.encoder = encoder
        self.p = float(p)
        self.in_keys = [first_key, second_key]
        self.out_keys = [out_key]

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encoder(obs)

    def distance_from_embeddings(self, za: torch.Tensor, zb: torch.Tensor) -> torch.Tensor:
        return _pdist(za, zb, self.p)

    def distance(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        check_same_shape(a, b, *self._names)
        za, zb = _embed_pair(self.encoder, a, b)
        return _pdist(za, zb, self.p)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        a, b = (tensordict.get(k) for k in self.in_keys)
        tensordict.set(self.out_keys[0], self.distance(a, b))
        return tensordict


class LocalMetric(EmbeddingDistance):
    """Siamese local metric ``d_local(o, o') = ||psi(o) - psi(o')||_p`` (paper 2, SPTM/plan2vec style).

    In keys: ``[observation_key, other_key]`` (same shape ``[*B, *obs]``).
    Out keys: ``[out_key]``, float ``[*B]`` (default ``"local_distance"``).
    ``embed(obs) -> psi`` ``[*B, D]`` is what the graph caches per vertex (``"embedding"``) to scan neighbours.

    With an :class:`~uvpn_rl.modules.encoders.EnsembleEncoder` (``K`` metrics from separate initialisations), the
    distance is the power mean of the members' distances, and :class:`~uvpn_rl.objectives.LocalMetricLoss` trains
    each member on its own distance (:meth:`member_distances_from_embeddings`).

    ``psi = encoder(obs) / scale``: the buffer ``scale`` (1 by default, saved with the module) puts a metric whose
    objective fixes no unit (the contrastive one) in env steps, so that thresholds in local-metric units (the graph's
    ``r_max``, the planner's ``horizon``) mean the same whatever the objective and the seed.
    :meth:`calibrate_` sets it from consecutive observations.

    Args:
        encoder: network mapping observations to ``psi``.
        p: norm order (default 2).
        observation_key, other_key, out_key: keys (defaults ``"observation"``, ``("next", "observation")``,
            ``"local_distance"``).
    """

    def __init__(self, encoder: nn.Module, *, p: float = 2.0, observation_key: NestedKey = "observation",
                 other_key: NestedKey = ("next", "observation"), out_key: NestedKey = "local_distance"):
        super().__init__(encoder, p, observation_key, other_key, out_key)
        self.register_buffer("scale", torch.ones(()))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        state_dict.setdefault(prefix + "scale", torch.ones(()))  # saved before the calibration existed: unscaled
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encoder(obs) / self.scale

    def distance(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return super().distance(a, b) / self.scale

    @property
    def num_members(self) -> int:
        """How many metrics the encoder holds (an :class:`~uvpn_rl.modules.encoders.EnsembleEncoder`'s members;
        1 for any other encoder)."""
        return int(getattr(self.encoder, "num_members", 1))

    def member_distances_from_embeddings(self, za: torch.Tensor, zb: torch.Tensor) -> torch.Tensor:
        """Each member's own distance, ``[*B, K]``, from encoder outputs (unscaled, as the loss trains them): with an
        :class:`~uvpn_rl.modules.encoders.EnsembleEncoder` the members' embeddings compared apart, otherwise
        ``distance_from_embeddings`` with a trailing dimension of 1."""
        if self.num_members == 1:
            return self.distance_from_embeddings(za, zb).unsqueeze(-1)
        return _pdist(self.encoder.split(za), self.encoder.split(zb), self.p)

    @torch.no_grad()
    def calibrate_(self, obs: torch.Tensor, next_obs: torch.Tensor, step_length: float = 1.0) -> float:
        """Set :attr:`scale` (in place) so that the median distance between ``obs[i]`` and ``next_obs[i]``, one env
        step apart, is ``step_length``; returns the new scale. Pairs at distance 0 (a frame that did not change) are
        left out; if every pair is, the scale stays as it is."""
        if not step_length > 0:
            raise ValueError(f"calibrate_ needs step_length > 0, got {step_length}")
        d = EmbeddingDistance.distance(self, obs, next_obs).flatten()  # unscaled (checks the shapes)
        d = d[torch.isfinite(d) & (d > 0)]
        if d.numel():
            self.scale.copy_(d.median() / step_length)
        return float(self.scale)


class DistanceValue(EmbeddingDistance):
    """Factored goal-conditioned value as a distance: ``V(o, g) = ||phi(o) - phi(g)||_p`` (paper Eq. 1).

    In keys: ``[observation_key, goal_key]`` (defaults ``"observation"``, ``"goal"``), same shape.
    Out keys: ``[out_key]`` float ``[*B]``, >= 0 (default ``"value"``). Sign: the paper's value is the negative
    of this distance. ``embed(obs) -> phi`` ``[*B, latent_dim]`` can be cached per graph vertex for heuristic
    search.

    Args:
        encoder: network mapping observations to ``phi`` (its output size is the latent dimension, e.g. 2 or 3
            for the paper's embedding plots).
        p: norm order (default 2).
    """

    _names = ("observation", "goal")

    def __init__(self, encoder: nn.Module, p: float = 2.0, *, observation_key: NestedKey = "observation",
                 goal_key: NestedKey = "goal", out_key: NestedKey = "value"):
        super().__init__(encoder, p, observation_key, goal_key, out_key)


class PairHead(TensorDictModuleBase):
    """Scores over a discrete action set from a pair of observations: ``f(x, y) -> [*B, num_actions]``.

    Architecture (``fusion="late"``, the default): a shared (Siamese) encoder ``e`` and an MLP on
    ``[e(x), e(y), e(y) - e(x)]``. With ``fusion="early"`` the encoder is a pair encoder ``e(x, y)``
    (:class:`~uvpn_rl.modules.encoders.PairEncoder`: one conv over the stacked frames ``[x, y, y - x]``) and the
    MLP runs on its features; :meth:`encode` then returns the observations themselves, so callers that share
    features across pairs (``scores_from_features(encode(x), encode(y))``) work unchanged.

    Args:
        encoder: an ``nn.Module`` with attribute ``out_dim`` (or pass ``feature_dim``), a zero-argument factory
            returning one, or an int ``in_dim`` for state observations, in which case an :class:`MLPEncoder`
            ``(in_dim -> 256 -> feature_dim)`` is built (early fusion: a :class:`PairEncoder` over ``3 in_dim``).
        num_actions: size of the discrete action set.
        feature_dim: encoder output size (default 128; read from ``encoder.out_dim`` when present).
        hidden: widths of the MLP head (default ``(256, 256)``).
        first_key, second_key, out_key: TensorDict keys.
        fusion: ``"late"`` (Siamese) or ``"early"`` (``encoder`` takes the pair: ``encoder(x, y)``).
    """

    def __init__(self, encoder: nn.Module | int, num_actions: int, *, feature_dim: int | None = None,
                 hidden: Sequence[int] = (256, 256), first_key: NestedKey, second_key: NestedKey,
                 out_key: NestedKey, fusion: str | PairFusion = PairFusion.late):
        super().__init__()
        self.fusion = PairFusion.parse(fusion, "fusion")
        if self.fusion == PairFusion.auto:
            raise ValueError("PairHead fusion must be 'late' or 'early' (resolve 'auto' with resolve_pair_fusion)")
        early = self.fusion == PairFusion.early
        if int(num_actions) < 1:
            raise ValueError(f"num_actions must be >= 1, got {num_actions}")
        self.num_actions = int(num_actions)
        if isinstance(encoder, bool) or not (isinstance(encoder, (int, nn.Module)) or callable(encoder)):
            raise TypeError(f"encoder must be an nn.Module, an int in_dim or a zero-argument factory, got {encoder!r}")
        if isinstance(encoder, int):
            feature_dim = 128 if feature_dim is None else int(feature_dim)
            encoder = (PairEncoder((encoder,), feature_dim, hidden=(256,)) if early
                       else MLPEncoder(encoder, feature_dim, hidden=(256,)))
        elif not isinstance(encoder, nn.Module):
            encoder = encoder()  # a factory, e.g. functools.partial(make_encoder, "conv", (3, 64, 64), 64)
        if feature_dim is None:
            feature_dim = getattr(encoder, "out_dim", None)
            if feature_dim is None:
                raise ValueError("pass feature_dim: the encoder has no out_dim attribute")
        self.encoder = encoder
        self.feature_dim = int(feature_dim)
        self.head = MLPEncoder((1 if early else 3) * self.feature_dim, self.num_actions, hidden=hidden)
        self.in_keys = [first_key, second_key]
        self.out_keys = [out_key]

    def scores(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Action scores ``[*B, num_actions]`` for observation batches ``x`` and ``y`` of the same shape."""
        check_same_shape(x, y, f"{self.in_keys[0]}", f"{self.in_keys[1]}")
        if self.fusion == PairFusion.early:  # the features are the observations themselves (see encode)
            return self.scores_from_features(x, y)
        return self.scores_from_features(*_embed_pair(self.encoder, x, y))

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """Encoder features ``[*B, feature_dim]`` (reuse them across several pairs); early fusion: ``obs`` itself."""
        return obs if self.fusion == PairFusion.early else self.encoder(obs)

    def scores_from_features(self, zx: torch.Tensor, zy: torch.Tensor) -> torch.Tensor:
        """Action scores from :meth:`encode`'s features."""
        if self.fusion == PairFusion.early:
            return self.head(self.encoder(zx, zy))
        return self.head(torch.cat([zx, zy, zy - zx], dim=-1))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        x, y = (tensordict.get(k) for k in self.in_keys)
        tensordict.set(self.out_keys[0], self.scores(x, y))
        return tensordict


class AdvantageHead(PairHead):
    """Goal-conditioned advantage ``A(s, ., g)`` over the discrete action set (paper Eq. 2-4).

    In keys: ``[observation_key, goal_key]`` (defaults ``"observation"``, ``"goal"``).
    Out keys: ``[out_key]`` float ``[*B, num_actions]`` (default ``"advantage"``). Trained by
    :class:`uvpn_rl.objectives.UVPNLoss`, whose targets are ``<= 0`` (0 on a geodesic); the policy is
    ``softmax(beta * A)`` (:func:`UVPNPolicy`). See :class:`PairHead` for the constructor.
    """

    def __init__(self, encoder: nn.Module | int, num_actions: int, *, feature_dim: int | None = None,
                 hidden: Sequence[int] = (256, 256), observation_key: NestedKey = "observation",
                 goal_key: NestedKey = "goal", out_key: NestedKey = "advantage",
                 fusion: str | PairFusion = PairFusion.late):
        super().__init__(encoder, num_actions, feature_dim=feature_dim, hidden=hidden, first_key=observation_key,
                         second_key=goal_key, out_key=out_key, fusion=fusion)


class InverseModel(PairHead):
    """Inverse dynamics model ``l_inv(o, o') -> action logits`` ``[*B, num_actions]``.

    In keys: ``[observation_key, next_observation_key]`` (defaults ``"observation"``, ``("next", "observation")``).
    Out keys: ``[out_key]`` (default ``"inverse_logits"``). Trained by
    :class:`uvpn_rl.objectives.InverseModelLoss`; the action-proposal teacher of GRED.
    """

    def __init__(self, encoder: nn.Module | int, num_actions: int, *, feature_dim: int | None = None,
                 hidden: Sequence[int] = (256, 256), observation_key: NestedKey = "observation",
                 next_observation_key: NestedKey = ("next", "observation"), out_key: NestedKey = "inverse_logits",
                 fusion: str | PairFusion = PairFusion.late):
        super().__init__(encoder, num_actions, feature_dim=feature_dim, hidden=hidden, first_key=observation_key,
                         second_key=next_observation_key, out_key=out_key, fusion=fusion)


class GoalPolicy(PairHead):
    """GRED goal-conditioned policy ``l(o, g) -> action logits`` ``[*B, num_actions]`` (paper 2.5, 6.6).

    In keys: ``[observation_key, goal_key]`` (defaults ``"observation"``, ``"goal"``).
    Out keys: ``[out_key]`` (default ``"logits"``). Trained by :class:`uvpn_rl.objectives.GREDLoss`. Wrap with
    :func:`make_categorical_policy` to act in an env.
    """

    def __init__(self, encoder: nn.Module | int, num_actions: int, *, feature_dim: int | None = None,
                 hidden: Sequence[int] = (256, 256), observation_key: NestedKey = "observation",
                 goal_key: NestedKey = "goal", out_key: NestedKey = "logits",
                 fusion: str | PairFusion = PairFusion.late):
        super().__init__(encoder, num_actions, feature_dim=feature_dim, hidden=hidden, first_key=observation_key,
                         second_key=goal_key, out_key=out_key, fusion=fusion)


class LatentModel(TensorDictModuleBase):
    """A one-step model in an embedding: ``z(o') ~ z(o) + delta(z(o))[a]``, where ``z`` is the encoder of an
    embedding distance ``d(o, g) = ||z(o) - z(g)||_p``: the value ``V`` (:class:`DistanceValue`, the default) or the
    local metric (:class:`LocalMetric`, ``algo.model_space=metric``); greedy action scores through it.

    ``scores(o, g)[a] = d(o, g) - ||z(o) + delta(z(o))[a] - z(g)||_p``: how much nearer to ``g`` the model predicts
    action ``a`` takes the agent. Its argmax is one-step greedy control without a simulator: the low level of plan
    following (``planner.low_level=model``) or a policy of its own (``success_model_policy``). Only ``delta`` (an
    MLP on the embedding, ``num_actions x latent_dim`` outputs) is this module's to train
    (:class:`uvpn_rl.objectives.LatentModelLoss`); the distance's encoder is read through ``z.detach()`` and
    trained by its own loss. ``z`` is the encoder's raw output (a local metric's calibration ``scale`` divides every
    distance alike, so the scores' argmax does not depend on it, and a re-calibration leaves the model valid).
    Unlike the advantage head, which has to learn ``A(o, a, g)`` for every goal, the model is goal-free and the
    distance supplies the goal: on the pixel point mass (two stacked frames) a model of this form in V's embedding,
    fitted offline on a finished run's replay, that run's V kept as it was, steered all 50 evaluation pairs to the
    goal, where the run's advantage head reached 0.04 of them; trained in the loop (``env=dmc_point_mass_pixels``),
    plan following through it reached 1.00 (README, dm-control). The local metric is the embedding to steer by
    toward targets about a move away (plan-following waypoints), V toward far goals.

    In keys: ``[observation_key, goal_key]`` (same shape); out keys: ``[out_key]`` float ``[*B, num_actions]``
    (default ``"model_scores"``).

    Args:
        value: the embedding distance (:class:`DistanceValue` or :class:`LocalMetric`) whose encoder's embedding the
            model predicts (held as a submodule, not copied; the attribute keeps its name ``value``).
        num_actions: size of the discrete action set.
        latent_dim: the size of that embedding.
        hidden: widths of ``delta``'s MLP (default ``(256, 256)``).
    """

    def __init__(self, value: EmbeddingDistance, num_actions: int, latent_dim: int, *,
                 hidden: Sequence[int] = (256, 256), observation_key: NestedKey = "observation",
                 goal_key: NestedKey = "goal", out_key: NestedKey = "model_scores"):
        super().__init__()
        if not isinstance(value, EmbeddingDistance):
            raise TypeError(f"LatentModel needs the DistanceValue or LocalMetric whose embedding it predicts, "
                            f"got {value!r}")
        if int(num_actions) < 1:
            raise ValueError(f"num_actions must be >= 1, got {num_actions}")
        if int(latent_dim) < 1:
            raise ValueError(f"latent_dim must be >= 1, got {latent_dim}")
        self.value = value
        self.num_actions, self.latent_dim = int(num_actions), int(latent_dim)
        self.delta = MLPEncoder(self.latent_dim, self.num_actions * self.latent_dim, hidden=hidden)
        self.in_keys = [observation_key, goal_key]
        self.out_keys = [out_key]

    def _checked(self, z: torch.Tensor) -> torch.Tensor:
        if z.shape[-1] != self.latent_dim:
            raise ValueError(f"LatentModel was built for latent_dim={self.latent_dim}, but its distance embeds "
                             f"observations to {z.shape[-1]} dims")
        return z.detach()

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """The encoder's embedding ``z(obs)`` ``[*B, latent_dim]``, detached (raw: a local metric's ``scale`` not
        applied)."""
        return self._checked(self.value.encoder(obs))

    def predict_from_embeddings(self, z: torch.Tensor) -> torch.Tensor:
        """``[*B, latent_dim]`` embeddings -> the predicted next embeddings ``[*B, num_actions, latent_dim]``."""
        return z.unsqueeze(-2) + self.delta(z).unflatten(-1, (self.num_actions, self.latent_dim))

    def predict(self, obs: torch.Tensor) -> torch.Tensor:
        """Predicted ``z(o')`` for each action ``[*B, num_actions, latent_dim]``."""
        return self.predict_from_embeddings(self.embed(obs))

    def scores(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """``d(x, y) - d(x'_a, y)`` for each action ``[*B, num_actions]`` (``x'_a``: the model's next embedding; a
        local metric's distances unscaled)."""
        check_same_shape(x, y, f"{self.in_keys[0]}", f"{self.in_keys[1]}")
        zx, zy = (self._checked(z) for z in _embed_pair(self.value.encoder, x, y))  # one encoder call, as V's
        d_now = self.value.distance_from_embeddings(zx, zy)
        d_next = self.value.distance_from_embeddings(self.predict_from_embeddings(zx), zy.unsqueeze(-2))
        return d_now.unsqueeze(-1) - d_next

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        x, y = (tensordict.get(k) for k in self.in_keys)
        tensordict.set(self.out_keys[0], self.scores(x, y))
        return tensordict


class _Scale(nn.Module):
    def __init__(self, beta: float):
        super().__init__()
        self.beta = float(beta)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.beta


def make_categorical_policy(head: TensorDictModuleBase, *, beta: float = 1.0, logits_key: NestedKey = "logits",
                            action_key: NestedKey = "action", return_log_prob: bool = False
                            ) -> ProbabilisticTensorDictSequential:
    """Wraps an action-score network into a TorchRL policy ``pi(a | .) = softmax(beta * scores)``.

    Reads ``head.in_keys``; writes ``head.out_keys[0]`` (raw scores), ``logits_key`` (``beta * scores``) and
    ``action_key`` (int64 ``[*B]``). Under ``InteractionType.DETERMINISTIC`` (TorchRL's default in losses and
    ``set_exploration_type(ExplorationType.DETERMINISTIC)``) the action is the argmax; under ``RANDOM`` (collector
    default) it is sampled. With ``return_log_prob=True`` the log-probability is written too.
    """
    if not beta > 0:
        raise ValueError(f"beta must be > 0, got {beta}")
    score_key = head.out_keys[0]
    modules: list[TensorDictModuleBase] = [head]
    if score_key != logits_key or beta != 1.0:
        modules.append(TensorDictModule(_Scale(beta), in_keys=[score_key], out_keys=[logits_key]))
    prob = ProbabilisticTensorDictModule(in_keys=[logits_key], out_keys=[action_key],
                                         distribution_class=torch.distributions.Categorical,
                                         return_log_prob=return_log_prob)
    return ProbabilisticTensorDictSequential(*modules, prob)


def UVPNPolicy(advantage_head: AdvantageHead, beta: float = 1.0, *, logits_key: NestedKey = "logits",
               action_key: NestedKey = "action", return_log_prob: bool = False) -> ProbabilisticTensorDictSequential:
    """The UVPN policy ``pi(a | s, g) = softmax(beta * A(s, a, g))`` (paper Eq. 2) as a TorchRL policy.

    In keys: ``advantage_head.in_keys`` (``"observation"``, ``"goal"``). Out keys: ``"advantage"``,
    ``logits_key`` and ``action_key`` (int64). See :func:`make_categorical_policy`.
    """
    return make_categorical_policy(advantage_head, beta=beta, logits_key=logits_key, action_key=action_key,
                                   return_log_prob=return_log_prob)
