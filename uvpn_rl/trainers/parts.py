"""The parts of a think-act-learn run and their factories, each taking its slice of the config.

    parts = make_parts(load_config({...}))      # or build each part yourself:
    spec = make_env_spec(cfg.env)
    nets = make_networks(cfg.algo, spec)
    memory = make_memory(cfg.graph, cfg.replay, spec, num_masks=..., batch_size=cfg.algo.batch_size,
                         run_dir=cfg.run_dir)
    losses = make_losses(cfg.algo, nets, spec, memory)            # name -> LossEntry (loss, optimiser, batch, hook)
    policy, collect_policy = make_policies(cfg.algo, cfg.planner, nets, spec, memory.graph)
    planner = make_planner(cfg.planner, memory.graph, nets.metric, value=nets.value, ...)

The trainer (:class:`~uvpn_rl.trainers.UVPNTrainer`) is a loop over these parts; evaluation and the experiments
are functions of them (:func:`~uvpn_rl.trainers.evaluation.evaluate`,
:func:`~uvpn_rl.experiments.adaptation.run_adaptation`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import LossModule

from ..envs.factory import ObsMode, make_env
from ..modules import (AdvantageHead, DistanceValue, EnsembleEncoder, GoalPolicy, InverseModel, LatentModel,
                       LocalMetric, PairEncoder, PairFusion, make_encoder, resolve_encoder, resolve_pair_fusion)
from ..objectives import GREDLoss, InverseModelLoss, LatentModelLoss, LocalMetricLoss, UVPNLoss, ValueDistillationLoss
from ..planners import (FollowerFactory, GoalReachingPolicy, GraphMirror, GraphPlanner, PlanCollectionPolicy,
                        PlanFollowingPolicy)
from ..planners import make_plan_following as _make_plan_following
from ..planners import make_planner as _make_planner
from .config import Algo, LowLevel, ModelSpace, TrainConfig
from .memory import Memory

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
@dataclass
class LossEntry:
    """One loss of the learn phase: its module, optimiser, steps per iteration, batch source and the hook run
    after each optimiser step (e.g. a target-network update)."""

    loss: LossModule
    optimizer: torch.optim.Optimizer
    steps: int
    batch: Callable[[], TensorDictBase]
    after_step: Callable[[], Any] | None = None


def make_losses(algo_cfg, nets: Networks, spec: EnvSpec, memory: Memory) -> dict[str, LossEntry]:
    """The losses in the order the learn phase runs them: ``metric``, ``value``, ``uvpn``, ``inverse``, ``gred``."""
    a = algo_cfg
    o, g, nxt = spec.obs_key, spec.goal_key, spec.next_obs_key
    losses = {
        "metric": LocalMetricLoss(nets.metric, objective=a.metric_objective.value, failure_coef=a.failure_coef,
                                  margin=a.metric_margin, failure_margin=a.failure_margin),
        "value": ValueDistillationLoss(nets.value),
        "uvpn": UVPNLoss(nets.advantage, nets.value, beta=a.beta, advantage_clip=a.advantage_clip,
                         min_step_cost=a.min_step_cost, target_value_network=a.target_value, relabel_goals=True,
                         awr_coef=a.awr_coef, awr_beta=a.awr_beta, near_goal_fraction=a.near_goal_fraction,
                         near_goal_k=a.near_goal_k, goal_rest_dims=tuple(a.goal_rest_dims),
                         goal_rest_frames=a.goal_rest_frames),
        "inverse": InverseModelLoss(nets.inverse),
        "gred": GREDLoss(nets.goal_policy, nets.inverse, relabel=a.gred_relabel.value),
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
    steps = {"metric": a.metric_steps, "value": a.value_steps, "uvpn": a.uvpn_steps, "inverse": a.inverse_steps,
             "gred": a.gred_steps, "model": a.model_steps}
    metric_bs, value_bs = a.metric_batch_size or a.batch_size, a.value_batch_size or a.batch_size
    batches = {"metric": lambda: memory.metric_batch(metric_bs), "value": lambda: memory.value_batch(value_bs),
               "uvpn": memory.transitions,
               "inverse": memory.transitions, "gred": lambda: memory.path_batch(a.gred_paths, a.gred_spacing),
               "model": memory.transitions}
    return {k: LossEntry(losses[k], optims[k], steps[k], batches[k], target_update if k == "uvpn" else None)
            for k in losses}


# --------------------------------------------------------------------------------------------------- policies
def make_policies(algo_cfg, planner_cfg, nets: Networks, spec: EnvSpec, graph,
                  chunk_size: int = 4096) -> tuple[GoalReachingPolicy, PlanCollectionPolicy]:
    """The learned policy (the algo's head: softmax(beta A) or GRED; uniform until the first learn phase) and the
    collection policy around it: a share ``algo.planner_collect_fraction`` of the episodes follows plans on a
    mirrored snapshot of ``graph`` (see :mod:`uvpn_rl.planners.collection`)."""
    a = algo_cfg
    head = nets.advantage if a.name == Algo.uvpn else nets.goal_policy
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
    nets = make_networks(cfg.algo, spec)
    memory = make_memory(cfg.graph, cfg.replay, spec, num_masks=max(cfg.eval.num_pairs, cfg.env.num_envs, 1),
                         batch_size=cfg.algo.batch_size, run_dir=cfg.run_dir)
    losses = make_losses(cfg.algo, nets, spec, memory)
    policy, collect_policy = make_policies(cfg.algo, cfg.planner, nets, spec, memory.graph,
                                           chunk_size=cfg.graph.embed_batch_size)
    return Parts(cfg, spec, nets, memory, losses, policy, collect_policy)
