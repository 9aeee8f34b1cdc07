"""Structured configs of the think-act-learn trainer: one dataclass per ``conf/`` group, validated at start."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from .._config import as_config
from ..envs.collectors import CollectorConfig
from ..envs.factory import EnvConfig

__all__ = ["GraphConfig", "PlannerConfig", "AlgoConfig", "LoggerConfig", "EvalConfig", "TrainConfig", "load_config"]


@dataclass
class GraphConfig:
    """The episodic memory graph (``conf/graph``)."""

    capacity: int = 1500  # vertices kept (constant size through density eviction)
    writer: str = "density"  # "density" (evict the densest vertex when full) | "novelty" (skip near-duplicates too)
    density_p: float = 2.0  # p in w_i = sum_j 1 / e_ij^p
    r_min: float = 0.0  # metric edges only above this local distance (novelty writer: skip closer vertices)
    r_max: float = 1.5  # metric edges only below this local distance (in steps of the local metric)
    max_degree: int = 16  # metric out-edges per vertex
    trajectory_degree: int = 2  # reserved slots for trajectory edges
    fail_threshold: int = 1  # soft pruning: failures before an edge is disabled
    min_target_distance: float = 0.0  # value distillation: drop pairs closer than this (let the graph supervise)
    insert_per_iteration: int = 4000  # at most this many new transitions are offered to the graph per iteration


@dataclass
class PlannerConfig:
    """Planning and plan following (``conf/planner``)."""

    priority: str = "uvpn_star"  # bfs | dijkstra | greedy | astar | uvpn | uvpn_star
    heuristic_weight: float = 1.0  # w in D + w * H
    low_level: str = "inverse"  # waypoint -> action: "inverse" (inverse model) | "advantage" (UVPN head)
    fail_steps: int = 4  # a waypoint not reached within this many steps: the edge is pruned
    reach_radius: float = 0.5  # local-metric distance that counts as reaching a waypoint
    prune_radius: float = 0.0  # a failure also prunes u's other out-edges ending this close to w (0: only u->w)
    evict_after: int = 2  # a vertex the agent failed to reach from this many vertices is removed (0: never);
    #                       evaluation restores the graph afterwards, planner-driven collection keeps the change
    stall_steps: int = 6  # no shorter remaining plan for this many steps: prune its first edge (0: off)
    horizon: float = 1.0  # low-level target: the farthest plan vertex within this path length (0: next vertex)
    prune: bool = True  # prune failed edges in the shared graph
    soft_prune: bool = False  # count failures, disable after graph.fail_threshold, restore on success
    cache_plans: bool = True  # reuse the cached plan while the agent follows it (repair instead of re-plan)
    mark_visited: bool = True  # mark traversed edges visited (mask reset with the goal)


@dataclass
class AlgoConfig:
    """Networks, losses and optimisation (``conf/algo``)."""

    name: str = "uvpn"  # "uvpn" (collect with softmax(beta A)) | "gred" (collect with the GRED policy)
    collect: str = "learned"  # "learned" (the algo's policy, synced to workers) | "planner" (plan following;
    #                           the graph lives in this process, so it needs collector.kind=single)
    encoder: str = "mlp"  # mlp | conv | resnet18 (pixel observations)
    hidden: int = 256  # width of the MLP encoders
    metric_dim: int = 32  # local-metric embedding size (cached per vertex)
    latent_dim: int = 3  # value embedding size (2 or 3 for the paper's embedding plots)
    feature_dim: int = 128  # encoder features of the advantage / inverse / GRED heads
    lr: float = 3e-4  # Adam learning rate of every network
    batch_size: int = 256  # minibatch of every loss
    metric_objective: str = "regression"  # "regression" (L1 to the step + hinge) | "contrastive"
    metric_steps: int = 150  # local-metric steps per iteration
    value_steps: int = 400  # value distillation steps per iteration
    uvpn_steps: int = 300  # advantage + inverse (Eq. 3-4) steps per iteration
    inverse_steps: int = 150  # stand-alone inverse model steps per iteration
    gred_steps: int = 400  # GRED steps per iteration (0: off)
    gred_relabel: str = "backward"  # GRED relabelling: forward | backward
    gred_paths: int = 16  # planned paths per GRED step (each gives one student pair per vertex)
    gred_spacing: float = 1.0  # thin paths to vertices about this far apart (local-metric units; 0: keep all)
    beta: float = 1.0  # inverse temperature of softmax(beta A)
    advantage_clip: Optional[float] = 5.0  # clip |A target| (paper 6.8 normalises weights to max 1)
    min_step_cost: float = 1.0  # A* uses max(V(o, o'), this): a move blocked by a wall is not free
    explore_epsilon: float = 0.3  # uniform-action probability of the collection policy after the first batch
    target_value: bool = False  # use a soft-updated target value network in the UVPN loss
    target_tau: float = 0.01  # soft-update rate of the target network


@dataclass
class LoggerConfig:
    """Metrics logging through TorchRL loggers (``conf/logger``)."""

    backend: str = "csv"  # csv | tensorboard | wandb (the latter two need the extras)
    exp_name: str = "uvpn"  # experiment name (folder under the run directory)
    project: str = "uvpn_rl"  # wandb project


@dataclass
class EvalConfig:
    """Evaluation on fixed, seeded start/goal pairs."""

    num_pairs: int = 50  # start/goal pairs (episodes) per policy
    pairs: str = "hard"  # "hard": geodesic >= 1.3 x straight line (across the wall) | "random"
    max_steps: int = 100  # steps per evaluation episode
    seed: int = 1234  # seed of the pairs
    value_pairs: int = 1000  # held-out pairs scoring V against the geodesic oracle
    priorities: list = field(default_factory=lambda: ["bfs", "dijkstra", "greedy", "astar", "uvpn", "uvpn_star"])
    every: int = 0  # evaluate every k iterations (0: only at the end)


@dataclass
class TrainConfig:
    """The whole run (``conf/config.yaml``)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=lambda: CollectorConfig(frames_per_batch=1600,
                                                                               total_frames=-1))
    graph: GraphConfig = field(default_factory=GraphConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    seed: int = 0  # global seed
    iterations: int = 10  # think-act-learn iterations (one collected batch each)
    run_dir: Optional[str] = None  # where outputs go (the Hydra app sets it to Hydra's run dir)
    checkpoint_every: int = 1  # iterations between checkpoints (0: only at the end)
    resume: Any = False  # true: continue the run in run_dir; a path: continue that run directory
    progress: bool = True  # progress bar
    threads: int = 0  # torch threads in the learner (0: torch's default)
    plots: bool = True  # write the PNG figures
    stop_after: int = 0  # testing aid: stop (as if killed) after this many iterations (0: never)


def load_config(cfg: Any) -> TrainConfig:
    """A validated :class:`TrainConfig` from a mapping / DictConfig (unknown keys and wrong types raise)."""
    cfg = as_config(cfg, TrainConfig)
    from ..graph import PRIORITIES

    checks = [
        (cfg.graph.writer in ("density", "novelty"), f"graph.writer must be 'density' or 'novelty', got "
                                                     f"{cfg.graph.writer!r}"),
        (cfg.planner.priority in PRIORITIES, f"planner.priority {cfg.planner.priority!r} is not one of {PRIORITIES}"),
        (cfg.planner.low_level in ("inverse", "advantage"), f"planner.low_level must be 'inverse' or 'advantage', "
                                                            f"got {cfg.planner.low_level!r}"),
        (cfg.algo.name in ("uvpn", "gred"), f"algo.name must be 'uvpn' or 'gred', got {cfg.algo.name!r}"),
        (cfg.algo.collect in ("learned", "planner"), f"algo.collect must be 'learned' or 'planner', got "
                                                     f"{cfg.algo.collect!r}"),
        (cfg.algo.collect != "planner" or cfg.collector.kind == "single",
         f"algo.collect='planner' acts on the trainer's live graph, so it needs collector.kind='single' (got "
         f"{cfg.collector.kind!r}); worker processes collect with algo.collect='learned'"),
        (cfg.algo.collect != "planner" or cfg.env.kind == "maze",
         f"algo.collect='planner' follows plans for a batch of episodes, which needs the batched Maze (env.kind="
         f"{cfg.env.kind!r})"),
        (cfg.algo.gred_relabel in ("forward", "backward"), f"algo.gred_relabel must be 'forward' or 'backward', "
                                                           f"got {cfg.algo.gred_relabel!r}"),
        (cfg.logger.backend in ("csv", "tensorboard", "wandb"), f"logger.backend must be csv, tensorboard or wandb, "
                                                                f"got {cfg.logger.backend!r}"),
        (cfg.eval.pairs in ("hard", "random"), f"eval.pairs must be 'hard' or 'random', got {cfg.eval.pairs!r}"),
        (cfg.iterations >= 1, f"iterations must be >= 1, got {cfg.iterations}"),
        (all(p in PRIORITIES for p in cfg.eval.priorities), f"eval.priorities {cfg.eval.priorities} has an unknown "
                                                            f"priority; expected names from {PRIORITIES}"),
        (cfg.env.action_mode == "discrete", f"the trainer needs a discrete action set (env.action_mode="
                                            f"{cfg.env.action_mode!r})"),
    ]
    for ok, msg in checks:
        if not ok:
            raise ValueError(msg)
    if cfg.algo.value_steps == 0 and cfg.planner.priority in ("uvpn", "uvpn_star"):
        raise ValueError(f"planner.priority {cfg.planner.priority!r} needs a value net, but algo.value_steps=0 "
                         f"trains none")
    return cfg
