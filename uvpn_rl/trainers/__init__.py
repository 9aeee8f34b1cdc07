"""The think-act-learn trainer: its structured configs, parts and factories, methods, evaluation and checkpoints."""

from .config import (AlgoConfig, EvalConfig, GraphConfig, LoggerConfig, PlannerConfig, ReplayConfig, TrainConfig,
                     load_config)
from .evaluation import evaluate
from .methods import METHODS, Method, get_method, register_method
from .parts import (EnvSpec, LossEntry, Networks, Parts, make_env_spec, make_logger, make_losses, make_memory,
                    make_networks, make_parts, make_policies)
from .trainer import UVPNTrainer

__all__ = ["UVPNTrainer", "TrainConfig", "GraphConfig", "ReplayConfig", "PlannerConfig", "AlgoConfig",
           "LoggerConfig", "EvalConfig", "load_config", "evaluate", "Parts", "EnvSpec", "Networks", "LossEntry",
           "make_parts", "make_env_spec", "make_networks", "make_memory", "make_losses", "make_policies",
           "make_logger", "Method", "METHODS", "register_method", "get_method"]
