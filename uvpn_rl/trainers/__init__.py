"""The think-act-learn trainer, its structured configs, evaluation and checkpoints."""

from .config import AlgoConfig, EvalConfig, GraphConfig, LoggerConfig, PlannerConfig, TrainConfig, load_config
from .trainer import UVPNTrainer

__all__ = ["UVPNTrainer", "TrainConfig", "GraphConfig", "PlannerConfig", "AlgoConfig", "LoggerConfig", "EvalConfig",
           "load_config"]
