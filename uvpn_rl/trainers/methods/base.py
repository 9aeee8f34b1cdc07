"""What a learning method is to the trainer: its loss entries, the head that collects, the policies it reports.

A method is one class registered under a name (``algo.name``, the ``algo`` group's options): its networks, loss
entries, collecting head, evaluated policies and own keys (``algo.options``). The trainer
(:class:`~uvpn_rl.trainers.UVPNTrainer`) never names a loss or a network: each iteration it runs the method's
:class:`LossEntry` objects in order, grouped by their ``phase`` (the timer's phase), each for its ``steps``
(plus its ``final_steps`` in the last iteration: a closing fit), then the entry's ``after_fit`` hook; evaluation
reports the policies of :meth:`Method.evaluated`. Callbacks, for research variants that need more than losses:
:meth:`Method.on_iteration_start` (before collection), :meth:`Method.after_learn` (after the learn phase, with its
metrics) and :meth:`Method.after_evaluation` (with the summary).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, ClassVar

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import LossModule

if TYPE_CHECKING:  # pragma: no cover
    from ...planners import Baseline
    from ..memory import Memory
    from ..parts import EnvSpec, Networks

__all__ = ["LossEntry", "Method", "METHODS", "register_method", "get_method"]


@dataclass
class LossEntry:
    """One loss of the learn phase: its module, optimiser, steps per iteration, batch source, the hook run after
    each optimiser step (e.g. a target-network update), the learn phase it belongs to (``metric``, ``value``,
    ``policy``, or a method's own), the closing fit's extra steps in the last iteration, and ``after_fit``: run
    after the entry's steps every iteration (even with none), it returns metrics (``train/...``) to log."""

    loss: LossModule
    optimizer: torch.optim.Optimizer
    steps: int
    batch: Callable[[], TensorDictBase]
    after_step: Callable[[], Any] | None = None
    phase: str = "policy"
    final_steps: int = 0
    after_fit: Callable[[], dict] | None = None
    final_key: str | None = None  # the config key of final_steps, for messages (e.g. "algo.final_value_steps")


class Method:
    """A learning method on the episodic memory graph (subclass it and :func:`register_method` it).

    Args:
        algo_cfg: the ``algo`` slice of the config (:class:`~uvpn_rl.trainers.config.AlgoConfig`).
    """

    #: ``algo.name`` of the method.
    name: ClassVar[str] = ""
    #: The method's own keys (``algo.options``): a dataclass, or ``None`` for a method that takes none.
    Config: ClassVar[type | None] = None

    def __init__(self, algo_cfg) -> None:
        self.cfg = algo_cfg
        given = dict(getattr(algo_cfg, "options", None) or {})
        if self.Config is None:
            if given:
                raise ValueError(f"algo.options {sorted(given)}: method {self.name!r} takes no options")
            self.options = None
        else:  # unknown keys, wrong types and bad values raise naming the key
            from ..._config import as_config

            self.options = as_config(given, self.Config)

    def networks(self, spec: "EnvSpec") -> "Networks":
        """The networks the method trains and acts with (default: :func:`~uvpn_rl.trainers.parts.make_networks`,
        the local metric, V, the advantage head, the inverse model, the GRED policy and, with
        ``algo.model_steps > 0``, the latent model). A method that needs others builds them here or in
        :meth:`losses` (a network inside a loss entry's module is checkpointed with it)."""
        from ..parts import make_networks

        return make_networks(self.cfg, spec)

    def losses(self, nets: "Networks", spec: "EnvSpec", memory: "Memory") -> dict[str, LossEntry]:
        """The loss entries, by name, in the order the learn phase runs them."""
        raise NotImplementedError

    def collect_head(self, nets: "Networks") -> nn.Module:
        """The pair-scoring head whose ``softmax(beta head(o, g))`` collects (with epsilon exploration)."""
        raise NotImplementedError

    def evaluated(self) -> dict["Baseline", str | None]:
        """The policies evaluation reports without the planner (``success_<label>``), each with the loss entry
        that trains its network (``None``: nothing to train, e.g. random actions); a policy whose entry trains no
        steps, or is absent, is not evaluated."""
        return {}

    def upgrade_checkpoint(self, state: dict) -> None:
        """Fill in, in place, what a checkpoint written by an earlier release lacks (called before loading it)."""

    # ----------------------------------------------------------------------------------------------- callbacks
    def on_iteration_start(self, trainer) -> None:
        """Called at the start of every iteration, before collection."""

    def after_learn(self, trainer, metrics: dict) -> None:
        """Called after every learn phase with its metrics (add to them to log more)."""

    def after_evaluation(self, trainer, summary: dict) -> None:
        """Called after every evaluation with its figures (add to them to report more)."""


#: The registered methods, by ``algo.name``.
METHODS: dict[str, type[Method]] = {}


def register_method(cls: type[Method]) -> type[Method]:
    """Register a :class:`Method` subclass under its ``name`` (usable as a class decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Method)) or not cls.name:
        raise ValueError(f"register_method needs a Method subclass with a name, got {cls!r}")
    if METHODS.get(cls.name, cls) is not cls:
        raise ValueError(f"a method named {cls.name!r} is already registered ({METHODS[cls.name].__qualname__})")
    METHODS[cls.name] = cls
    return cls


def get_method(algo_cfg) -> Method:
    """The registered method ``algo_cfg.name``, built on ``algo_cfg``; an unknown name raises naming the known."""
    name = str(getattr(algo_cfg.name, "value", algo_cfg.name))
    if name not in METHODS:
        raise ValueError(f"unknown algo.name {name!r}; registered methods: {sorted(METHODS)}")
    return METHODS[name](algo_cfg)
