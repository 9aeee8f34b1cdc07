"""The value-learning comparison (paper 6.7, Fig. 8/9): which learned distance follows the maze's geodesic?

Protocol (paper 6.7): a small data set of transitions, ``num_pairs`` (400) pairs ``(o, o')`` sampled uniformly in
the maze (a uniform free position, a uniform random action, the observation before and after the move), or, with
``data="random_walk"``, the transitions of random-policy episodes collected through the package's collector
(:func:`uvpn_rl.collectors.make_collector`). Every method is trained on the same data, once on state and once on
pixel observations, then scored on fresh held-out pairs, uniform in the maze, against the exact geodesic oracle
(which is used for scoring only, never for training).

Methods (:data:`VALUE_METHODS`, selectable by name):

* ``uvpn_2d`` / ``uvpn_3d`` (the paper's pipeline): a local metric trained on the transitions with plan2vec's
  noise-contrastive objective (:class:`~uvpn_rl.objectives.LocalMetricLoss`, ``metric_objective="regression"``:
  one-step pairs regressed to 1, shuffled "noise" pairs pushed beyond 2; ``"contrastive"`` gives InfoNCE); an
  episodic memory graph over the data's observations with kNN metric edges (each vertex to its ``max_degree``
  nearest below ``r_max``, in units of the median one-step distance of the training pairs; state: 16 below 1, the
  paper's "threshold for local neighborhood"; pixels: 4 below 2, see :class:`ValueComparisonConfig`) plus the
  observed transitions as trajectory edges; the all-pairs shortest paths on that graph distilled into
  ``V = ||phi(o) - phi(g)||`` with a 2-D / 3-D latent (Eq. 1, :class:`~uvpn_rl.objectives.ValueDistillationLoss`,
  pairwise over a batch of vertices). Every network shares the trunk of paper 6.8: an MLP for states, the small conv
  (or ResNet-18) with CoordConv input channels for pixels.
* ``plan2vec``: the same local metric and graph; ``V`` (2-D latent) learned by one-step bootstrapping over the graph
  edges with a target network (:class:`~uvpn_rl.objectives.Plan2VecLoss`).
* ``vae``: a VAE with a 2-D latent trained on the observations; distance between posterior means.
* ``sptm``: SPTM's reachability network trained on the one-step pairs; its distance is the classifier's raw
  output ``1 - p(reachable)`` (what the paper's Fig. 8 plots; no graph search over it).
* ``nce``: a 2-D noise-contrastive (InfoNCE) embedding of the transitions; distance in the embedding.

Scores per method and observation kind (held-out pairs, geodesic in steps of ``step_size``): ``pearson_r``,
``spearman``; ``slope``, the least-squares slope of the prediction against the geodesic after scaling the prediction
by its median ratio ``geodesic / prediction`` on held-out *local* pairs (geodesic under two moves), so that methods
with arbitrary units compare; ``underestimated``, the share of held-out pairs whose scaled prediction is below
0.9 x the geodesic.

    from uvpn_rl.experiments.value_comparison import ValueComparisonConfig, run_value_comparison
    summary = run_value_comparison(ValueComparisonConfig(obs_kinds=("state",)), out_dir="results/value")
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tensordict import TensorDict
from torch import nn

from .._config import Choice, as_config, check
from .._stats import pearson
from ..envs.factory import EnvConfig, EnvFactory
from ..envs.maze import MazeEnv
from ..graph import EpisodicMemoryGraph
from ..modules import VAE, AddCoords, DistanceValue, LocalMetric, ReachabilityNetwork, make_decoder, make_encoder
from ..objectives import (LocalMetricLoss, NCELoss, Plan2VecLoss, SPTMReachabilityLoss, VAELoss,
                          ValueDistillationLoss)

__all__ = ["DataKind", "Budget", "ValueComparisonConfig", "ValueMethod", "Fitted", "VALUE_METHODS", "OBS_KINDS",
           "PIXEL_ENCODERS",
           "collect_transitions", "score", "fit", "run_value_comparison", "QUICK"]

OBS_KINDS = ("state", "pixels")
PIXEL_ENCODERS = ("conv", "keypoints", "resnet18")  # the pixel trunk every method shares (``encoder``)
#: observation key per observation kind (the maze's ``obs_mode="both"`` renders both)
OBS_KEYS = {"state": "observation", "pixels": "pixels"}


class DataKind(Choice):
    """Where the training transitions come from (``data``)."""

    uniform = "uniform"  # paper 6.7: uniform free positions, one random action each
    random_walk = "random_walk"  # random-policy episodes through the package's collector (an online run's data)


@dataclass
class Budget:
    """Per observation kind: the optimisation budget of every network and the UVPN / plan2vec graph's edges."""

    steps: int = 2000  # gradient steps per network
    batch: int = 256  # transitions per step (metric, SPTM, NCE) or vertices per step (value, plan2vec, VAE)
    lr: float = 1e-3  # Adam learning rate
    r_max: float = 1.0  # graph: metric edges below this many median one-step distances (paper 6.7: 1)
    max_degree: int = 16  # graph: metric out-edges per vertex (its nearest within r_max)

    def __post_init__(self) -> None:
        check(self.steps >= 1, f"steps must be >= 1, got {self.steps}")
        check(self.batch >= 2, f"batch must be >= 2, got {self.batch}")
        check(self.lr > 0, f"lr must be > 0, got {self.lr}")
        check(self.r_max > 0 and self.max_degree >= 1, f"r_max must be > 0 and max_degree >= 1, got {self.r_max}, "
              f"{self.max_degree}")


@dataclass
class ValueComparisonConfig:
    """The comparison (``scripts/value_comparison.py``); the defaults are the full run."""

    layout: Any = "c_maze"  # maze layout (name, YAML path or mapping)
    obs_kinds: tuple = OBS_KINDS  # observation kinds to run: state, pixels
    methods: tuple = ("uvpn_2d", "uvpn_3d", "vae", "sptm", "nce", "plan2vec")  # names in VALUE_METHODS
    data: DataKind = DataKind.uniform  # uniform (paper 6.7) | random_walk
    num_pairs: int = 400  # training transitions
    walk_envs: int = 8  # random_walk: parallel episodes (each num_pairs / walk_envs steps long)
    eval_pairs: int = 2000  # held-out uniform pairs scored against the geodesic
    local_pairs: int = 500  # held-out local pairs (geodesic under two moves) for the calibration scale
    step_size: float = 0.1  # length of one move; geodesics are reported in these steps
    encoder: str = "keypoints"  # pixel encoder: keypoints | conv | resnet18 (state observations use an MLP). The
    #   keypoint net places the robot (spatial-softmax x, y): distilled from the exact geodesic between the 800
    #   training frames (no graph), the pixel V reached r 0.996 on held-out pairs with it, 0.965 with the conv net
    coord_conv: bool = True  # conv encoder: CoordConv input channels (paper 6.8; resnet18 always has them)
    hidden: int = 256  # MLP width (state)
    metric_objective: str = "regression"  # local metric: regression (plan2vec's NCE objective) | contrastive
    metric_restarts: int = 5  # local metrics trained from fresh initialisations; the graph kept is the one whose
    #   shortest paths are longest on average (in one-step units), since an edge across a wall only shortens them.
    #   The initialisation decides much of the pixel graph: three on seed 1's data gave graph r 0.701 / 0.539 /
    #   0.983 (mean path 10.8 / 10.1 / 14.3 steps), on four_rooms 0.749 / 0.689 / 0.989 (13.0 / 12.8 / 16.0).
    #   Pixel uvpn_3d r with 1 / 3 / 5: seed 1 0.964 / 0.979 / 0.986, four_rooms 0.745 / 0.740 / 0.946; an S-maze
    #   of two walls (no file of ours) 0.798 with 5 (none of the five graphs was clean). --quick: 1
    metric_dim: int = 4  # local-metric embedding size: a low one must bend its map around a wall to keep both
    #   sides apart. Pixels (keypoints, the graph below, one torch seed): teacher r 0.974 and no edge across the
    #   wall at 4 (2: 0.963, none), 0.660 and 14 crossing edges at 32; two more seeds at 4: 0.992 / 0.987, none.
    #   State: UVPN r 0.986 - 0.989 at 4 and at 32 (data seeds 0 / 1)
    feature_dim: int = 64  # SPTM encoder features
    plan2vec_target_interval: int = 50  # plan2vec: steps between target-network refreshes
    vae_beta: float = 1.0  # VAE: weight of the KL term
    state: Budget = field(default_factory=lambda: Budget(steps=2000, batch=256))
    # Pixels: the learned metric is noisier than the state's (pairs 0.5 - 1 move apart at 0.50 - 1.11, 10 - 90 %),
    # so with the paper's threshold of 1 the graph thins out (teacher r 0.91 with 16 within 1); each image is linked
    # to its 8 nearest within 1.2 (keypoint metric at metric_dim 4, c_maze, torch seeds 1 / 2 / 3: teacher r 0.974 /
    # 0.992 / 0.987, no edge across the wall; 4 within 2: 0.965 / 0.982 / 0.973, 0 / 1 / 1 crossing edges). State
    # keeps the paper's threshold: wider, edges cross the wall there.
    pixels: Budget = field(default_factory=lambda: Budget(steps=1500, batch=64, r_max=1.2, max_degree=8))
    grid: int = 24  # Fig. 9: positions per side of the colour-coded grid
    seed: int = 0
    threads: int = 1  # torch threads (0: torch default). One: on a shared 2-core machine, intra-op threads
    #                   spin against other jobs (measured 6-10x slower with 2 threads under load)

    def __post_init__(self) -> None:
        self.data = DataKind.parse(self.data, "data")
        self.obs_kinds = tuple(self.obs_kinds)
        self.methods = tuple(self.methods)
        for o in self.obs_kinds:
            check(o in OBS_KINDS, f"unknown obs kind {o!r}; expected some of {OBS_KINDS}")
        for m in self.methods:
            check(m in VALUE_METHODS, f"unknown method {m!r}; expected some of {tuple(VALUE_METHODS)}")
        check(self.num_pairs >= 8, f"num_pairs must be >= 8, got {self.num_pairs}")
        check(self.walk_envs >= 1 and self.num_pairs % self.walk_envs == 0,
              f"num_pairs ({self.num_pairs}) must be a multiple of walk_envs ({self.walk_envs})")
        check(self.eval_pairs >= 10 and self.local_pairs >= 10, "eval_pairs and local_pairs must be >= 10")
        check(self.metric_objective in LocalMetricLoss.OBJECTIVES,
              f"metric_objective must be one of {LocalMetricLoss.OBJECTIVES}, got {self.metric_objective!r}")
        check(self.encoder in PIXEL_ENCODERS, f"encoder must be one of {PIXEL_ENCODERS}, got {self.encoder!r}")
        check(self.metric_restarts >= 1, f"metric_restarts must be >= 1, got {self.metric_restarts}")


#: ``--quick``: the same protocol with fewer gradient steps (a smaller pixel batch, one local metric).
QUICK = {"state": {"steps": 400}, "pixels": {"steps": 150, "batch": 48}, "metric_restarts": 1}


# ------------------------------------------------------------------------------------------------------- data
def _env(cfg: ValueComparisonConfig, n: int, seed: int) -> MazeEnv:
    return MazeEnv(cfg.layout, batch_size=[n], obs_mode="both", step_size=cfg.step_size, seed=seed)


def collect_transitions(cfg: ValueComparisonConfig, seed: int) -> TensorDict:
    """``cfg.num_pairs`` transitions ``[n]`` with ``position``, ``observation``, ``pixels``, ``action`` and the
    same under ``"next"``: uniform (paper 6.7) or from random-policy episodes (a TorchRL collector)."""
    n = cfg.num_pairs
    if cfg.data == DataKind.uniform:
        env = _env(cfg, n, seed)
        gen = torch.Generator().manual_seed(seed)
        start = env.sample_free(n, generator=gen)
        td = env.reset(TensorDict(position=start, goal_position=env.sample_free(n, generator=gen), batch_size=[n]))
        td["action"] = torch.randint(env.num_directions, (n,), generator=gen)
        td = env.step(td)
    else:
        from ..collectors import CollectorConfig, make_collector, shutdown

        steps = n // cfg.walk_envs
        env_cfg = EnvConfig(layout=cfg.layout, obs_mode="both", num_envs=cfg.walk_envs, max_steps=steps,
                            step_size=cfg.step_size, seed=seed)
        collector = make_collector(CollectorConfig(kind="single", frames_per_batch=n, total_frames=n, seed=seed),
                                   EnvFactory(env_cfg), policy=None)
        try:
            td = next(iter(collector)).reshape(-1)
        finally:
            shutdown(collector)
    keys = ["position", "observation", "pixels"]
    out = TensorDict({k: td[k] for k in keys}, batch_size=[n])
    out["action"] = td["action"]
    out["next"] = TensorDict({k: td["next", k] for k in keys}, batch_size=[n])
    return out


def _vertices(data: TensorDict) -> tuple[TensorDict, torch.Tensor, torch.Tensor]:
    """The distinct observations of the transitions (identical positions give identical observations) and the
    vertex of each transition's two ends."""
    both = torch.cat([data.exclude("next", "action"), data["next"]])
    pos, inverse = torch.unique(both["position"], dim=0, return_inverse=True)
    first = torch.full((pos.shape[0],), both.shape[0], dtype=torch.int64).scatter_reduce(
        0, inverse, torch.arange(both.shape[0]), "amin")
    n = data.shape[0]
    return both[first], inverse[:n], inverse[n:]


def _heldout(cfg: ValueComparisonConfig, env: MazeEnv, seed: int) -> dict:
    """Uniform held-out pairs and local pairs (geodesic under two moves), with their geodesic in steps."""
    gen = torch.Generator().manual_seed(seed)
    oracle = env.geodesic_oracle()
    p, q = env.sample_free(cfg.eval_pairs, generator=gen), env.sample_free(cfg.eval_pairs, generator=gen)
    geo = oracle.distance(p.double().numpy(), q.double().numpy()) / cfg.step_size
    ok = np.isfinite(geo)
    p, q, geo = p[torch.from_numpy(ok)], q[torch.from_numpy(ok)], geo[ok]
    lp, lq, lgeo = [], [], []
    got = 0
    while got < cfg.local_pairs:
        a = env.sample_free(4 * cfg.local_pairs, generator=gen)
        r = 2 * cfg.step_size * torch.rand(a.shape[0], generator=gen).sqrt()
        th = 2 * math.pi * torch.rand(a.shape[0], generator=gen)
        b = a + torch.stack([r * th.cos(), r * th.sin()], -1)
        free = env.in_free_space(b)
        a, b = a[free], b[free]
        g = oracle.distance(a.double().numpy(), b.double().numpy()) / cfg.step_size
        keep = np.isfinite(g) & (g < 2.0) & (g > 0)
        lp.append(a[torch.from_numpy(keep)]), lq.append(b[torch.from_numpy(keep)]), lgeo.append(g[keep])
        got += int(keep.sum())
    k = cfg.local_pairs
    return {"p": p, "q": q, "geo": geo, "lp": torch.cat(lp)[:k], "lq": torch.cat(lq)[:k],
            "lgeo": np.concatenate(lgeo)[:k]}


def _observe(env: MazeEnv, obs: str, points: torch.Tensor) -> torch.Tensor:
    return env.render_points(points) if obs == "pixels" else points.float()


# ---------------------------------------------------------------------------------------------------- scores
def score(pred: np.ndarray, geo: np.ndarray, pred_local: np.ndarray, geo_local: np.ndarray) -> dict:
    """``pearson_r``, ``spearman``, ``slope``, ``underestimated`` and ``scale`` of predictions ``pred`` against
    geodesics ``geo`` (see the module doc; ``scale`` is the median ``geo_local / pred_local`` over local pairs
    with a positive prediction)."""
    from scipy.stats import spearmanr

    pred, geo = np.asarray(pred, np.float64), np.asarray(geo, np.float64)
    pl, gl = np.asarray(pred_local, np.float64), np.asarray(geo_local, np.float64)
    pos = pl > 1e-12
    scale = float(np.median(gl[pos] / pl[pos])) if pos.any() else float("nan")
    scaled = scale * pred
    ok = np.isfinite(scaled)
    slope = float(np.polyfit(geo[ok], scaled[ok], 1)[0]) if ok.sum() > 2 and np.std(scaled[ok]) > 0 else float("nan")
    rho = spearmanr(pred, geo).statistic if np.std(pred) > 0 else float("nan")
    return {"pearson_r": pearson(pred, geo), "spearman": float(rho), "slope": slope,
            "underestimated": float(np.mean(scaled < 0.9 * geo)) if np.isfinite(scale) else float("nan"),
            "scale": scale}


# ------------------------------------------------------------------------------------------------- training
def fit(loss: nn.Module, batch: Callable[[], TensorDict], steps: int, lr: float) -> list[float]:
    """``steps`` Adam steps on the sum of ``loss``'s ``loss_*`` entries over batches from ``batch()``; returns the
    summed loss of every step."""
    params = [p for p in loss.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=lr)
    history = []
    for _ in range(steps):
        out = loss(batch())
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        opt.zero_grad()
        total.backward()
        opt.step()
        history.append(float(total.detach()))
    return history


@dataclass
class Fitted:
    """A trained method: ``distance(a, b) -> [B]``, ``embed(x) -> [B, D]`` (its latent, drawn in Fig. 9),
    ``latent`` (what ``embed`` gives, for the figure), the loss curves and extra figures."""

    distance: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    embed: Callable[[torch.Tensor], torch.Tensor]
    latent: str
    history: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)


class CoordConvEncoder(nn.Module):
    """CoordConv input (Liu et al. 2018, :class:`~uvpn_rl.modules.AddCoords`) in front of an image encoder built
    for ``C + 2`` channels: ``[*B, C, H, W]`` uint8 (or float in [0, 1]) ``-> [*B, out_dim]``."""

    def __init__(self, encoder: nn.Module):
        super().__init__()
        self.coords, self.encoder = AddCoords(), encoder
        self.out_dim = getattr(encoder, "out_dim", None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-3]
        x = x.reshape(-1, *x.shape[-3:])
        x = x.float().div_(255.0) if x.dtype == torch.uint8 else x
        y = self.encoder(self.coords(x))
        return y.reshape(*lead, y.shape[-1])


class Context:
    """What every method is trained from for one observation kind: the transitions, their distinct observations
    (the graph's vertices), the encoders' kind, the budget; and the UVPN / plan2vec graph, built once."""

    def __init__(self, cfg: ValueComparisonConfig, obs: str, data: TensorDict, walls: torch.Tensor):
        self.cfg, self.obs, self.key = cfg, obs, OBS_KEYS[obs]
        self.budget: Budget = cfg.pixels if obs == "pixels" else cfg.state
        self.kind = cfg.encoder if obs == "pixels" else "mlp"
        self.obs_shape = tuple(data[self.key].shape[1:])
        self.data, self.walls = data, walls
        self.vertices, self.src, self.dst = _vertices(data)
        self.x = self.vertices[self.key]  # [N, *obs]
        self._graph = None

    def encoder(self, out_dim: int) -> nn.Module:
        """The trunk every method shares (paper 6.8: a Siamese trunk with a coordinate convolution on the input)."""
        if self.kind == "mlp":
            return make_encoder("mlp", self.obs_shape, out_dim, hidden=(self.cfg.hidden, self.cfg.hidden))
        if self.kind == "conv" and self.cfg.coord_conv:
            c, h, w = self.obs_shape
            return CoordConvEncoder(make_encoder("conv", (c + 2, h, w), out_dim))
        return make_encoder(self.kind, self.obs_shape, out_dim)  # resnet18: CoordConv built in; keypoints: x, y

    def decoder(self, latent_dim: int) -> nn.Module:
        kw = {"hidden": (self.cfg.hidden, self.cfg.hidden)} if self.kind == "mlp" else {}
        return make_decoder(self.kind, self.obs_shape, latent_dim, **kw)

    def transitions(self) -> TensorDict:
        i = torch.randint(self.data.shape[0], (min(self.budget.batch, self.data.shape[0]),))
        return TensorDict({"observation": self.data[self.key][i],
                           ("next", "observation"): self.data["next", self.key][i]},
                          batch_size=[i.numel()])

    def vertex_batch(self) -> torch.Tensor:
        return torch.randperm(self.x.shape[0])[: self.budget.batch]

    def graph(self) -> dict:
        """The local metric, the episodic memory graph over the vertices and its all-pairs shortest paths (in
        median one-step distances), built on first use."""
        if self._graph is None:
            self._graph = _build_graph(self)
        return self._graph


@torch.no_grad()
def _embed_all(fn, x: torch.Tensor, chunk: int = 512) -> torch.Tensor:
    return torch.cat([fn(x[i:i + chunk]) for i in range(0, x.shape[0], chunk)])


def _build_graph(ctx: Context) -> dict:
    """:func:`_build_graph_once` ``metric_restarts`` times; keeps the graph with the longest mean shortest path over
    the vertex pairs every candidate connects (edges across walls only shorten paths; lengths are in one-step
    units, so candidates compare)."""
    t0 = time.perf_counter()
    cands = [_build_graph_once(ctx) for _ in range(ctx.cfg.metric_restarts)]
    both = ~torch.eye(cands[0]["dist"].shape[0], dtype=torch.bool)
    for c in cands:
        both &= torch.isfinite(c["dist"])
    means = [float(c["dist"][both].mean()) if both.any() else float("nan") for c in cands]
    best = cands[int(np.nanargmax(means))] if np.isfinite(means).any() else cands[0]
    best["info"].update(metric_restarts=len(cands), graph_mean_path=max(means) if np.isfinite(means).any()
                        else float("nan"), metric_time_s=time.perf_counter() - t0)
    return best


def _build_graph_once(ctx: Context) -> dict:
    from ..envs.geodesic import wall_crossing_share

    cfg, b = ctx.cfg, ctx.budget
    metric = LocalMetric(ctx.encoder(cfg.metric_dim))
    loss = LocalMetricLoss(metric, objective=cfg.metric_objective, failure_coef=0.0)
    t0 = time.perf_counter()
    hist = fit(loss, ctx.transitions, b.steps, b.lr)
    metric.eval()
    z = _embed_all(metric.embed, ctx.x)
    d_pos = metric.distance_from_embeddings(z[ctx.src], z[ctx.dst])
    unit = float(d_pos[ctx.src != ctx.dst].median())  # one step; ~1 for the regression objective
    z = z / unit
    n = ctx.x.shape[0]
    graph = EpisodicMemoryGraph(n, max_degree=b.max_degree, trajectory_degree=2, r_max=b.r_max,
                                trajectory_edges=False)
    graph.bulk_load(TensorDict({"observation": ctx.x, "embedding": z.float(),
                                "position": ctx.vertices["position"]}, batch_size=[n]))
    move = ctx.src != ctx.dst
    s, d = ctx.src[move], ctx.dst[move]
    graph.add_edges(s, d, (z[s] - z[d]).norm(dim=-1).double(), kind="trajectory")
    dist, _, _ = graph.shortest_lengths_from(torch.arange(n))
    dist = torch.from_numpy(dist).float()
    share, count = wall_crossing_share(graph, ctx.walls)
    return {"metric": metric, "graph": graph, "dist": dist, "metric_history": hist,
            "info": {"graph_wall_crossing_edges": share, "graph_metric_edges": count,
                     "graph_reachable_pairs": float(torch.isfinite(dist).float().mean()),
                     "metric_unit": unit, "metric_time_s": time.perf_counter() - t0}}


def _value_fitted(value: DistanceValue, latent: str, history: dict, info: dict | None = None) -> Fitted:
    value.eval()
    return Fitted(distance=value.distance, embed=value.embed, latent=latent, history=history, info=info or {})


def _fit_uvpn(latent_dim: int) -> Callable[[Context], Fitted]:
    def fit_uvpn(ctx: Context) -> Fitted:
        g = ctx.graph()
        value = DistanceValue(ctx.encoder(latent_dim))
        loss = ValueDistillationLoss(value, pairwise=True)
        loss.set_keys(mask="mask")
        dist = g["dist"]

        def batch():
            i = ctx.vertex_batch()
            t = dist[i][:, i]
            mask = torch.isfinite(t) & ~torch.eye(i.numel(), dtype=torch.bool)
            return TensorDict(observation=ctx.x[i], goal=ctx.x[i], target_length=t, mask=mask, batch_size=[])

        hist = fit(loss, batch, ctx.budget.steps, ctx.budget.lr)
        return _value_fitted(value, f"phi ({latent_dim}-D)", {"metric": g["metric_history"], "value": hist},
                             g["info"])

    return fit_uvpn


def _fit_plan2vec(ctx: Context) -> Fitted:
    g = ctx.graph()
    value = DistanceValue(ctx.encoder(2))
    loss = Plan2VecLoss.from_graph(value, g["graph"], "observation",
                                   target_update_interval=ctx.cfg.plan2vec_target_interval)

    def batch():
        i = ctx.vertex_batch()
        return TensorDict(observation=ctx.x[i], vertex_index=i, goal=ctx.x[i], goal_index=i, batch_size=[])

    hist = fit(loss, batch, ctx.budget.steps, ctx.budget.lr)
    return _value_fitted(value, "phi (2-D)", {"metric": g["metric_history"], "value": hist}, g["info"])


def _fit_vae(ctx: Context) -> Fitted:
    vae = VAE(ctx.encoder(4), ctx.decoder(2), latent_dim=2)
    loss = VAELoss(vae, likelihood="bernoulli" if ctx.obs == "pixels" else "gaussian", beta=ctx.cfg.vae_beta,
                   obs_std=ctx.cfg.step_size)

    def batch():
        return TensorDict(observation=ctx.x[ctx.vertex_batch()], batch_size=[])

    hist = fit(loss, batch, ctx.budget.steps, ctx.budget.lr)
    vae.eval()
    return Fitted(distance=vae.distance, embed=vae.embed, latent="posterior mean (2-D)", history={"elbo": hist})


def _fit_sptm(ctx: Context) -> Fitted:
    net = ReachabilityNetwork(ctx.encoder(ctx.cfg.feature_dim), feature_dim=ctx.cfg.feature_dim)
    hist = fit(SPTMReachabilityLoss(net), ctx.transitions, ctx.budget.steps, ctx.budget.lr)
    net.eval()
    return Fitted(distance=net.distance, embed=net.embed, latent=f"encoder features ({ctx.cfg.feature_dim}-D, PCA)",
                  history={"reachability": hist})


def _fit_nce(ctx: Context) -> Fitted:
    emb = LocalMetric(ctx.encoder(2))
    hist = fit(NCELoss(emb), ctx.transitions, ctx.budget.steps, ctx.budget.lr)
    emb.eval()
    return Fitted(distance=emb.distance, embed=emb.embed, latent="embedding (2-D)", history={"nce": hist})


@dataclass(frozen=True)
class ValueMethod:
    """One method of the comparison: its name, what it is, and how it is trained from a :class:`Context`."""

    name: str
    description: str
    fit: Callable[[Context], Fitted]


#: The methods of the comparison by name (paper 6.7, Fig. 8/9).
VALUE_METHODS: dict[str, ValueMethod] = {m.name: m for m in (
    ValueMethod("uvpn_2d", "UVPN: graph shortest paths over a learned local metric distilled into a 2-D phi (Eq. 1)",
                _fit_uvpn(2)),
    ValueMethod("uvpn_3d", "UVPN with a 3-D latent", _fit_uvpn(3)),
    ValueMethod("vae", "VAE (2-D latent): distance between posterior means", _fit_vae),
    ValueMethod("sptm", "SPTM reachability network: 1 - p(reachable in one step)", _fit_sptm),
    ValueMethod("nce", "noise-contrastive (InfoNCE) 2-D embedding: distance in the embedding", _fit_nce),
    ValueMethod("plan2vec", "plan2vec: 2-D phi learned by one-step bootstrapping over the same graph's edges",
                _fit_plan2vec),
)}


# ------------------------------------------------------------------------------------------------------- run
@torch.no_grad()
def _predict(fitted: Fitted, a: torch.Tensor, b: torch.Tensor, chunk: int = 500) -> np.ndarray:
    return torch.cat([fitted.distance(a[i:i + chunk], b[i:i + chunk]) for i in range(0, a.shape[0], chunk)]
                     ).double().numpy()


def _grid(env: MazeEnv, n: int) -> torch.Tensor:
    s = env.size * (1 - 1.0 / n)
    xs = torch.linspace(-s, s, n)
    pts = torch.stack(torch.meshgrid(xs, xs, indexing="xy"), -1).reshape(-1, 2)
    return pts[env.in_free_space(pts)]


def run_value_comparison(cfg: Any = None, out_dir: str | Path | None = None, progress: bool = True) -> dict:
    """Runs the comparison; returns the flat summary (also written to ``out_dir/value_comparison.json`` with the
    figures ``fig8_<obs>.png`` and ``fig9_<obs>.png``)."""
    cfg = as_config(cfg, ValueComparisonConfig)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    t_start = time.perf_counter()
    say = print if progress else (lambda *a, **k: None)
    data = collect_transitions(cfg, cfg.seed)
    env = _env(cfg, 1, cfg.seed + 1)
    held = _heldout(cfg, env, cfg.seed + 2)
    grid = _grid(env, cfg.grid)
    summary: dict = {"layout": env.layout.name, "data": str(cfg.data), "num_pairs": cfg.num_pairs,
                     "eval_pairs": int(held["geo"].size), "encoder": cfg.encoder,
                     "metric_objective": cfg.metric_objective}
    plots: dict = {}
    for obs in cfg.obs_kinds:
        t_obs = time.perf_counter()
        ctx = Context(cfg, obs, data, env.walls)
        a, b = _observe(env, obs, held["p"]), _observe(env, obs, held["q"])
        la, lb = _observe(env, obs, held["lp"]), _observe(env, obs, held["lq"])
        xg = _observe(env, obs, grid)
        results = {}
        for k, name in enumerate(cfg.methods):
            torch.manual_seed(cfg.seed * 1000 + k)
            t0 = time.perf_counter()
            fitted = VALUE_METHODS[name].fit(ctx)
            pred, pred_local = _predict(fitted, a, b), _predict(fitted, la, lb)
            s = score(pred, held["geo"], pred_local, held["lgeo"])
            dt = time.perf_counter() - t0
            for key in ("pearson_r", "spearman", "slope", "underestimated", "scale"):
                summary[f"{key}_{name}_{obs}"] = s[key]
            summary[f"time_{name}_{obs}_s"] = dt
            results[name] = {"pred": pred * s["scale"], "score": s, "latent": fitted.latent,
                             "embedding": _embed_all(fitted.embed, xg).double().numpy(),
                             "history": fitted.history}
            for key, v in fitted.info.items():
                summary.setdefault(f"{key}_{obs}", v)
            say(f"[{obs}] {name:9s} r={s['pearson_r']:.3f} rho={s['spearman']:.3f} slope={s['slope']:.3f} "
                f"under={s['underestimated']:.3f} ({dt:.0f} s)", flush=True)
        if ctx._graph is not None:
            summary[f"graph_pearson_r_{obs}"] = _graph_teacher_r(ctx, env, cfg)
        summary[f"time_{obs}_s"] = time.perf_counter() - t_obs
        plots[obs] = results
    summary["wall_time_s"] = time.perf_counter() - t_start
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        from .value_plots import plot_fig8, plot_fig9

        for obs, results in plots.items():
            plot_fig8(results, held["geo"], out / f"fig8_{obs}.png", title=f"{summary['layout']}, {obs}")
            plot_fig9(results, env, grid, out / f"fig9_{obs}.png", title=f"{summary['layout']}, {obs}")
        (out / "value_comparison.json").write_text(json.dumps(summary, indent=2))
    return summary


def _graph_teacher_r(ctx: Context, env: MazeEnv, cfg: ValueComparisonConfig, n: int = 5000) -> float:
    """Pearson r of the graph's shortest-path lengths (UVPN's targets) against the geodesic, over random reachable
    vertex pairs: how good the teacher is."""
    dist = ctx.graph()["dist"]
    gen = torch.Generator().manual_seed(cfg.seed + 3)
    i, j = torch.randint(dist.shape[0], (2, n), generator=gen)
    t = dist[i, j]
    ok = torch.isfinite(t) & (i != j)
    pos = ctx.vertices["position"]
    geo = env.geodesic_oracle().distance(pos[i[ok]].double().numpy(), pos[j[ok]].double().numpy())
    return pearson(t[ok].numpy(), geo)


def config_from_args(quick: bool = False, **overrides) -> ValueComparisonConfig:
    """The config of the CLI: the defaults, ``QUICK`` budgets with ``quick``, then ``overrides`` (``None`` values
    are skipped)."""
    data: dict = {}
    if quick:
        data.update(QUICK)
    data.update({k: v for k, v in overrides.items() if v is not None})
    return as_config(data, ValueComparisonConfig)
