"""The parts of a think-act-learn run and their factories, each taking its slice of the config.

    parts = make_parts(load_config({...}))      # or build each part yourself:
    spec = make_env_spec(cfg.env)
    nets = make_networks(cfg.algo, spec)
    memory = make_memory(cfg.graph, cfg.replay, spec, num_masks=..., batch_size=cfg.algo.batch_size,
                         run_dir=cfg.run_dir)
    losses = make_losses(cfg.algo, nets, spec, memory)            # the method's name -> LossEntry (trainers.methods)
    policy, collect_policy = make_policies(cfg.algo, cfg.planner, nets, spec, memory.graph)
    planner = make_planner(cfg.planner, memory.graph, nets.metric, value=nets.value, ...)

The trainer (:class:`~uvpn_rl.trainers.UVPNTrainer`) is a loop over these parts; evaluation and the experiments
are functions of them (:func:`~uvpn_rl.trainers.evaluation.evaluate`,
:func:`~uvpn_rl.experiments.adaptation.run_adaptation`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from ..envs.factory import ObsMode, make_env
from ..modules import (AdvantageHead, DistanceValue, EnsembleEncoder, GoalPolicy, InverseModel, LatentModel,
                       LocalMetric, PairEncoder, PairFusion, make_encoder, resolve_encoder, resolve_pair_fusion)
from ..planners import (FollowerFactory, GoalReachingPolicy, GraphMirror, GraphPlanner, PlanCollectionPolicy,
                        PlanFollowingPolicy)
from ..planners import make_plan_following as _make_plan_following
from ..planners import make_planner as _make_planner
from .config import LowLevel, ModelSpace, TrainConfig
from .memory import Memory
from .methods import LossEntry, Method, get_method

__all__ = ["EnvSpec", "Networks", "LossEntry", "Parts", "make_env_spec", "make_networks", "make_memory",
           "make_losses", "make_policies", "make_logger", "make_parts"]


# ----------------------------------------------------------------------------------------------- environment
@dataclass(frozen=True)
class EnvSpec:
    """What the networks and memory need to know of the environment."""

    obs_key: str
    goal_key: str
    obs_shape: tuple
    obs_dtype: torch.dtype
    num_actions: int
    step_size: float
    pixels: bool

    @property
    def next_obs_key(self) -> tuple:
        return ("next", self.obs_key)


def make_env_spec(env_cfg) -> EnvSpec:
    """Probe one env built from the ``env`` slice for its keys, shapes and action count."""
    probe = make_env(env_cfg)
    pixels = env_cfg.obs_mode == ObsMode.pixels
    obs_key, goal_key = ("pixels", "goal_pixels") if pixels else ("observation", "goal")
    spec = EnvSpec(obs_key=obs_key, goal_key=goal_key,
                   obs_shape=tuple(probe.observation_spec[obs_key].shape[len(probe.batch_size):]),
                   obs_dtype=probe.observation_spec[obs_key].dtype,
                   num_actions=int(probe.action_spec.space.n), step_size=float(getattr(probe, "step_size", 1.0)),
                   pixels=pixels)
    probe.close()
    return spec


# ---------------------------------------------------------------------------------------------------- model
class Networks(nn.Module):
    """The five networks of UVPN: local metric, value, advantage head, inverse model, GRED goal policy; and, where
    configured (``algo.model_steps > 0``), the latent model in the value's embedding (``model``, else ``None``)."""

    def __init__(self, metric: LocalMetric, value: DistanceValue, advantage: AdvantageHead, inverse: InverseModel,
                 goal_policy: GoalPolicy, model: LatentModel | None = None) -> None:
        super().__init__()
        self.metric, self.value, self.advantage, self.inverse, self.goal_policy = (
            metric, value, advantage, inverse, goal_policy)
        self.model = model

    def low_level(self, low_level) -> nn.Module:
        """The plan follower's waypoint -> action network for ``planner.low_level``."""
        low_level = LowLevel.parse(low_level, "planner.low_level")
        nets = {LowLevel.inverse: self.inverse, LowLevel.advantage: self.advantage, LowLevel.model: self.model}
        net = nets[low_level]
        if net is None:
            raise ValueError(f"planner.low_level={low_level.value!r} needs the latent model, which is built only with "
                             f"algo.model_steps > 0")
        return net


def make_networks(algo_cfg, spec: EnvSpec) -> Networks:
    """Networks from the ``algo`` slice; the encoder is ``algo.encoder`` (``auto``: MLP for state observations,
    the small conv net for pixels). An encoder that does not fit the observations raises, naming the key. The
    two-input heads follow ``algo.pair_fusion`` (``auto``: one conv over the stacked pair with the small conv net,
    Siamese otherwise)."""
    a = algo_cfg
    kind = resolve_encoder(a.encoder, spec.obs_shape, "algo.encoder")
    kwargs = {"mlp": {"hidden": (a.hidden, a.hidden)},
              "conv": {"downsample": a.conv_downsample, "coord_conv": a.coord_conv},
              "keypoints": {"downsample": a.conv_downsample}}.get(kind, {})

    def enc(out: int) -> nn.Module:
        return make_encoder(kind, spec.obs_shape, out, **kwargs)

    # two-input heads: auto fuses the pair early with the conv / keypoint encoders (pixels), Siamese otherwise
    fusion = resolve_pair_fusion(a.pair_fusion, spec.obs_shape, "algo.pair_fusion", encoder=kind)

    def pair_enc() -> nn.Module:
        if fusion == PairFusion.late:
            return enc(a.feature_dim)
        return PairEncoder(spec.obs_shape, a.feature_dim, hidden=(a.hidden,), downsample=a.conv_downsample)

    o, g, nxt = spec.obs_key, spec.goal_key, spec.next_obs_key
    n = spec.num_actions
    heads = dict(feature_dim=a.feature_dim, fusion=fusion)
    metric_enc = enc(a.metric_dim) if a.metric_ensemble == 1 else EnsembleEncoder(
        [enc(a.metric_dim) for _ in range(a.metric_ensemble)])
    metric = LocalMetric(metric_enc, observation_key=o, other_key=nxt)
    value = DistanceValue(enc(a.latent_dim), p=a.latent_p, observation_key=o, goal_key=g)
    advantage = AdvantageHead(pair_enc(), n, observation_key=o, goal_key=g, **heads)
    inverse = InverseModel(pair_enc(), n, observation_key=o, next_observation_key=nxt, **heads)
    goal_policy = GoalPolicy(pair_enc(), n, observation_key=o, goal_key=g, **heads)
    model = None  # built last, so that the other networks' initialisations do not depend on it
    if a.model_steps > 0:  # in V's embedding or the local metric's (algo.model_space)
        space, dim = (metric, metric_enc.out_dim) if a.model_space == ModelSpace.metric else (value, a.latent_dim)
        model = LatentModel(space, n, dim, hidden=(a.hidden, a.hidden), observation_key=o, goal_key=g)
    return Networks(metric, value, advantage, inverse, goal_policy, model)


# --------------------------------------------------------------------------------------------------- memory
def make_memory(graph_cfg, replay_cfg, spec: EnvSpec, *, num_masks: int, batch_size: int,
                run_dir=None) -> Memory:
    """The graph (writer, sampler) and the trajectory replay buffers from the ``graph`` and ``replay`` slices
    (pixel replays memory-mapped under ``run_dir/replay`` unless ``replay`` says otherwise)."""
    return Memory.from_config(graph_cfg, replay_cfg, num_masks=num_masks, batch_size=batch_size,
                              observation_key=spec.obs_key, goal_key=spec.goal_key, pixels=spec.pixels,
                              run_dir=run_dir)


# ---------------------------------------------------------------------------------------------------- losses
def make_losses(algo_cfg, nets: Networks, spec: EnvSpec, memory: Memory) -> dict[str, LossEntry]:
    """The loss entries of the method ``algo.name`` (:mod:`uvpn_rl.trainers.methods`), in the order the learn phase
    runs them (UVPN: ``metric``, ``value``, ``uvpn``, ``inverse``, ``gred``, and ``model`` where configured)."""
    return get_method(algo_cfg).losses(nets, spec, memory)


# --------------------------------------------------------------------------------------------------- policies
def make_policies(algo_cfg, planner_cfg, nets: Networks, spec: EnvSpec, graph, chunk_size: int = 4096,
                  method: Method | None = None) -> tuple[GoalReachingPolicy, PlanCollectionPolicy]:
    """The learned policy (the head of the method ``algo.name``, or of ``method``: softmax(beta A) for UVPN, the
    GRED policy for GRED; uniform until the first learn phase) and the
    collection policy around it: a share ``algo.planner_collect_fraction`` of the episodes follows plans on a
    mirrored snapshot of ``graph`` (see :mod:`uvpn_rl.planners.collection`)."""
    a = algo_cfg
    head = (method or get_method(a)).collect_head(nets)
    policy = GoalReachingPolicy(head, spec.num_actions, beta=a.beta, sample=True, epsilon=1.0,
                                observation_key=spec.obs_key, goal_key=spec.goal_key)
    mirror = GraphMirror(graph, {spec.obs_key: (spec.obs_shape, spec.obs_dtype),
                                 graph.embedding_key: ((nets.metric.encoder.out_dim,), torch.float32)})
    low = nets.low_level(planner_cfg.low_level)
    follower = FollowerFactory(planner_cfg, nets.metric, nets.value, low, observation_key=spec.obs_key,
                               goal_key=spec.goal_key, chunk_size=chunk_size)
    collect = PlanCollectionPolicy(policy, mirror, follower, fraction=a.planner_collect_fraction,
                                   epsilon=a.plan_epsilon,
                                   networks={"metric": nets.metric, "value": nets.value, "low_level": low})
    return policy, collect


# ---------------------------------------------------------------------------------------------------- logger
def make_logger(logger_cfg, run_dir):
    """A TorchRL logger from the ``logger`` slice, writing under ``run_dir``."""
    from torchrl.record.loggers import get_logger

    lc = logger_cfg
    kwargs = {"project": lc.project} if lc.backend == "wandb" else {}
    try:
        return get_logger(lc.backend.value, logger_name=str(run_dir), experiment_name=lc.exp_name, **kwargs)
    except ImportError as e:
        raise ImportError(f"logger.backend={lc.backend!r} needs its package: pip install 'uvpn_rl[{lc.backend}]'"
                          f" ({e})") from e


# ------------------------------------------------------------------------------------------------------ parts
@dataclass
class Parts:
    """Everything a run is made of, passed explicitly to the loop, evaluation and experiments."""

    cfg: TrainConfig
    spec: EnvSpec
    nets: Networks
    memory: Memory
    losses: dict = field(default_factory=dict)
    policy: GoalReachingPolicy | None = None
    collect_policy: PlanCollectionPolicy | None = None  # what the collector runs (wraps ``policy``)
    method: Method | None = None  # the method whose losses, collecting head and evaluated policies these are

    @property
    def graph(self):
        return self.memory.graph

    def low_level(self) -> nn.Module:
        """The plan follower's waypoint -> action network (``planner.low_level``)."""
        return self.nets.low_level(self.cfg.planner.low_level)

    def planner(self, priority=None, graph=None, goal_test=None) -> GraphPlanner:
        """A :class:`GraphPlanner` on the run's graph (or ``graph``) and networks; ``priority`` and ``goal_test``
        override the config's."""
        return _make_planner(self.cfg.planner, self.graph if graph is None else graph, self.nets.metric,
                             value=self.nets.value, priority=priority, observation_key=self.spec.obs_key,
                             goal_key=self.spec.goal_key, chunk_size=self.cfg.graph.embed_batch_size,
                             goal_test=goal_test)

    def plan_following(self, num_envs: int, graph=None, **overrides) -> PlanFollowingPolicy:
        """A :class:`PlanFollowingPolicy` on the run's graph (or ``graph``), planner config and low level."""
        return _make_plan_following(self.cfg.planner, self.planner(graph=graph), self.low_level(),
                                    num_envs=num_envs, **overrides)


def make_parts(cfg: TrainConfig) -> Parts:
    """All parts of a run from its config (networks are initialised from the current torch RNG state)."""
    spec = make_env_spec(cfg.env)
    method = get_method(cfg.algo)
    nets = method.networks(spec)
    memory = make_memory(cfg.graph, cfg.replay, spec, num_masks=max(cfg.eval.num_pairs, cfg.env.num_envs, 1),
                         batch_size=cfg.algo.batch_size, run_dir=cfg.run_dir)
    losses = method.losses(nets, spec, memory)
    policy, collect_policy = make_policies(cfg.algo, cfg.planner, nets, spec, memory.graph,
                                           chunk_size=cfg.graph.embed_batch_size, method=method)
    return Parts(cfg, spec, nets, memory, losses, policy, collect_policy, method)
