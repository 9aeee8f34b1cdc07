"""Structured configs of the think-act-learn trainer: the one source of every default.

One dataclass per concern (``env``, ``collector``, ``graph``, ``replay``, ``planner``, ``algo``, ``logger``,
``eval``), nested in :class:`TrainConfig`. :func:`register_configs` puts them in Hydra's ConfigStore, so the app
composes YAML over typed nodes: a bad key or type fails at composition. Option files of a group hold only what
differs from these defaults; the groups whose options are one named choice (``planner``, ``algo``, ``logger``)
are generated from their registries (:class:`~uvpn_rl.graph.Priority`, :class:`Algo`, :class:`LoggerBackend`).
Range checks live in ``__post_init__``.

Who rules the number of frames: ``iterations``. The trainer collects exactly one batch of
``collector.frames_per_batch`` frames per iteration, so ``collector.total_frames`` must stay ``null`` here (a
value raises at start rather than being overwritten). Each iteration starts at a reset point: every env reset and
every env / worker RNG seeded from ``collector.seed`` (``null``: the run's ``seed``) plus ``1000 x`` the iteration,
so a resumed run collects exactly what the uninterrupted run would have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from .._config import Choice, as_config, check
from ..collectors import CollectorConfig
from ..envs.factory import ActionMode, EnvConfig, EnvKind
from ..graph import KnnIndex, Priority, WriterKind
from ..modules import Encoder, PairFusion
from ..planners.factory import LowLevel, PlannerConfig

__all__ = ["Algo", "ALGO_OPTIONS", "LowLevel", "LoggerBackend", "LrDecay", "ModelSpace", "EvalPairs", "GraphConfig",
           "ReplayConfig", "ReplayStorage", "DataConfig",
           "PlannerConfig", "AlgoConfig", "LoggerConfig", "EvalConfig", "TrainConfig",
           "load_config", "register_configs", "SUMMARY_KEYS", "PER_PRIORITY_KEYS"]

#: Keys ``summary.json`` always holds, with ``<prefix>_<p>`` for each prefix of :data:`PER_PRIORITY_KEYS` and
#: each priority ``p`` of ``eval.priorities``.
SUMMARY_KEYS = ("value_pearson_r", "value_rel_error", "success_planner", "success_uvpn_policy",
                "success_gred_policy", "success_inverse_only", "success_model_policy", "graph_size", "env_frames",
                "wall_time_s")
PER_PRIORITY_KEYS = ("expanded_per_step", "generated_per_step")


class Algo(Choice):
    """The shipped methods (``algo.name``; :mod:`uvpn_rl.trainers.methods` registers them, and any other method
    registered there is a valid ``algo.name`` too)."""

    uvpn = "uvpn"  # softmax(beta A) of the UVPN advantage head (Eq. 2-4)
    gred = "gred"  # the GRED goal policy (goal-relabelled expert distillation, paper 2.5)


class LoggerBackend(Choice):
    """TorchRL logger backends (``logger.backend``; also the ``logger`` group's options)."""

    csv = "csv"
    tensorboard = "tensorboard"  # pip install "uvpn_rl[tensorboard]"
    wandb = "wandb"  # pip install "uvpn_rl[wandb]"


class LrDecay(Choice):
    """The learning rate of a closing fit (``algo.final_lr_decay``)."""

    constant = "constant"  # algo.lr throughout
    cosine = "cosine"  # from algo.lr down to 0 along a half cosine over the last iteration's fit of that loss


class ModelSpace(Choice):
    """The embedding the latent model predicts in (``algo.model_space``)."""

    value = "value"  # V's embedding: greedy scores V(o, g) - V(o'_a, g), for far goals
    metric = "metric"  # the local metric's embedding: greedy in the metric, for targets about a move away


class EvalPairs(Choice):
    """Evaluation start/goal pairs (``eval.pairs``)."""

    hard = "hard"  # geodesic >= 1.3 x straight line (for c_maze: across the wall)
    random = "random"


class MetricObjective(Choice):
    """The local metric's objective (``algo.metric_objective``; ``objectives.LocalMetricLoss.OBJECTIVES``)."""

    regression = "regression"  # L1 to the step count + hinge on random pairs
    contrastive = "contrastive"  # InfoNCE over the batch


class GREDRelabel(Choice):
    """GRED's goal relabelling (``algo.gred_relabel``; ``objectives.GREDLoss.RELABEL``)."""

    forward = "forward"
    backward = "backward"
    all = "all"


@dataclass
class GraphConfig:
    """The episodic memory graph (``graph``)."""

    capacity: int = 1500  # vertices kept (constant size through density eviction)
    knn_index: KnnIndex = KnnIndex.exact  # exact (scan every vertex) | usearch (an HNSW index, the [ann] extra): how
    #   insertion and rebuilds find nearest vertices; the scan is the faster at 10k vertices, the index at 100k
    writer: WriterKind = WriterKind.density  # density (evict the densest when full) | novelty (skip near-duplicates)
    density_p: float = 2.0  # p in w_i = sum_j 1 / e_ij^p
    skip_duplicates: bool = False  # density writer: an exact duplicate of a vertex's observation (the same frame or
    #   street view again, compared byte for byte) is linked through its twin, not stored (stored, it has no edge to
    #   its twin, density 0, and is never evicted); on where observations repeat exactly (maze pixels, streets)
    r_min: float = 0.0  # metric edges only above this local distance (novelty writer: skip closer vertices)
    r_max: float = 1.5  # metric edges only below this local distance (in steps of the local metric)
    max_degree: int = 16  # metric out-edges per vertex
    trajectory_degree: int = 2  # reserved slots for trajectory edges (carry the action taken)
    reverse_trajectory: bool = False  # each walked u -> v also proposes v -> u (pruned if it fails): worlds whose
    #   moves can mostly be undone (streets: one walk along a street links it both ways)
    trajectory_weight: Optional[float] = None  # weight of every trajectory edge: null = the local metric between its
    #   ends (as a metric edge); a number = that cost of the one env step it records, in local-metric units (1.0:
    #   the regression metric is fit to step counts), so plans along walked steps add exact step counts
    fail_threshold: int = 1  # soft pruning: failures before an edge is disabled
    shortcut_jaccard: float = 0.0  # > 0: every metric-edge rebuild unlinks the edges whose ends share less than this
    #   Jaccard overlap of their neighbours (EpisodicMemoryGraph.filter_shortcuts: a short circuit between places the
    #   metric confuses joins two neighbourhoods that do not overlap); 0: off
    shortcut_passes: int = 2  # the shortcut filter recomputes the overlaps on the edges it kept this many times
    min_target_distance: float = 0.0  # value distillation: drop pairs closer than this (let the graph supervise)
    target_distance_power: float = 0.0  # value distillation: pairs of length d drawn in proportion to max(d, 1)^-a
    #   (0: uniform over pairs; 1: in a 2-D map every distance range about equally often, so the short pairs
    #   that a search's heuristic must get right near its goal are not drowned by the many long ones)
    insert_per_iteration: int = 4000  # at most this many new transitions are offered to the graph per iteration
    embed_batch_size: int = 4096  # vertices embedded per network call (metric refresh, planner value cache)
    persistent_pruning: bool = True  # failed traversals are remembered by vertex id: rebuilds never bring them back
    restore_walked: bool = True  # a collected step from one vertex's exact observation to another's is a traversal
    #   that succeeded: a pair the planner failed (its low level missed the move) but the agent walked is restored
    #   (Manhattan: 4 street links walked 14-41 times each stayed blocked, and every corner plan detoured)

    def __post_init__(self) -> None:
        self.writer = WriterKind.parse(self.writer, "graph.writer")
        self.knn_index = KnnIndex.parse(self.knn_index, "graph.knn_index")
        check(self.capacity >= 1, f"graph.capacity must be >= 1, got {self.capacity}")
        check(0.0 <= self.shortcut_jaccard < 1.0, "graph.shortcut_jaccard must be in [0, 1), got "
                                                  f"{self.shortcut_jaccard}")
        check(self.shortcut_passes >= 1, f"graph.shortcut_passes must be >= 1, got {self.shortcut_passes}")
        check(not (self.skip_duplicates and self.writer is WriterKind.novelty),
              "graph.skip_duplicates=true is a density-writer option; graph.writer=novelty skips rows within "
              "graph.r_min instead (use graph.writer=density)")
        check(self.r_max >= 0, f"graph.r_max must be >= 0, got {self.r_max}")
        check(0 <= self.r_min <= self.r_max, f"graph.r_min must be in [0, r_max={self.r_max}], got {self.r_min}")
        check(self.max_degree >= 1, f"graph.max_degree must be >= 1, got {self.max_degree}")
        check(self.trajectory_degree >= 0, f"graph.trajectory_degree must be >= 0, got {self.trajectory_degree}")
        check(self.fail_threshold >= 1, f"graph.fail_threshold must be >= 1, got {self.fail_threshold}")
        check(self.trajectory_weight is None or 0 < self.trajectory_weight < float("inf"),
              f"graph.trajectory_weight must be null or a finite number > 0, got {self.trajectory_weight}")
        check(math.isfinite(self.target_distance_power) and self.target_distance_power >= 0,
              f"graph.target_distance_power must be a finite number >= 0, got {self.target_distance_power}")
        check(self.insert_per_iteration >= 1,
              f"graph.insert_per_iteration must be >= 1, got {self.insert_per_iteration}")
        check(self.embed_batch_size >= 1, f"graph.embed_batch_size must be >= 1, got {self.embed_batch_size}")


class ReplayStorage(Choice):
    """Where the trajectory replay keeps its transitions (``replay.storage``)."""

    auto = "auto"  # memory for state observations, memmap for pixels
    memory = "memory"  # a LazyTensorStorage in RAM (saved inside every checkpoint)
    memmap = "memmap"  # a LazyMemmapStorage on disk (checkpoints refer to its files instead of copying them)


@dataclass
class ReplayConfig:
    """The trajectory replay buffer of transitions (``replay``): local metric, UVPN and inverse-model batches,
    and the ring of failed traversals (local-metric negatives)."""

    capacity: int = 200_000  # transitions kept (FIFO)
    failure_capacity: int = 20_000  # failed-traversal observation pairs kept (FIFO)
    storage: ReplayStorage = ReplayStorage.auto  # auto (memmap for pixels) | memory | memmap
    scratch_dir: Optional[str] = None  # memmap files (null: <run_dir>/replay, or a temporary dir without run_dir)

    def __post_init__(self) -> None:
        self.storage = ReplayStorage.parse(self.storage, "replay.storage")
        check(self.capacity >= 1, f"replay.capacity must be >= 1, got {self.capacity}")
        check(self.failure_capacity >= 1, f"replay.failure_capacity must be >= 1, got {self.failure_capacity}")


@dataclass
class AlgoConfig:
    """Networks, losses and optimisation (``algo``; its options are the algorithms)."""

    name: str = "uvpn"  # the method (trainers.methods registry): uvpn (collect with softmax(beta A)) | gred (collect
    #   with the GRED policy) | a method registered with trainers.methods.register_method
    planner_collect_fraction: float = 0.5  # share of collected episodes that follow plans on a snapshot of the
    #                                        graph (pruning it, reporting failures back); the rest: the algo's policy
    plan_epsilon: float = 0.3  # uniform-action probability on the plan-following rows while collecting
    failure_coef: float = 1.0  # local metric: hinge pushing the ends of failed traversals beyond failure_margin
    metric_margin: float = 2.0  # local metric (regression): random pairs (and failed traversals, unless
    #   failure_margin is set) pushed beyond this distance; keep it above graph.r_max, or pairs many steps apart
    #   may sit within the edge radius unpushed
    failure_margin: Optional[float] = None  # failed traversals pushed beyond this distance (null: metric_margin); just
    #   above graph.r_max says "not an edge" without pushing the many failed pairs that were real neighbours far
    encoder: Encoder = Encoder.auto  # auto (mlp for state, conv for pixels) | mlp | conv | keypoints (spatial
    #   softmax, for frames of a few small objects) | resnet18 (paper 6.8)
    conv_downsample: int = 2  # conv / keypoints encoders: average-pool frames by this factor first (64x64 at 32x32)
    coord_conv: bool = False  # conv encoder: two coordinate channels after pooling (CoordConv, as the paper's trunk)
    pair_fusion: PairFusion = PairFusion.auto  # two-input heads (inverse, advantage, GRED policy): auto (early beside
    #   the conv / keypoint encoders on pixels, late otherwise) | late (Siamese) | early (one conv over [o, o', o' - o]
    #   + CoordConv)
    hidden: int = 256  # width of the MLP encoders
    metric_dim: int = 32  # local-metric embedding size (cached per vertex), per member of the ensemble below
    metric_ensemble: int = 1  # local metrics from separate initialisations, each trained on its own distance; the
    #   graph's metric is the power mean of theirs (modules.EnsembleEncoder), so an edge needs every member to put
    #   the pair close: a shortcut one initialisation makes (two sides of a wall) is not an edge unless all make it
    latent_dim: int = 3  # value embedding size (2 or 3 for the paper's embedding plots)
    latent_p: float = 2.0  # norm order of the value V(o, g) = ||phi(o) - phi(g)||_p (1: L1, which fits the
    #   shortest paths of a street network better than L2 does)
    feature_dim: int = 128  # encoder features of the advantage / inverse / GRED heads
    lr: float = 3e-4  # Adam learning rate of every network
    batch_size: int = 256  # minibatch of every loss (but those set below)
    metric_batch_size: Optional[int] = None  # local-metric minibatch (null: batch_size; the paper: 16)
    value_batch_size: Optional[int] = None  # value-distillation minibatch (null: batch_size; the paper: 16)
    metric_objective: MetricObjective = MetricObjective.regression  # regression (L1 to the step + hinge) | contrastive
    metric_calibration: Optional[bool] = None  # rescale the local metric after its steps so that one env step (the
    #   median over replay transitions) is 1 (LocalMetric.calibrate_): null = on with the contrastive objective,
    #   whose unit is arbitrary (graph.r_max, planner.horizon are in local-metric units), off with the regression,
    #   whose targets are already steps
    metric_steps: int = 150  # local-metric steps per iteration
    final_metric_steps: int = 0  # the last iteration fits the local metric this many steps more before the final
    #   rebuild (a closing fit, as final_value_steps: the final graph's metric edges, which V then fits, come from
    #   it; no collection follows, so edges it proposes are tested only by the evaluation's plan followers)
    value_steps: int = 400  # value distillation steps per iteration
    final_value_steps: int = 0  # the last iteration fits V this many steps more, on the final graph (a closing fit,
    #   as final_uvpn_steps: no collection follows it; the planner's heuristic in the evaluation is this V)
    uvpn_steps: int = 300  # advantage + inverse (Eq. 3-4) steps per iteration
    final_uvpn_steps: Optional[int] = None  # the last iteration fits the UVPN head this many steps more, on all the
    #   replay and the final V (a closing fit: no collection follows it, so it never changes what the agent collects;
    #   null: 5 x uvpn_steps; 0: none): the head otherwise ends chasing the V of one iteration ago
    final_lr_decay: LrDecay = LrDecay.cosine  # constant | cosine: the learning rate of the last iteration's fit of a
    #   loss that has a closing fit (final_metric_steps / final_value_steps / final_uvpn_steps / ... > 0); cosine ends
    #   it near a minimum of the loss instead of where the last noisy step left it (it is algo.lr again afterwards)
    final_lr: Optional[float] = None  # the learning rate that fit starts from (null: algo.lr; cosine lowers it to 0):
    #   a closing fit may run faster than the loop's fits, which have to follow a growing graph for many iterations
    inverse_steps: int = 150  # stand-alone inverse model steps per iteration
    model_steps: int = 0  # latent-model steps per iteration (0: off; no model is built): a one-step model in V's
    #   or the local metric's embedding (model_space), z(o') ~ z(o) + delta(z(o))[a] (modules.LatentModel), whose
    #   greedy scores are a low level (planner.low_level=model) and a policy of their own (success_model_policy)
    model_space: ModelSpace = ModelSpace.value  # value | metric: the embedding the latent model predicts in. metric:
    #   the local metric's (its greedy scores d(o, w) - d(o'_a, w) steer toward plan waypoints about a move away,
    #   where the metric is sharp and V, fit to long paths, is not; pixel C-maze checkpoint: with the simulator as
    #   model, metric-greedy pointed at a target a move away with a mean cosine of 0.94, V-greedy 0.71; README)
    final_model_steps: int = 0  # the last iteration fits the latent model this many steps more, on all the replay and
    #   the final V or metric (a closing fit, as final_uvpn_steps: they move every iteration, and the model predicts
    #   in their embedding)
    gred_steps: int = 400  # GRED steps per iteration (0: off)
    final_gred_steps: Optional[int] = None  # the last iteration fits the GRED policy this many steps more, on paths
    #   of the final graph (a closing fit, as final_uvpn_steps; null: 5 x gred_steps; 0: none)
    gred_relabel: GREDRelabel = GREDRelabel.all  # GRED relabelling: forward | backward | all (both: every step toward
    #   every later vertex of the path, near goals among them)
    gred_goal_stride: int = 4  # GRED forward / all: goals every this many path vertices (and the path's end); 4 keeps
    #   the pairs of "all" about 3.5x those of backward
    gred_paths: int = 16  # planned paths per GRED step (each gives one student pair per vertex)
    gred_spacing: float = 1.0  # thin paths to vertices about this far apart (local-metric units; 0: keep all)
    beta: float = 1.0  # inverse temperature of softmax(beta A)
    awr_coef: float = 0.0  # UVPN loss: advantage-weighted regression of softmax(beta A) onto the actions (0: off)
    awr_beta: float = 1.0  # AWR weights exp(awr_beta (A* - max A*)): normalised to a maximum of 1 (paper 6.8)
    advantage_clip: Optional[float] = 5.0  # clip |A target| (paper 6.8 normalises weights to max 1)
    min_step_cost: float = 1.0  # A* uses max(V(o, o'), this): a move blocked by a wall is not free
    stay_cost: Optional[float] = 5.0  # A* of a move that left the observation unchanged is -stay_cost, whatever the
    #   goal (null: Eq. 3's -min_step_cost): a greedy policy that takes it once takes it for ever; 5 = advantage_clip
    near_goal_fraction: float = 0.0  # UVPN loss: share of relabelled goals drawn among the batch rows nearest in V
    near_goal_k: int = 8  # ... among this many nearest rows
    goals_per_transition: int = 1  # UVPN loss: relabelled goals per transition, each with its own advantage target
    goal_rest_dims: List[int] = field(default_factory=list)  # UVPN loss: observation dims zeroed in every goal
    #   (dm-control state: the velocities; goals are given at rest)
    goal_rest_frames: int = 1  # UVPN loss: k > 1 takes goals of k stacked frames (env.frame_stack) at rest, every
    #   frame the latest (dm-control pixels, as goal_rest_dims for states)
    explore_epsilon: float = 0.3  # uniform-action probability of the collection policy after the first batch
    target_value: bool = False  # use a soft-updated target value network in the UVPN loss
    target_tau: float = 0.01  # soft-update rate of the target network
    options: Dict[str, Any] = field(default_factory=dict)  # the method's own keys (its Method.Config dataclass,
    #   checked by the method): a method registered outside the package brings its keys here, algo.options.<key>

    def __post_init__(self) -> None:
        self.name = str(self.name)
        check(bool(self.name), "algo.name must name a registered method (trainers.methods.METHODS), got ''")
        check(0.0 <= self.planner_collect_fraction <= 1.0,
              f"algo.planner_collect_fraction must be in [0, 1], got {self.planner_collect_fraction}")
        check(self.failure_coef >= 0, f"algo.failure_coef must be >= 0, got {self.failure_coef}")
        check(self.metric_margin > 0, f"algo.metric_margin must be > 0, got {self.metric_margin}")
        check(self.failure_margin is None or self.failure_margin > 0,
              f"algo.failure_margin must be > 0 or null, got {self.failure_margin}")
        check(0.0 <= self.plan_epsilon <= 1.0, f"algo.plan_epsilon must be in [0, 1], got {self.plan_epsilon}")
        self.encoder = Encoder.parse(self.encoder, "algo.encoder")
        self.pair_fusion = PairFusion.parse(self.pair_fusion, "algo.pair_fusion")
        check(not (self.pair_fusion == PairFusion.early and self.encoder == Encoder.resnet18),
              "algo.pair_fusion='early' stacks the pair into the small conv net; it cannot be combined with "
              "algo.encoder='resnet18' (use pair_fusion=late or auto with it)")
        self.metric_objective = MetricObjective.parse(self.metric_objective, "algo.metric_objective")
        self.gred_relabel = GREDRelabel.parse(self.gred_relabel, "algo.gred_relabel")
        self.final_lr_decay = LrDecay.parse(self.final_lr_decay, "algo.final_lr_decay")
        self.model_space = ModelSpace.parse(self.model_space, "algo.model_space")
        for k in ("hidden", "metric_dim", "metric_ensemble", "latent_dim", "feature_dim", "batch_size", "gred_paths",
                  "gred_goal_stride",
                  "conv_downsample"):
            check(getattr(self, k) >= 1, f"algo.{k} must be >= 1, got {getattr(self, k)}")
        for k in ("metric_batch_size", "value_batch_size"):
            check(getattr(self, k) is None or getattr(self, k) >= 1, f"algo.{k} must be >= 1 or null, got "
                                                                     f"{getattr(self, k)}")
        check(math.isfinite(self.latent_p) and self.latent_p > 0, "algo.latent_p must be a finite number > 0, got "
                                                                  f"{self.latent_p}")
        check(self.stay_cost is None or self.stay_cost > 0, f"algo.stay_cost must be > 0 or null, got {self.stay_cost}")
        check(self.awr_coef >= 0, f"algo.awr_coef must be >= 0, got {self.awr_coef}")
        check(self.awr_beta > 0, f"algo.awr_beta must be > 0, got {self.awr_beta}")
        check(0.0 <= self.near_goal_fraction <= 1.0,
              f"algo.near_goal_fraction must be in [0, 1], got {self.near_goal_fraction}")
        check(self.near_goal_k >= 1, f"algo.near_goal_k must be >= 1, got {self.near_goal_k}")
        check(self.goals_per_transition >= 1,
              f"algo.goals_per_transition must be >= 1, got {self.goals_per_transition}")
        check(self.goal_rest_frames >= 1, f"algo.goal_rest_frames must be >= 1, got {self.goal_rest_frames}")
        for k in ("metric_steps", "final_metric_steps", "value_steps", "final_value_steps", "uvpn_steps",
                  "inverse_steps", "model_steps", "final_model_steps", "gred_steps"):
            check(getattr(self, k) >= 0, f"algo.{k} must be >= 0, got {getattr(self, k)}")
        for k in ("final_uvpn_steps", "final_gred_steps"):
            check(getattr(self, k) is None or getattr(self, k) >= 0,
                  f"algo.{k} must be >= 0 or null, got {getattr(self, k)}")
        check(self.lr > 0, f"algo.lr must be > 0, got {self.lr}")
        check(self.final_lr is None or (math.isfinite(self.final_lr) and self.final_lr > 0),
              f"algo.final_lr must be a finite number > 0 or null, got {self.final_lr}")
        check(self.beta > 0, f"algo.beta must be > 0, got {self.beta}")
        check(0.0 <= self.explore_epsilon <= 1.0, f"algo.explore_epsilon must be in [0, 1], got {self.explore_epsilon}")
        check(0.0 < self.target_tau <= 1.0, f"algo.target_tau must be in (0, 1], got {self.target_tau}")


@dataclass
class LoggerConfig:
    """Metrics logging through TorchRL loggers (``logger``; its options are the backends)."""

    backend: LoggerBackend = LoggerBackend.csv  # csv | tensorboard | wandb (the latter two need the extras)
    exp_name: str = "uvpn"  # experiment name (folder under the run directory)
    project: str = "uvpn_rl"  # wandb project

    def __post_init__(self) -> None:
        self.backend = LoggerBackend.parse(self.backend, "logger.backend")


@dataclass
class EvalConfig:
    """Evaluation on fixed, seeded start/goal pairs (``eval``)."""

    num_pairs: int = 50  # start/goal pairs (episodes) per policy
    pairs: EvalPairs = EvalPairs.hard  # hard: geodesic >= 1.3 x straight line (across the wall) | random
    max_steps: int = 100  # steps per evaluation episode
    seed: int = 1234  # seed of the pairs
    value_pairs: int = 1000  # held-out pairs scoring V against the geodesic oracle
    priorities: List[Priority] = field(default_factory=lambda: list(Priority))  # planning cost measured for these
    heuristic_weights: List[float] = field(default_factory=lambda: [1.25])  # UVPN*'s cost also at these weights w
    #   of D + w V (keys <figure>_uvpn_star_w<w>), measured only (the agent plans with planner.heuristic_weight):
    #   collecting with w > 1 changed what was learned, measuring it on the final graph changes nothing
    every: int = 0  # evaluate every k iterations (0: only at the end)

    def __post_init__(self) -> None:
        self.pairs = EvalPairs.parse(self.pairs, "eval.pairs")
        self.priorities = [Priority.parse(p, "eval.priorities") for p in self.priorities]
        check(self.num_pairs >= 1, f"eval.num_pairs must be >= 1, got {self.num_pairs}")
        check(self.max_steps >= 1, f"eval.max_steps must be >= 1, got {self.max_steps}")
        check(self.value_pairs >= 2, f"eval.value_pairs must be >= 2, got {self.value_pairs}")
        check(self.every >= 0, f"eval.every must be >= 0, got {self.every}")
        bad = [w for w in self.heuristic_weights if not (math.isfinite(float(w)) and float(w) >= 0)]
        check(not bad, f"eval.heuristic_weights must be finite and >= 0, got {bad[0] if bad else None}")


@dataclass
class DataConfig:
    """Learning from a dataset (``data``): all its transitions in the replay, its episodes offered to the graph."""

    path: Optional[str] = None  # an npz dataset in OGBench's layout (scripts/ogbench_data.py writes them); null: none
    collect: bool = True  # also collect from the env each iteration (false: learn from the dataset alone, no frames)
    graph_stride: int = 5  # every k-th step of each dataset episode is offered to the graph (the replay holds all):
    #   the graph keeps capacity vertices anyway, and k-step links are still shorter than graph.r_max

    def __post_init__(self) -> None:
        check(isinstance(self.graph_stride, int) and self.graph_stride >= 1,
              f"data.graph_stride must be an int >= 1, got {self.graph_stride!r}")


@dataclass
class TrainConfig:
    """The whole run (``uvpn-train``; ``config.yaml`` only picks the groups' options)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    data: DataConfig = field(default_factory=DataConfig)
    seed: int = 0  # global seed
    iterations: int = 10  # think-act-learn iterations: one collected batch of collector.frames_per_batch each
    run_dir: Optional[str] = None  # where outputs go (the Hydra app sets it to Hydra's run dir)
    checkpoint_every: int = 1  # iterations between checkpoints (0: only at the end)
    checkpoint_keep: int = 2  # checkpoint versions kept in run_dir/checkpoints (a corrupt newest falls back)
    resume: Any = False  # true: continue the run in run_dir; a path: continue that run directory
    progress: bool = True  # progress bar
    threads: int = 0  # torch threads in the learner (0: torch's default, or collector.main_threads's figure)
    plots: bool = True  # write the PNG figures
    stop_after: int = 0  # testing aid: stop (as if killed) after this many iterations (0: never)
    objective: Optional[str] = "value_pearson_r"  # the summary key uvpn-train returns: what a Hydra sweeper
    #                                               (e.g. Optuna) optimises; null: return nothing

    def __post_init__(self) -> None:
        check(self.iterations >= 1, f"iterations must be >= 1, got {self.iterations}")
        check(self.checkpoint_every >= 0, f"checkpoint_every must be >= 0, got {self.checkpoint_every}")
        check(self.checkpoint_keep >= 1, f"checkpoint_keep must be >= 1, got {self.checkpoint_keep}")
        check(self.threads >= 0, f"threads must be >= 0 (0: torch's default), got {self.threads}")
        check(self.stop_after >= 0, f"stop_after must be >= 0 (0: never), got {self.stop_after}")
        col = self.collector
        per_worker = col.frames_per_worker_batch
        check(per_worker % self.env.num_envs == 0,
              f"collector.frames_per_batch={col.frames_per_batch} gives {per_worker} frames per worker batch, not a "
              f"multiple of env.num_envs={self.env.num_envs} (each env steps the same number of times): torchrl "
              f"would round it and the run would not collect iterations x frames_per_batch frames")
        check(self.collector.total_frames is None,
              f"collector.total_frames={self.collector.total_frames} is not used by the trainer: iterations rules "
              f"(iterations x collector.frames_per_batch frames); leave collector.total_frames null")
        check(self.data.path is None or self.env.kind == EnvKind.gym,
              f"data.path={self.data.path!r} needs env.kind=gym (the env the dataset was recorded in), got "
              f"env.kind={self.env.kind}")
        check(self.data.collect or self.data.path is not None,
              "data.collect=false learns from a dataset alone, but data.path is null")
        check(self.env.action_mode == ActionMode.discrete,
              f"the trainer needs a discrete action set (env.action_mode={self.env.action_mode!r})")
        for key, k in (("algo.goal_rest_frames", self.algo.goal_rest_frames),
                       ("planner.target_rest_frames", self.planner.target_rest_frames)):
            check(k in (1, self.env.frame_stack),
                  f"{key}={k} does not match env.frame_stack={self.env.frame_stack}: observations stack "
                  f"{self.env.frame_stack} frame(s); take them at rest with {self.env.frame_stack} (or 1: off)")
        check(not (self.planner.low_level == LowLevel.model and self.algo.model_steps == 0),
              "planner.low_level='model' follows plans with the latent model, but algo.model_steps=0 trains none "
              "(set algo.model_steps > 0)")
        check(not (self.planner.low_level == LowLevel.model and self.algo.value_steps == 0
                   and self.algo.model_space == ModelSpace.value),
              "planner.low_level='model' predicts in V's embedding, but algo.value_steps=0 trains no value net "
              "(or set algo.model_space=metric)")
        check(not (self.algo.value_steps == 0 and self.planner.priority.heuristic == "value"),
              f"planner.priority {self.planner.priority!r} needs a value net, but algo.value_steps=0 trains none")
        keys = [*SUMMARY_KEYS, *(f"{k}_{p.value}" for k in PER_PRIORITY_KEYS for p in self.eval.priorities)]
        check(self.objective is None or self.objective in keys,
              f"objective={self.objective!r} is not a key every summary.json holds; one of {keys} (or null)")


#: The ``algo`` group's options: one per :class:`Algo` (only its name), plus named settings that hold only what
#: differs from the :class:`AlgoConfig` defaults. ``uvpn_paper`` is the paper's optimisation (section 6.8): Adam
#: at lr 3e-5, batch 16 for the value function and the local metric, 256 for the advantage-weighted regression
#: with weights normalised to a maximum of 1 (the paper's ResNet-18 + CoordConv trunk: ``algo.encoder=resnet18``).
ALGO_OPTIONS: dict[str, dict] = {
    **{a.value: {"name": a.value} for a in Algo},
    "uvpn_paper": {"name": Algo.uvpn.value, "lr": 3e-5, "metric_batch_size": 16, "value_batch_size": 16,
                   "batch_size": 256, "awr_coef": 1.0, "awr_beta": 1.0},
}


def load_config(cfg: Any) -> TrainConfig:
    """A validated :class:`TrainConfig` from a mapping / DictConfig / instance (bad keys, types and values raise,
    naming the key)."""
    return as_config(cfg, TrainConfig)


_REGISTERED = False


def register_configs() -> None:
    """Register the schemas and the generated group options in Hydra's ConfigStore (idempotent)."""
    global _REGISTERED
    if _REGISTERED:
        return
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    for p in Priority:
        cs.store(group="planner", name=p.value, node={"priority": p.value})
    from .methods import METHODS

    for name, node in {**{m: {"name": m} for m in METHODS}, **ALGO_OPTIONS}.items():
        cs.store(group="algo", name=name, node=node)
    for b in LoggerBackend:
        cs.store(group="logger", name=b.value, node={"backend": b.value})
    _REGISTERED = True
