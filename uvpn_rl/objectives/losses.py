"""UVPN training objectives as TorchRL ``LossModule`` subclasses.

Sign convention used throughout (and by :mod:`uvpn_rl.modules`): the value is a **distance**,
``V(o, g) = ||phi(o) - phi(g)||_p >= 0``. The paper defines ``V*(o, g) = -d(o, g)``; negate our V to get the
paper's. With V as a distance the advantage of a transition ``(o, a, o')`` for goal ``g`` (paper Eq. 3) is

    A*(a | o, g) = V(o, g) - V(o, o') - V(o', g)  <= 0   (triangle inequality; 0 on a geodesic),

which equals the paper's ``Q - V`` with a unit step reward: the detour the action costs. The policy prefers
the action with the largest (least negative) advantage. The losses on action-labelled transitions and planned
paths (inverse model, latent model, GRED) are in :mod:`uvpn_rl.objectives.transitions`.

Every loss reads tensors by the keys of its ``_AcceptedKeys`` dataclass (remap them with ``set_keys``), returns a
TensorDict whose ``loss_*`` entries are to be summed and whose other entries are detached diagnostics, and
validates its input: batch shapes must match exactly, actions must lie in ``[0, num_actions)``, targets must be
finite; anything else raises ``ValueError`` naming the value.

``reduction``: ``"mean"`` (default) or ``"sum"`` give scalar ``loss_*`` entries; ``"none"`` gives the per-sample
loss of each term, with the term's coefficient applied, in the shape documented by each loss (the input batch
shape ``[*B]`` for per-transition terms; terms over another set of pairs give one entry per pair). For every term
the ``"none"`` vector's mean equals the ``"mean"`` output and its sum the ``"sum"`` output (up to float rounding;
ValueDistillationLoss with dropped rows: see there). Diagnostics stay scalars.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import dispatch
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from uvpn_rl._stats import pearson
from uvpn_rl.modules.networks import DistanceValue, LocalMetric, PairHead, at_rest, check_same_shape
from uvpn_rl.objectives._checks import (
    check_actions,
    check_batch,
    check_finite,
    check_reduction,
    get_key,
    reduce,
)

__all__ = [
    "LocalMetricLoss",
    "ValueDistillationLoss",
    "UVPNLoss",
    "relabel_goals",
]


def relabel_goals(td: TensorDictBase, generator: torch.Generator | None = None, *, goal_key: NestedKey = "goal",
                  source_key: NestedKey = "observation", fraction: float = 1.0) -> TensorDictBase:
    """Goal relabelling (paper 2.2): each row gets as goal the ``source_key`` entry of another row of the batch.

    Returns a shallow copy of ``td`` (1-D batch) with ``goal_key`` set; the input is not modified. Row ``i``
    draws its goal from a uniformly chosen row ``j != i``. With ``fraction < 1`` only that share of rows is
    relabelled and the others keep their existing ``goal_key`` entry (which must then exist).
    """
    if td.batch_dims != 1:
        raise ValueError(f"relabel_goals needs a 1-D batch, got batch_size {tuple(td.batch_size)}; reshape(-1) first")
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction must be in [0, 1], got {fraction}")
    src = get_key(td, source_key, "relabel_goals")
    goal = src[_other_rows(td.batch_size[0], generator, src.device)]
    out = td.copy()
    if fraction < 1.0:
        old = get_key(td, goal_key, "relabel_goals(fraction < 1)")
        check_same_shape(old, goal, str(goal_key), str(source_key))
        keep = torch.rand(td.batch_size[0], generator=generator, device=src.device) >= fraction
        goal = torch.where(keep.view(-1, *([1] * (goal.dim() - 1))), old, goal)
    out.set(goal_key, goal)
    return out


def _other_rows(n: int, generator: torch.Generator | None, device) -> torch.Tensor:
    """Row ``i``'s goal row: a uniformly drawn ``j != i`` of ``n`` (int64 ``[n]``; the draw of
    :func:`relabel_goals`)."""
    if n < 2:
        raise ValueError(f"relabel_goals needs at least 2 rows to draw goals from other states, got {n}")
    offset = torch.randint(1, n, (n,), generator=generator, device=device)
    return (torch.arange(n, device=device) + offset) % n


def _rows(x: torch.Tensor, shape, reduction: str) -> torch.Tensor:
    """``x`` reshaped to the batch ``shape`` for ``reduction="none"`` (``"mean"``/``"sum"`` untouched)."""
    return x.reshape(shape) if reduction == "none" else x


class _UVPNLossBase(LossModule):
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # no value estimator: targets come from the graph or from V directly


# --------------------------------------------------------------------------------------------------------------
class LocalMetricLoss(_UVPNLossBase):
    """Trains the Siamese local metric ``d_local(o, o') = ||psi(o) - psi(o')||`` on consecutive observations.

    Objectives (``objective=``):

    * ``"regression"`` (the reference code's objective, plan2vec): ``loss_local = |d(o_t, o_t+1) - step_length|``
      (L1) plus ``loss_hinge = hinge_coef * relu(margin - d(o_i, o'_j))`` on shuffled pairs (a random
      derangement of the batch's next observations), pushing random pairs beyond ``margin``.
      With ``failure_observation`` / ``failure_other`` in the input (pairs whose traversal failed, e.g. an edge
      through a wall the agent could not follow), ``loss_failure = failure_coef * relu(failure_margin - d(o_u, o_w))``
      pushes them beyond ``failure_margin`` (default ``margin``): a blocked move is not a one-step neighbour
      (paper 2.3). A ``failure_margin`` just above the graph's edge radius says "not an edge" and no more.
    * ``"contrastive"`` (noise-contrastive / InfoNCE): logits ``-d(psi(o_i), psi(o'_j)) / temperature`` over the
      batch, cross-entropy with the true successor as positive: ``loss_contrastive``.

    Updates: the local metric's encoder only, in the objective's own unit: a :class:`LocalMetric`'s calibration
    (``scale``, :meth:`LocalMetric.calibrate_`) is not seen by the loss. Reads ``observation`` and
    ``next_observation``.
    Diagnostics: ``distance_pos`` (mean d of true pairs), ``distance_neg`` (mean d of shuffled pairs) and, for the
    contrastive objective, ``accuracy`` (positive ranked first).

    A metric over an :class:`~uvpn_rl.modules.EnsembleEncoder` trains every member on its own distance
    (:meth:`LocalMetric.member_distances_from_embeddings`), on the same pairs and negatives, each loss the mean over
    members; the diagnostics then average over the members too.

    ``reduction="none"``: ``loss_local`` and ``loss_hinge`` are ``[*B]`` (row i's hinge is on its shuffled pair,
    which depends on the batch), ``loss_contrastive`` is ``[*B]`` (row i's cross-entropy against the whole batch
    of successors as negatives: per row, but not independent of the other rows), and ``loss_failure`` is ``[F]``,
    one entry per failure pair (a different set from the transitions).
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read by :class:`LocalMetricLoss`.

        Attributes:
            observation (NestedKey): o_t. Defaults to ``"observation"``.
            next_observation (NestedKey): o_t+1. Defaults to ``("next", "observation")``.
            failure_observation (NestedKey): optional; start observations of failed traversals. Defaults to
                ``"failure_observation"``.
            failure_other (NestedKey): optional; their end observations. Defaults to ``"failure_other"``.
        """

        observation: NestedKey = "observation"
        next_observation: NestedKey = ("next", "observation")
        failure_observation: NestedKey = "failure_observation"
        failure_other: NestedKey = "failure_other"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    local_metric: LocalMetric
    local_metric_params: TensorDictParams
    target_local_metric_params: TensorDictParams

    OBJECTIVES = ("regression", "contrastive")

    def __init__(self, local_metric: LocalMetric, *, objective: str = "regression", step_length: float = 1.0,
                 margin: float = 2.0, hinge_coef: float = 1.0, temperature: float = 1.0, failure_coef: float = 1.0,
                 failure_margin: float | None = None, reduction: str = "mean"):
        super().__init__()
        if objective not in self.OBJECTIVES:
            raise ValueError(f"unknown local-metric objective {objective!r}; expected one of {self.OBJECTIVES}")
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        self.objective = objective
        self.step_length, self.margin, self.hinge_coef = float(step_length), float(margin), float(hinge_coef)
        self.temperature = float(temperature)
        if not failure_coef >= 0:
            raise ValueError(f"failure_coef must be >= 0, got {failure_coef}")
        self.failure_coef = float(failure_coef)
        if failure_margin is not None and not failure_margin > 0:
            raise ValueError(f"failure_margin must be > 0 or None, got {failure_margin}")
        self.failure_margin = self.margin if failure_margin is None else float(failure_margin)
        self.reduction = check_reduction(reduction)
        self.convert_to_functional(local_metric, "local_metric")

    @property
    def in_keys(self):
        return [self.tensor_keys.observation, self.tensor_keys.next_observation]

    @property
    def out_keys(self):
        if self.objective == "regression":
            return ["loss_local", "loss_hinge", "distance_pos", "distance_neg"]
        return ["loss_contrastive", "distance_pos", "distance_neg", "accuracy"]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        obs = get_key(tensordict, k.observation, "LocalMetricLoss")
        nxt = get_key(tensordict, k.next_observation, "LocalMetricLoss")
        check_same_shape(obs, nxt, str(k.observation), str(k.next_observation))
        bd = tensordict.batch_dims
        obs, nxt = obs.reshape(-1, *obs.shape[bd:]), nxt.reshape(-1, *nxt.shape[bd:])
        n = obs.shape[0]
        if n < 2:
            raise ValueError(f"LocalMetricLoss needs a batch of at least 2 transitions for negatives, got {n}")
        with self.local_metric_params.to_module(self.local_metric):
            metric = self.local_metric
            # [n, K]: each member's own distance (K = 1 for a single metric); the losses are averaged over members
            dist = metric.member_distances_from_embeddings if metric.num_members > 1 else (
                lambda a, b: metric.distance_from_embeddings(a, b).unsqueeze(-1))
            z = metric.encoder(torch.stack([obs, nxt]))  # the objective's own unit (no calibration)
            za, zb = z[0], z[1]
            d_pos = dist(za, zb)
            if self.objective == "regression":
                perm = torch.randperm(n, device=obs.device)
                neg = torch.empty_like(perm)
                neg[perm] = perm.roll(-1)  # derangement: row i is paired with another row's successor
                d_neg = dist(za, zb[neg])
                bs, r = tensordict.batch_size, self.reduction
                out = TensorDict(
                    loss_local=reduce(_rows((d_pos - self.step_length).abs().mean(-1), bs, r), r),
                    loss_hinge=self.hinge_coef * reduce(_rows(F.relu(self.margin - d_neg).mean(-1), bs, r), r),
                )
            else:
                d_all = dist(za.unsqueeze(1), zb.unsqueeze(0))  # [n, n, K]
                logits = (-d_all / self.temperature).movedim(-1, 0)  # [K, n, n]
                labels = torch.arange(n, device=obs.device)
                ce = F.cross_entropy(logits.flatten(0, 1), labels.repeat(logits.shape[0]), reduction="none")
                ce = ce.view(logits.shape[0], n).mean(0)
                off = ~torch.eye(n, dtype=torch.bool, device=obs.device)
                d_neg = d_all[off]
                out = TensorDict(loss_contrastive=reduce(_rows(ce, tensordict.batch_size, self.reduction),
                                                         self.reduction),
                                 accuracy=(logits.argmax(-1) == labels).float().mean().detach())
            fo = tensordict.get(k.failure_observation, None)
            if fo is not None and self.failure_coef > 0:
                fw = get_key(tensordict, k.failure_other, "LocalMetricLoss")
                check_same_shape(fo, fw, str(k.failure_observation), str(k.failure_other))
                fo, fw = fo.reshape(-1, *obs.shape[1:]), fw.reshape(-1, *obs.shape[1:])
                zf = metric.encoder(torch.stack([fo, fw]))
                d_fail = dist(zf[0], zf[1])
                out.set("loss_failure", self.failure_coef * reduce(F.relu(self.failure_margin - d_fail).mean(-1),
                                                                   self.reduction))
                out.set("distance_failed", d_fail.detach().mean())
        out.set("distance_pos", d_pos.detach().mean())
        out.set("distance_neg", d_neg.detach().mean())
        return out


# --------------------------------------------------------------------------------------------------------------
class ValueDistillationLoss(_UVPNLossBase):
    """Value distillation (paper Eq. 1): regress ``V(o, g)`` to the shortest-path length found on the graph.

    ``target="length"`` (default) regresses ``V(o, g)`` to ``target_length`` (sum of edge lengths of the shortest
    path). ``target="discounted"`` regresses to the discounted cost
    ``sum_{t < n} gamma^t = (1 - gamma^n) / (1 - gamma)`` of a path of ``n = target_hops`` unit-cost steps
    (``target_length`` is used as ``n`` when ``target_hops`` is absent); this is the negated discounted return
    ``-sum gamma^t r_t`` with ``r_t = -1``, i.e. Eq. 1 in our distance sign convention.
    ``loss_function``: ``"l1"`` (default, Eq. 1), ``"l2"`` or ``"smooth_l1"``.

    Masking of local pairs (the reference masks pairs the local metric already covers, so that the graph
    supervises long range): rows with ``target_length <= min_target_length`` are dropped, and when the ``mask``
    key is set (``set_keys(mask="...")``) rows where that bool ``[B]`` entry is False are dropped too.

    Updates: the value network's encoder ``phi`` only. Reads ``observation``, ``goal``, ``target_length``
    (float ``[*B]``, exactly the batch shape), optionally ``target_hops`` and ``mask``.
    Diagnostics: ``pearson_r`` (V vs target, kept rows), ``mae``, ``value_mean``, ``target_mean``, ``num_pairs``.

    ``reduction="none"``: ``loss_value`` is ``[*B]``, aligned with the input rows, 0 on the rows dropped by
    ``min_target_length`` / ``mask`` (no gradient there). Its sum equals the ``"sum"`` output; the ``"mean"``
    output is the mean over the ``num_pairs`` kept rows (``loss_value.sum() / num_pairs``, 0 if none is kept),
    which equals ``loss_value.mean()`` when no row is dropped.

    ``pairwise=True``: every start against every goal, each observation encoded once. ``observation`` is
    ``[B, *obs]``, ``goal`` ``[G, *obs]`` (any tensordict batch size, e.g. ``[]``), and ``target_length``,
    ``target_hops`` and ``mask`` are ``[B, G]``; ``loss_value`` (``"none"``) is ``[B, G]``. Targets of rows dropped by
    ``mask`` may be non-finite (e.g. unreachable pairs of an all-pairs table); the kept ones must be finite.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read by :class:`ValueDistillationLoss`.

        Attributes:
            observation (NestedKey): start observation o. Defaults to ``"observation"``.
            goal (NestedKey): goal observation g. Defaults to ``"goal"``.
            target_length (NestedKey): shortest-path length on the graph, float ``[*B]``. Defaults to
                ``"target_length"``.
            target_hops (NestedKey): number of edges of that path (only for ``target="discounted"``; optional).
                Defaults to ``"target_hops"``.
            mask (NestedKey): optional bool ``[*B]`` row mask (True = keep). Defaults to ``None`` (not read).
        """

        observation: NestedKey = "observation"
        goal: NestedKey = "goal"
        target_length: NestedKey = "target_length"
        target_hops: NestedKey = "target_hops"
        mask: NestedKey | None = None

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_value", "pearson_r", "mae", "value_mean", "target_mean", "num_pairs"]
    value_network: DistanceValue
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")
    TARGETS = ("length", "discounted")

    def __init__(self, value_network: DistanceValue, *, loss_function: str = "l1", target: str = "length",
                 gamma: float = 0.99, min_target_length: float | None = None, pairwise: bool = False,
                 reduction: str = "mean"):
        super().__init__()
        self.pairwise = bool(pairwise)
        if loss_function not in self.LOSS_FUNCTIONS:
            raise ValueError(f"unknown loss_function {loss_function!r}; expected one of {self.LOSS_FUNCTIONS}")
        if target not in self.TARGETS:
            raise ValueError(f"unknown target {target!r}; expected one of {self.TARGETS}")
        if target == "discounted" and not 0.0 < gamma < 1.0:
            raise ValueError(f"gamma must be in (0, 1) for the discounted target, got {gamma}")
        self.loss_function, self.target, self.gamma = loss_function, target, float(gamma)
        self.min_target_length = None if min_target_length is None else float(min_target_length)
        self.reduction = check_reduction(reduction)
        self.convert_to_functional(value_network, "value_network")

    @property
    def in_keys(self):
        k = self.tensor_keys
        keys = [k.observation, k.goal, k.target_length]
        if self.target == "discounted":
            keys.append(k.target_hops)
        if k.mask is not None:
            keys.append(k.mask)
        return keys

    def _pair_shape(self, tensordict: TensorDictBase) -> tuple[torch.Size, str]:
        """The shape of targets / values and what it comes from."""
        if not self.pairwise:
            return tensordict.batch_size, "the tensordict batch"
        k = self.tensor_keys
        b = get_key(tensordict, k.observation, "ValueDistillationLoss").shape[0]
        g = get_key(tensordict, k.goal, "ValueDistillationLoss").shape[0]
        return torch.Size([b, g]), f"[{k.observation} rows, {k.goal} rows] (pairwise)"

    def _keep(self, tensordict: TensorDictBase, shape: torch.Size, ref: str) -> torch.Tensor | None:
        """The ``mask`` entry (bool, ``shape``) or None when no mask key is set."""
        k = self.tensor_keys
        if k.mask is None:
            return None
        m = get_key(tensordict, k.mask, "ValueDistillationLoss")
        check_batch(m, shape, str(k.mask), ref)
        if m.dtype != torch.bool:
            raise ValueError(f"{k.mask} must be a bool mask, got dtype {m.dtype}")
        return m

    def regression_target(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The (validated) regression target ``[*B]`` (pairwise: ``[B, G]``) for ``tensordict``."""
        k = self.tensor_keys
        shape, ref = self._pair_shape(tensordict)
        length = get_key(tensordict, k.target_length, "ValueDistillationLoss")
        check_batch(length, shape, str(k.target_length), ref)
        m = self._keep(tensordict, shape, ref) if self.pairwise else None
        if m is not None:  # pairwise: dropped pairs may hold anything (e.g. inf for unreachable)
            length = torch.where(m, length, torch.zeros((), dtype=length.dtype))
        check_finite(length, str(k.target_length))
        if (length < 0).any():
            raise ValueError(f"{k.target_length} holds negative path lengths (min {length.min().item()})")
        if self.target == "length":
            return length
        hops = tensordict.get(k.target_hops, None)
        if hops is None:
            hops = length
        else:
            check_batch(hops, shape, str(k.target_hops), ref)
            hops = hops.to(length.dtype)
            if m is not None:
                hops = torch.where(m, hops, torch.zeros((), dtype=hops.dtype))
            check_finite(hops, str(k.target_hops))
        return (1.0 - self.gamma ** hops) / (1.0 - self.gamma)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        obs = get_key(tensordict, k.observation, "ValueDistillationLoss")
        goal = get_key(tensordict, k.goal, "ValueDistillationLoss")
        if self.pairwise:
            check_same_shape(obs[:1], goal[:1], str(k.observation), str(k.goal))
        else:
            check_same_shape(obs, goal, str(k.observation), str(k.goal))
        target = self.regression_target(tensordict)
        keep = torch.ones_like(target, dtype=torch.bool)
        if self.min_target_length is not None:
            keep &= get_key(tensordict, k.target_length, "ValueDistillationLoss") > self.min_target_length
        m = self._keep(tensordict, *self._pair_shape(tensordict))
        if m is not None:
            keep &= m
        with self.value_network_params.to_module(self.value_network):
            if self.pairwise:
                net = self.value_network
                value = net.distance_from_embeddings(net.embed(obs).unsqueeze(1), net.embed(goal).unsqueeze(0))
            else:
                value = self.value_network.distance(obs, goal)
        check_batch(value, target.shape, "value prediction", str(k.target_length))
        if self.loss_function == "l1":
            err = (value - target).abs()
        elif self.loss_function == "l2":
            err = (value - target).pow(2)
        else:
            err = F.smooth_l1_loss(value, target, reduction="none")
        v, t = value.detach()[keep], target[keep]
        return TensorDict(
            loss_value=reduce(err, self.reduction, keep),
            pearson_r=torch.tensor(pearson(v, t), dtype=torch.float32),
            mae=(v - t).abs().mean() if v.numel() else torch.tensor(float("nan")),
            value_mean=v.mean() if v.numel() else torch.tensor(float("nan")),
            target_mean=t.mean() if t.numel() else torch.tensor(float("nan")),
            num_pairs=torch.tensor(int(keep.sum())),
        )


# --------------------------------------------------------------------------------------------------------------
class UVPNLoss(_UVPNLossBase):
    """UVPN advantage loss (paper Eq. 3-4) with goal relabelling and an inverse-model term.

    For transitions ``(o, a, o')`` with a (relabelled) goal ``g``, the advantage target uses V as a distance:

        A*(a | o, g) = V(o, g) - max(V(o, o'), min_step_cost) - V(o', g)   (<= 0, 0 on a geodesic)

    This is Eq. 3 written with distances (paper: ``V = -d``, so the paper's ``V(s,g) - [V(s,s') + V(s',g)]``
    with V negated is exactly this detour, up to the sign flip of V). ``min_step_cost=0`` (default) is the paper's
    form; a positive value (e.g. the step length) stops blocked moves (``o' == o``, ``V(o, o') = 0``) from scoring
    as geodesic, which they otherwise do. ``advantage_clip`` clips the target to ``[-advantage_clip, 0]``.
    V is detached; with ``target_value_network=True`` it is evaluated with target parameters that
    ``torchrl.objectives.SoftUpdate(loss, tau=...)`` (or ``HardUpdate``) keep up to date.

    Terms (all update the advantage head only; the value network never receives gradients from this loss):

    * ``loss_advantage = advantage_coef * |A(a | o, g) - A*(a | o, g)|`` (L1, Eq. 4 first term);
    * ``loss_inverse = inverse_coef * -log softmax(beta * A(. | o, o'))[a]`` (Eq. 4 second term);
    * ``loss_awr`` (only when ``awr_coef > 0``): advantage-weighted regression of ``softmax(beta * A(. | o, g))``
      onto ``a`` with weights ``exp(awr_beta * (A* - max_batch A*))``, i.e. clipped and normalised so that the
      largest weight is 1 (paper 6.8).

    With ``relabel_goals=True`` the goal is drawn inside the loss from other rows' ``observation``
    (:func:`relabel_goals`); otherwise the ``goal`` entry of the input is used. Uniform relabelling makes most
    goals far, where the first moves matter least; ``near_goal_fraction`` (relabelling only) draws that share
    of the goals instead from the ``near_goal_k`` rows nearest to ``o`` in V (detached), so the head also learns
    the last moves of an approach. ``goal_rest_dims`` zeroes those observation dims of every goal (dm-control state:
    the velocities, since goals are given at rest and the planner aims at vertices at rest); ``goal_rest_frames``
    k > 1 takes goals of k stacked frames at rest (every frame the latest: dm-control pixels with
    ``frame_stack``), :func:`~uvpn_rl.modules.at_rest`. ``goals_per_transition`` K > 1 (relabelling only) draws K
    goals for every transition and fits the taken action's advantage toward each (the transition's loss is the mean
    over its K goals): the target needs only V, so one transition labels its action for many goals at the cost of
    the head's MLP alone, and what an action does whatever the goal (a move blocked by a wall costs
    ``min_step_cost`` toward every goal) is seen K times as often. ``stay_cost`` c (None: off) sets the target of
    every transition whose ``o'`` equals ``o`` exactly (a move blocked by a wall, a turn into no street) to ``-c``
    whatever the goal: in Eq. 3 such a move costs only ``min_step_cost``, about what a move around a corner costs
    where V is smooth across the corner, so a greedy head may prefer it there, and a deterministic policy that
    chose it once chooses it again from the same observation, for ever.
    ``loss.parameters()`` includes V's (online) parameters, shared with the value network passed in (train V
    with :class:`ValueDistillationLoss`); they never get a gradient here, so optimizers skip them.
    Diagnostics: ``advantage_target_mean``, ``advantage_mae``, ``inverse_accuracy`` (argmax of
    ``A(. | o, o')`` equals ``a``), ``geodesic_fraction`` (share of targets within 1e-3 of 0).

    ``reduction="none"``: ``loss_advantage``, ``loss_inverse`` and ``loss_awr`` are ``[*B]`` (the input batch
    shape, also with ``relabel_goals=True``; with K goals each row's mean over them); the AWR weights are
    normalised by the batch's largest target.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read by :class:`UVPNLoss`.

        Attributes:
            observation (NestedKey): o. Defaults to ``"observation"``.
            action (NestedKey): action taken, int64 ``[*B]``. Defaults to ``"action"``.
            next_observation (NestedKey): o'. Defaults to ``("next", "observation")``.
            goal (NestedKey): relabelled goal g (same shape as o). Defaults to ``"goal"``.
        """

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        next_observation: NestedKey = ("next", "observation")
        goal: NestedKey = "goal"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    advantage_network: PairHead
    advantage_network_params: TensorDictParams
    target_advantage_network_params: TensorDictParams
    value_network: DistanceValue
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(self, advantage_network: PairHead, value_network: DistanceValue, *, beta: float = 1.0,
                 advantage_coef: float = 1.0, inverse_coef: float = 1.0, awr_coef: float = 0.0,
                 awr_beta: float = 1.0, min_step_cost: float = 0.0, advantage_clip: float | None = None,
                 target_value_network: bool = False, relabel_goals: bool = False, near_goal_fraction: float = 0.0,
                 near_goal_k: int = 8, goal_rest_dims: tuple = (), goal_rest_frames: int = 1,
                 goals_per_transition: int = 1, stay_cost: float | None = None, reduction: str = "mean"):
        super().__init__()
        if stay_cost is not None and not stay_cost > 0:
            raise ValueError(f"stay_cost must be > 0 or None, got {stay_cost}")
        self.stay_cost = None if stay_cost is None else float(stay_cost)
        if isinstance(goals_per_transition, bool) or int(goals_per_transition) != goals_per_transition or \
                goals_per_transition < 1:
            raise ValueError(f"goals_per_transition must be an int >= 1, got {goals_per_transition!r}")
        if goals_per_transition > 1 and not relabel_goals:
            raise ValueError(f"goals_per_transition={goals_per_transition} draws goals from the batch: it needs "
                             "relabel_goals=True")
        self.goals_per_transition = int(goals_per_transition)
        if not 0.0 <= near_goal_fraction <= 1.0:
            raise ValueError(f"near_goal_fraction must be in [0, 1], got {near_goal_fraction}")
        if near_goal_fraction > 0 and not relabel_goals:
            raise ValueError("near_goal_fraction > 0 draws goals from the batch: it needs relabel_goals=True")
        if int(near_goal_k) < 1:
            raise ValueError(f"near_goal_k must be >= 1, got {near_goal_k}")
        if not beta > 0:
            raise ValueError(f"beta must be > 0, got {beta}")
        if advantage_clip is not None and not advantage_clip > 0:
            raise ValueError(f"advantage_clip must be > 0 or None, got {advantage_clip}")
        if min_step_cost < 0:
            raise ValueError(f"min_step_cost must be >= 0, got {min_step_cost}")
        self.beta, self.awr_beta = float(beta), float(awr_beta)
        self.advantage_coef, self.inverse_coef = float(advantage_coef), float(inverse_coef)
        self.awr_coef = float(awr_coef)
        self.min_step_cost = float(min_step_cost)
        self.advantage_clip = None if advantage_clip is None else float(advantage_clip)
        self.use_target_value_network = bool(target_value_network)
        self.relabel = bool(relabel_goals)
        self.near_goal_fraction, self.near_goal_k = float(near_goal_fraction), int(near_goal_k)
        self.goal_rest_dims = tuple(int(d) for d in goal_rest_dims)
        if int(goal_rest_frames) < 1:
            raise ValueError(f"goal_rest_frames must be >= 1, got {goal_rest_frames}")
        self.goal_rest_frames = int(goal_rest_frames)
        self.reduction = check_reduction(reduction)
        self.num_actions = advantage_network.num_actions
        self.convert_to_functional(advantage_network, "advantage_network")
        self.convert_to_functional(value_network, "value_network", create_target_params=self.use_target_value_network)

    @property
    def in_keys(self):
        k = self.tensor_keys
        keys = [k.observation, k.action, k.next_observation]
        return keys if self.relabel else keys + [k.goal]

    @property
    def out_keys(self):
        keys = ["loss_advantage", "loss_inverse"] + (["loss_awr"] if self.awr_coef > 0 else [])
        return keys + ["advantage_target_mean", "advantage_mae", "inverse_accuracy", "geodesic_fraction"]

    def _inputs(self, tensordict: TensorDictBase):
        """``(obs, action, next_obs, goal, goal_rows)``: with relabelling, ``goal == obs[goal_rows]`` (so the
        goals' embeddings are gathered from the observations', not computed again), else ``goal_rows`` is None."""
        k = self.tensor_keys
        rows = None
        if self.relabel:
            tensordict = tensordict.reshape(-1)
            obs = get_key(tensordict, k.observation, "UVPNLoss")
            n = tensordict.batch_size[0]
            # relabel_goals' draw, goals_per_transition times: [n * K], row i's K goals at i * K ... i * K + K - 1
            rows = torch.stack([_other_rows(n, None, obs.device) for _ in range(self.goals_per_transition)], 1)
            rows = rows.reshape(-1)
            goal = obs[rows]
        else:
            obs = get_key(tensordict, k.observation, "UVPNLoss")
            goal = get_key(tensordict, k.goal, "UVPNLoss")
        nxt = get_key(tensordict, k.next_observation, "UVPNLoss")
        check_same_shape(obs, nxt, str(k.observation), str(k.next_observation))
        check_same_shape(obs[:1], goal[:1], str(k.observation), str(k.goal))
        if not self.relabel:
            check_same_shape(obs, goal, str(k.observation), str(k.goal))
        if self.near_goal_fraction > 0:  # only with relabel_goals (checked at construction)
            rows = self._near_goals(obs, rows)
            goal = obs[rows]
        if self.goal_rest_frames > 1:
            if goal.dim() != 4 or goal.shape[1] % self.goal_rest_frames:
                raise ValueError(f"goal_rest_frames={self.goal_rest_frames} needs image goals [N, "
                                 f"{self.goal_rest_frames} x C, H, W], got goals of shape {tuple(goal.shape)}")
        if self.goal_rest_dims:
            if goal.dim() != 2 or max(self.goal_rest_dims) >= goal.shape[-1]:
                raise ValueError(f"goal_rest_dims {list(self.goal_rest_dims)} need flat goals with more dims, got "
                                 f"goals of shape {tuple(goal.shape)}")
        if self.goal_rest_dims or self.goal_rest_frames > 1:
            goal, rows = at_rest(goal, self.goal_rest_dims, self.goal_rest_frames), None  # no longer rows of obs
        action = get_key(tensordict, k.action, "UVPNLoss")
        check_actions(action, self.num_actions, tensordict.batch_size, str(k.action))
        return obs, action, nxt, goal, rows

    @torch.no_grad()
    def _near_goals(self, obs: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """The goal rows ``rows`` (``[n * K]``: row i's K goals together) with a ``near_goal_fraction`` share
        replaced by one of the ``near_goal_k`` other rows nearest to the row's observation in V (online parameters,
        no gradient)."""
        n = obs.shape[0]
        K = rows.shape[0] // n
        k = min(self.near_goal_k, n - 1)
        with self.value_network_params.to_module(self.value_network):
            phi = self.value_network.embed(obs)
            dist = self.value_network.distance_from_embeddings(phi.unsqueeze(1), phi.unsqueeze(0))  # [n, n]
        dist = dist.clone()
        dist.fill_diagonal_(float("inf"))
        nearest = dist.topk(k, dim=-1, largest=False).indices  # [n, k]
        pick = nearest.gather(-1, torch.randint(0, k, (n, K), device=obs.device)).reshape(-1)
        near = torch.rand(n * K, device=obs.device) < self.near_goal_fraction
        return torch.where(near, pick, rows)

    @torch.no_grad()
    def advantage_target(self, obs: torch.Tensor, next_obs: torch.Tensor, goal: torch.Tensor,
                         goal_rows: torch.Tensor | None = None) -> torch.Tensor:
        """``A*(a | o, g)`` ``[*B]`` for transitions ``o -> o'`` (V detached; target params if enabled).
        ``goal_rows`` (int64 ``[N]``, 1-D batches): ``goal`` is ``obs[goal_rows]``, whose embeddings are then
        gathered from the observations' instead of computed again (a third fewer frames through V).
        ``K`` goals per transition (1-D batches of ``N`` transitions): ``goal`` (and ``goal_rows``) hold ``N * K``
        entries, transition i's at ``i * K ... i * K + K - 1``, and the target is ``[N * K]`` in that order."""
        n = obs.shape[0]
        K = (goal.shape[0] if goal_rows is None else goal_rows.shape[0]) // max(n, 1)
        params = self.target_value_network_params if self.use_target_value_network else self.value_network_params
        with params.to_module(self.value_network):
            if goal_rows is None and K == 1:
                phi_o, phi_n, phi_g = self.value_network.embed(torch.stack([obs, next_obs, goal])).unbind(0)
            else:
                phi_o, phi_n = self.value_network.embed(torch.stack([obs, next_obs])).unbind(0)
                phi_g = self.value_network.embed(goal) if goal_rows is None else phi_o[goal_rows]
                if K > 1:
                    phi_o, phi_n = phi_o.repeat_interleave(K, 0), phi_n.repeat_interleave(K, 0)
            d = self.value_network.distance_from_embeddings
            v_og, v_on, v_ng = d(phi_o, phi_g), d(phi_o, phi_n), d(phi_n, phi_g)
        target = v_og - v_on.clamp_min(self.min_step_cost) - v_ng
        check_finite(target, "advantage target A*(a|o,g) (value network output)")
        if self.stay_cost is not None:  # a move that left the observation as it was
            same = next_obs == obs
            stay = (same.reshape(*target.shape, -1).all(-1) if K == 1
                    else same.reshape(n, -1).all(-1).repeat_interleave(K))
            target = torch.where(stay, target.new_tensor(-self.stay_cost), target)
        if self.advantage_clip is not None:
            target = target.clamp(min=-self.advantage_clip)
        return target

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        bs, r = tensordict.batch_size, self.reduction
        obs, action, nxt, goal, rows = self._inputs(tensordict)
        K = self.goals_per_transition
        target = self.advantage_target(obs, nxt, goal, rows)  # [*B] (K > 1: [N * K])
        with self.advantage_network_params.to_module(self.advantage_network):
            head = self.advantage_network
            if rows is None and K == 1:
                z_o, z_g, z_n = head.encode(torch.stack([obs, goal, nxt])).unbind(0)
            else:  # relabelled goals are rows of obs: their features are gathered (gradients add up the same)
                z_o, z_n = head.encode(torch.stack([obs, nxt])).unbind(0)
                # index_select, not z_o[rows]: the backward of advanced indexing (index_put_ with accumulate) adds
                # the repeated rows' gradients with parallel atomic float adds on CPU (torch threads > 1, >= 32768
                # elements), in no fixed order, so two runs of one seed drifted apart in the last bits;
                # index_select's backward (index_add_) adds them in index order
                z_g = head.encode(goal) if rows is None else z_o.index_select(0, rows)
            z_oK = z_o if K == 1 else z_o.index_select(0, torch.arange(z_o.shape[0], device=z_o.device
                                                                      ).repeat_interleave(K))
            adv_goal = head.scores_from_features(z_oK, z_g)  # A(. | o, g)   [*B, A] (K > 1: [N * K, A])
            adv_next = head.scores_from_features(z_o, z_n)  # A(. | o, o')  [*B, A]
        a = action.unsqueeze(-1)
        aK = a if K == 1 else a.reshape(-1, 1).repeat_interleave(K, 0)
        adv_taken = adv_goal.gather(-1, aK).squeeze(-1)
        check_batch(adv_taken, target.shape, "A(a|o,g)", "the advantage target")
        logp_inv = torch.log_softmax(self.beta * adv_next, dim=-1).gather(-1, a).squeeze(-1)

        def per_row(x):  # [N * K] -> the transition's mean over its K goals, in the batch shape
            return _rows(x if K == 1 else x.view(-1, K).mean(1), bs, r)

        out = TensorDict(
            loss_advantage=self.advantage_coef * reduce(per_row((adv_taken - target).abs()), r),
            loss_inverse=self.inverse_coef * reduce(_rows(-logp_inv, bs, r), r),
        )
        if self.awr_coef > 0:
            w = torch.exp(self.awr_beta * (target - target.max())).clamp(max=1.0)
            logp = torch.log_softmax(self.beta * adv_goal, dim=-1).gather(-1, aK).squeeze(-1)
            out.set("loss_awr", self.awr_coef * reduce(per_row(-w * logp), r))
        scale = goal.new_tensor(1e-3)
        out.update(dict(
            advantage_target_mean=target.mean(),
            advantage_mae=(adv_taken.detach() - target).abs().mean(),
            inverse_accuracy=(adv_next.detach().argmax(-1) == action).float().mean(),
            geodesic_fraction=(target > -scale).float().mean(),
        ))
        return out
