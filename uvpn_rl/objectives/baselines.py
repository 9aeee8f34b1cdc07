"""Losses of the value-learning baselines (paper 6.7, Fig. 8/9), as TorchRL ``LossModule`` subclasses.

* :class:`VAELoss`: the negative ELBO of a :class:`~uvpn_rl.modules.baselines.VAE` (its distance: between posterior
  means).
* :class:`SPTMReachabilityLoss`: SPTM's reachability classifier (Savinov et al. 2018), here on one-step pairs: the
  true successor is "reachable", another row's successor "not reachable".
* :class:`NCELoss`: the noise-contrastive (InfoNCE) embedding, i.e. :class:`~uvpn_rl.objectives.LocalMetricLoss`
  with ``objective="contrastive"`` (its distance: in the embedding).
* :class:`Plan2VecLoss`: plan2vec's value learning (Yang et al. 2019): ``V(o, g) = ||phi(o) - phi(g)||`` learned by
  one-step bootstrapping over the edges of the episodic memory graph,
  ``V(u, g) <- min_{v in N(u)} w_uv + V'(v, g)``, with a target network ``V'``.

The conventions are those of :mod:`uvpn_rl.objectives.losses`: keys through ``_AcceptedKeys`` (``set_keys``),
``loss_*`` entries to be summed, detached diagnostics, ``ValueError`` on bad input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import dispatch
from tensordict.utils import NestedKey

from uvpn_rl.modules.baselines import VAE, ReachabilityNetwork
from uvpn_rl.modules.networks import DistanceValue, LocalMetric, check_same_shape
from uvpn_rl.objectives._checks import check_reduction, get_key, reduce
from uvpn_rl.objectives.losses import LocalMetricLoss, _UVPNLossBase

__all__ = ["VAELoss", "SPTMReachabilityLoss", "NCELoss", "Plan2VecLoss"]


def _flat(x: torch.Tensor, batch_dims: int) -> torch.Tensor:
    return x.reshape(-1, *x.shape[batch_dims:])


# --------------------------------------------------------------------------------------------------------------
class VAELoss(_UVPNLossBase):
    """Negative ELBO of a VAE: ``loss_reconstruction + beta * loss_kl``, per observation, summed over its elements.

    ``likelihood="bernoulli"`` (images: uint8 targets scaled to [0, 1], the decoder gives logits; binary
    cross-entropy) or ``"gaussian"`` (state vectors: ``||x - x_hat||^2 / (2 obs_std^2)``). ``loss_kl`` is
    ``KL(N(mu, sigma^2) || N(0, I))`` times ``beta``. The latent is sampled with the reparameterisation trick.

    Updates: the VAE. Reads ``observation`` ``[*B, *obs]``. Diagnostics: ``latent_std`` (mean posterior std).
    ``reduction="none"``: both terms ``[*B]``.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read by :class:`VAELoss`.

        Attributes:
            observation (NestedKey): the observations to encode and reconstruct. Defaults to ``"observation"``.
        """

        observation: NestedKey = "observation"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_reconstruction", "loss_kl", "latent_std"]
    vae: VAE
    vae_params: TensorDictParams
    target_vae_params: TensorDictParams

    LIKELIHOODS = ("bernoulli", "gaussian")

    def __init__(self, vae: VAE, *, likelihood: str = "bernoulli", beta: float = 1.0, obs_std: float = 0.1,
                 reduction: str = "mean"):
        super().__init__()
        if likelihood not in self.LIKELIHOODS:
            raise ValueError(f"unknown likelihood {likelihood!r}; expected one of {self.LIKELIHOODS}")
        if not beta >= 0:
            raise ValueError(f"beta must be >= 0, got {beta}")
        if not obs_std > 0:
            raise ValueError(f"obs_std must be > 0, got {obs_std}")
        self.likelihood, self.beta, self.obs_std = likelihood, float(beta), float(obs_std)
        self.reduction = check_reduction(reduction)
        self.convert_to_functional(vae, "vae")

    @property
    def in_keys(self):
        return [self.tensor_keys.observation]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        x = get_key(tensordict, self.tensor_keys.observation, "VAELoss")
        bs = tensordict.batch_size
        x = _flat(x, tensordict.batch_dims)
        with self.vae_params.to_module(self.vae):
            mu, log_var = self.vae.posterior(x)
            z = mu + torch.randn_like(mu) * (0.5 * log_var).exp()
            recon = self.vae.decode(z)
        if self.likelihood == "bernoulli":
            target = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
            nll = F.binary_cross_entropy_with_logits(recon, target, reduction="none")
        else:
            nll = (recon - x.float()).pow(2) / (2 * self.obs_std ** 2)
        nll = nll.flatten(1).sum(-1)
        kl = 0.5 * (mu.pow(2) + log_var.exp() - 1.0 - log_var).sum(-1)
        r = self.reduction
        shape = lambda v: v.reshape(bs) if r == "none" else v  # noqa: E731
        return TensorDict(loss_reconstruction=reduce(shape(nll), r), loss_kl=self.beta * reduce(shape(kl), r),
                          latent_std=(0.5 * log_var.detach()).exp().mean())


# --------------------------------------------------------------------------------------------------------------
class SPTMReachabilityLoss(_UVPNLossBase):
    """SPTM's reachability classifier on transitions ``(o_i, o'_i)``: cross-entropy with ``(o_i, o'_i)`` labelled
    reachable and ``num_negatives`` pairs ``(o_i, o'_j)`` per row (``j != i`` drawn uniformly: other rows'
    successors) labelled not reachable, the two classes weighted equally (SPTM balances positives and negatives
    1:1). SPTM draws negatives from far along the same trajectory; with independent transitions, other rows stand in.

    Updates: the reachability network. Reads ``observation`` and ``next_observation``.
    Out: ``loss_reachability`` (mean of the positive and negative mean cross-entropies); diagnostics
    ``accuracy_pos``, ``accuracy_neg``. ``reduction="none"``: ``loss_reachability`` ``[*B]``, row ``i``'s positive
    term plus the mean of its negatives, halved (its mean equals the ``"mean"`` output).
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read by :class:`SPTMReachabilityLoss`.

        Attributes:
            observation (NestedKey): o. Defaults to ``"observation"``.
            next_observation (NestedKey): o' (one step from o). Defaults to ``("next", "observation")``.
        """

        observation: NestedKey = "observation"
        next_observation: NestedKey = ("next", "observation")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_reachability", "accuracy_pos", "accuracy_neg"]
    reachability_network: ReachabilityNetwork
    reachability_network_params: TensorDictParams
    target_reachability_network_params: TensorDictParams

    def __init__(self, reachability_network: ReachabilityNetwork, *, num_negatives: int = 4, reduction: str = "mean"):
        super().__init__()
        if int(num_negatives) < 1:
            raise ValueError(f"num_negatives must be >= 1, got {num_negatives}")
        self.num_negatives = int(num_negatives)
        self.reduction = check_reduction(reduction)
        self.convert_to_functional(reachability_network, "reachability_network")

    @property
    def in_keys(self):
        return [self.tensor_keys.observation, self.tensor_keys.next_observation]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        obs = get_key(tensordict, k.observation, "SPTMReachabilityLoss")
        nxt = get_key(tensordict, k.next_observation, "SPTMReachabilityLoss")
        check_same_shape(obs, nxt, str(k.observation), str(k.next_observation))
        obs, nxt = _flat(obs, tensordict.batch_dims), _flat(nxt, tensordict.batch_dims)
        n = obs.shape[0]
        if n < 2:
            raise ValueError(f"SPTMReachabilityLoss needs a batch of at least 2 transitions, got {n}")
        net = self.reachability_network
        m = self.num_negatives
        rows = torch.arange(n, device=obs.device)
        other = (rows.unsqueeze(1) + torch.randint(1, n, (n, m), device=obs.device)) % n  # [n, m], never i
        with self.reachability_network_params.to_module(net):
            z = net.encode(torch.stack([obs, nxt]))
            za, zb = z[0], z[1]
            pos_logits = net.scores_from_features(za, zb)  # [n, 2]
            neg_logits = net.scores_from_features(za.unsqueeze(1).expand(n, m, -1), zb[other])  # [n, m, 2]
        pos = F.cross_entropy(pos_logits, torch.full((n,), net.REACHABLE, device=obs.device), reduction="none")
        neg = F.cross_entropy(neg_logits.reshape(n * m, 2), torch.full((n * m,), 1 - net.REACHABLE,
                                                                       device=obs.device), reduction="none")
        per_row = 0.5 * (pos + neg.reshape(n, m).mean(1))
        r = self.reduction
        return TensorDict(
            loss_reachability=reduce(per_row.reshape(tensordict.batch_size) if r == "none" else per_row, r),
            accuracy_pos=(pos_logits.detach().argmax(-1) == net.REACHABLE).float().mean(),
            accuracy_neg=(neg_logits.detach().argmax(-1) != net.REACHABLE).float().mean())


# --------------------------------------------------------------------------------------------------------------
class NCELoss(LocalMetricLoss):
    """The noise-contrastive (InfoNCE) embedding: :class:`LocalMetricLoss` with ``objective="contrastive"``
    (logits ``-||psi(o_i) - psi(o'_j)|| / temperature`` over the batch, the true successor as positive). Keys and
    outputs are LocalMetricLoss's (``loss_contrastive``, ``accuracy``, ...)."""

    def __init__(self, embedding: LocalMetric, *, temperature: float = 1.0, reduction: str = "mean"):
        super().__init__(embedding, objective="contrastive", temperature=temperature, failure_coef=0.0,
                         reduction=reduction)


# --------------------------------------------------------------------------------------------------------------
class Plan2VecLoss(_UVPNLossBase):
    """plan2vec (Yang et al. 2019): learn ``V(o, g) = ||phi(o) - phi(g)||`` by one-step bootstrapping over the
    edges of a graph (value iteration with a learned, factored value), instead of regressing to searched path
    lengths (UVPN's Eq. 1).

    For start vertices ``u`` (``observation`` ``[B, *obs]`` with their slots ``vertex_index`` ``[B]``) and goal
    vertices ``g`` (``goal`` ``[G, *obs]``, ``goal_index`` ``[G]``), every pair ``(u, g)`` with ``u != g`` gets the
    target ``T(u, g) = min_{v in N(u)} (w_uv + V'(v, g))``, the Bellman backup over ``u``'s out-edges, where
    ``V'(v, g) = ||phi'(v) - phi'(g)||`` is the target network (``V'(g, g) = 0``, so an edge into the goal ends the
    backup). ``loss_value`` is the L1 (``loss_function="l1"``) or smooth-L1 error of ``V(u, g)`` against ``T``.

    The target network is kept as its output: a table ``phi'`` of every vertex's embedding, recomputed from the online
    network every ``target_update_interval`` forward calls (a hard target update, as in DQN), and on the first call.

    Args:
        value_network: the :class:`~uvpn_rl.modules.DistanceValue` to train.
        neighbors: int64 ``[N, K]`` out-neighbour slots of each vertex (-1 padded), e.g. from
            :meth:`from_graph`.
        weights: float ``[N, K]`` edge lengths (ignored where ``neighbors`` is -1).
        vertex_observations: ``[N, *obs]`` the observation of every vertex slot (for the target table).
        target_update_interval: forward calls between target refreshes.
        loss_function: ``"l1"`` or ``"smooth_l1"``.
        chunk_size: vertices embedded per call when refreshing the table.

    Diagnostics: ``target_mean``, ``value_mean``, ``num_pairs``. ``reduction="none"``: ``loss_value`` ``[B, G]``
    (0 on dropped pairs: ``u == g`` or ``u`` without out-edges).
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read by :class:`Plan2VecLoss`.

        Attributes:
            observation (NestedKey): start observations ``[B, *obs]``. Defaults to ``"observation"``.
            vertex_index (NestedKey): their vertex slots, int64 ``[B]``. Defaults to ``"vertex_index"``.
            goal (NestedKey): goal observations ``[G, *obs]``. Defaults to ``"goal"``.
            goal_index (NestedKey): their vertex slots, int64 ``[G]``. Defaults to ``"goal_index"``.
        """

        observation: NestedKey = "observation"
        vertex_index: NestedKey = "vertex_index"
        goal: NestedKey = "goal"
        goal_index: NestedKey = "goal_index"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_value", "target_mean", "value_mean", "num_pairs"]
    value_network: DistanceValue
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    LOSS_FUNCTIONS = ("l1", "smooth_l1")

    def __init__(self, value_network: DistanceValue, neighbors: torch.Tensor, weights: torch.Tensor,
                 vertex_observations: torch.Tensor, *, target_update_interval: int = 50, loss_function: str = "l1",
                 chunk_size: int = 1024, reduction: str = "mean"):
        super().__init__()
        neighbors, weights = torch.as_tensor(neighbors, dtype=torch.int64), torch.as_tensor(weights)
        if neighbors.dim() != 2 or weights.shape != neighbors.shape:
            raise ValueError(f"neighbors and weights must be [N, K] of the same shape, got {tuple(neighbors.shape)} "
                             f"and {tuple(weights.shape)}")
        if vertex_observations.shape[0] != neighbors.shape[0]:
            raise ValueError(f"vertex_observations has {vertex_observations.shape[0]} rows, neighbors "
                             f"{neighbors.shape[0]}")
        if int(target_update_interval) < 1:
            raise ValueError(f"target_update_interval must be >= 1, got {target_update_interval}")
        if loss_function not in self.LOSS_FUNCTIONS:
            raise ValueError(f"unknown loss_function {loss_function!r}; expected one of {self.LOSS_FUNCTIONS}")
        self.register_buffer("neighbors", neighbors)
        self.register_buffer("weights", torch.where(neighbors >= 0, weights.float(), torch.inf))
        self.vertex_observations = vertex_observations
        self.target_update_interval, self.chunk_size = int(target_update_interval), int(chunk_size)
        self.loss_function = loss_function
        self.reduction = check_reduction(reduction)
        self._calls = 0
        self._table: torch.Tensor | None = None
        self.convert_to_functional(value_network, "value_network")

    @classmethod
    def from_graph(cls, value_network: DistanceValue, graph, observation_key: NestedKey = "observation",
                   **kwargs) -> "Plan2VecLoss":
        """The loss over the enabled edges of an :class:`~uvpn_rl.graph.EpisodicMemoryGraph` (every kind), with
        the vertices' stored ``observation_key``. Slots are the graph's (dead slots have no edge)."""
        src, dst, w, _ = graph.edge_list(include_disabled=False)
        n = graph.capacity
        counts = np.bincount(src.numpy(), minlength=n)
        K = max(int(counts.max(initial=0)), 1)
        nb = torch.full((n, K), -1, dtype=torch.int64)
        wt = torch.zeros(n, K, dtype=torch.float32)
        order = np.argsort(src.numpy(), kind="stable")
        s, d, ww = src.numpy()[order], dst.numpy()[order], w.numpy()[order]
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        col = np.arange(s.size) - start[s]
        nb[s, col] = torch.from_numpy(d)
        wt[s, col] = torch.from_numpy(ww.astype(np.float32))
        return cls(value_network, nb, wt, graph.vertex_data(observation_key), **kwargs)

    @property
    def in_keys(self):
        k = self.tensor_keys
        return [k.observation, k.vertex_index, k.goal, k.goal_index]

    @torch.no_grad()
    def refresh_target(self) -> None:
        """Recompute the target table ``phi'`` of every vertex from the online network (a hard update)."""
        x = self.vertex_observations
        with self.value_network_params.to_module(self.value_network):
            self._table = torch.cat([self.value_network.embed(x[i:i + self.chunk_size])
                                     for i in range(0, x.shape[0], self.chunk_size)])

    @torch.no_grad()
    def bootstrap_target(self, vertex_index: torch.Tensor, goal_index: torch.Tensor) -> torch.Tensor:
        """``T(u, g) = min_v w_uv + ||phi'(v) - phi'(g)||_p`` ``[B, G]`` (inf where ``u`` has no out-edge)."""
        if self._table is None:
            self.refresh_target()
        nb = self.neighbors[vertex_index]  # [B, K]
        w = self.weights[vertex_index]  # [B, K]
        zv = self._table[nb.clamp_min(0)]  # [B, K, D]
        zg = self._table[goal_index]  # [G, D]
        zg = zg.view(1, zg.shape[0], 1, -1)
        v_next = self.value_network.distance_from_embeddings(zv.unsqueeze(1), zg)  # [B, G, K], the value's own p
        return (w.unsqueeze(1) + v_next).min(-1).values

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        obs = get_key(tensordict, k.observation, "Plan2VecLoss")
        goal = get_key(tensordict, k.goal, "Plan2VecLoss")
        vi = get_key(tensordict, k.vertex_index, "Plan2VecLoss").reshape(-1).long()
        gi = get_key(tensordict, k.goal_index, "Plan2VecLoss").reshape(-1).long()
        if obs.shape[0] != vi.shape[0] or goal.shape[0] != gi.shape[0]:
            raise ValueError(f"{k.observation} has {obs.shape[0]} rows for {vi.shape[0]} {k.vertex_index}, "
                             f"{k.goal} {goal.shape[0]} rows for {gi.shape[0]} {k.goal_index}")
        if self._calls % self.target_update_interval == 0:
            self.refresh_target()
        self._calls += 1
        target = self.bootstrap_target(vi, gi)
        keep = torch.isfinite(target) & (vi.unsqueeze(1) != gi.unsqueeze(0))
        target = torch.where(keep, target, torch.zeros((), dtype=target.dtype))
        with self.value_network_params.to_module(self.value_network):
            zo = self.value_network.embed(obs)
            zg = self.value_network.embed(goal)
            value = self.value_network.distance_from_embeddings(zo.unsqueeze(1), zg.unsqueeze(0))  # [B, G]
        if self.loss_function == "l1":
            err = (value - target).abs()
        else:
            err = F.smooth_l1_loss(value, target, reduction="none")
        v, t = value.detach()[keep], target[keep]
        return TensorDict(loss_value=reduce(err, self.reduction, keep),
                          target_mean=t.mean() if t.numel() else torch.tensor(float("nan")),
                          value_mean=v.mean() if v.numel() else torch.tensor(float("nan")),
                          num_pairs=torch.tensor(int(keep.sum())))
