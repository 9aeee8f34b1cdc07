"""Policies that act without the planner, for comparison: UVPN's softmax(beta * A), the GRED goal policy, the
inverse model pointed at the goal (SPTM-style), and random."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import InteractionType, TensorDictModuleBase, interaction_type
from tensordict.utils import NestedKey

from .._config import Choice

__all__ = ["GoalReachingPolicy", "Baseline", "make_baseline_policy", "BASELINES", "explores"]


def explores(owner: str) -> bool:
    """Whether a discrete policy may explore under the current TorchRL exploration type
    (``tensordict.nn.interaction_type()``, set by ``torchrl.envs.utils.set_exploration_type`` and by collectors).

    ``None`` (no context) and ``RANDOM`` (the collectors' default): True, act as configured. ``DETERMINISTIC``
    and ``MODE``: False, greedy (argmax, no epsilon). ``MEAN`` and ``MEDIAN`` are undefined for a categorical
    action and raise ``ValueError`` naming ``owner``.
    """
    t = interaction_type()
    if t is None or t == InteractionType.RANDOM:
        return True
    if t in (InteractionType.DETERMINISTIC, InteractionType.MODE):
        return False
    raise ValueError(f"{owner}: exploration type {t.name} is not supported for discrete actions (a categorical "
                     "action has no mean or median); use DETERMINISTIC / MODE (greedy) or RANDOM")


class Baseline(Choice):
    """Policies that act without the planner (evaluation reports ``success_<label>`` for each)."""

    uvpn = "uvpn"  # softmax(beta A) of the UVPN advantage head
    gred = "gred"  # the GRED goal policy
    inverse = "inverse"  # the inverse model pointed at the goal (SPTM-style, no planner)
    model = "model"  # one-step greedy through the latent model toward the goal (modules.LatentModel; algo.model_space)
    random = "random"  # uniform actions

    @property
    def label(self) -> str:
        """The name in evaluation metrics (``success_uvpn_policy``, ``success_inverse_only``, ...)."""
        return {"uvpn": "uvpn_policy", "gred": "gred_policy", "inverse": "inverse_only", "model": "model_policy",
                "random": "random"}[self.value]


BASELINES = Baseline.names()


class GoalReachingPolicy(TensorDictModuleBase):
    """``pi(a | o, g) = softmax(beta * head(o, g))`` from any pair-scoring head (advantage, GRED policy, inverse).

    In keys: ``[observation_key, goal_key]``; out keys: ``[action_key]`` (int64 ``[*B]``). ``sample=False`` takes
    the argmax (evaluation); ``sample=True`` draws from the softmax; with probability ``epsilon`` the action is
    uniform (exploration in collectors). ``head=None`` is the uniform random policy over ``num_actions``.
    The head is a sub-module and ``epsilon`` a buffer, so collectors sync both to their workers.

    The TorchRL exploration type is honoured (:func:`explores`): under ``RANDOM`` (collectors' default) or outside
    any ``set_exploration_type`` block the policy acts as configured; under ``DETERMINISTIC`` or ``MODE`` it takes
    the argmax of the scores with no epsilon, whatever ``sample`` / ``epsilon`` say; ``MEAN`` / ``MEDIAN`` raise
    ``ValueError``. The random policy (``head=None``) has no mode: it stays uniform under every exploration type.
    """

    def __init__(self, head: TensorDictModuleBase | None, num_actions: int, *, beta: float = 1.0,
                 sample: bool = False, epsilon: float = 0.0, observation_key: NestedKey = "observation",
                 goal_key: NestedKey = "goal", action_key: NestedKey = "action") -> None:
        super().__init__()
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon!r}")
        if beta <= 0:
            raise ValueError(f"beta must be > 0, got {beta!r}")
        self.head, self.num_actions = head, int(num_actions)
        self.beta, self.sample = float(beta), bool(sample)
        # a buffer, so that collectors' weight sync carries it to the workers with the head's weights
        self.register_buffer("_epsilon", torch.tensor(float(epsilon)))
        self.in_keys = [observation_key, goal_key]
        self.out_keys = [action_key]

    @property
    def epsilon(self) -> float:
        return float(self._epsilon)

    @epsilon.setter
    def epsilon(self, value: float) -> None:
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {value!r}")
        self._epsilon.fill_(float(value))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs, goal = tensordict.get(self.in_keys[0]), tensordict.get(self.in_keys[1])
        shape = tensordict.batch_size
        if self.head is None:
            action = torch.randint(self.num_actions, shape, device=obs.device)
        else:
            explore = explores(type(self).__name__)
            scores = self.head.scores(obs, goal) * self.beta
            if self.sample and explore:
                action = torch.distributions.Categorical(logits=scores).sample()
            else:
                action = scores.argmax(-1)
            if explore and self._epsilon > 0:
                rand = torch.rand(shape, device=obs.device) < self._epsilon
                action = torch.where(rand, torch.randint(self.num_actions, shape, device=obs.device), action)
        tensordict.set(self.out_keys[0], action)
        return tensordict


def make_baseline_policy(name: str, *, advantage=None, goal_policy=None, inverse=None, model=None, num_actions: int,
                         **kwargs) -> GoalReachingPolicy:
    """``uvpn`` (advantage head), ``gred`` (goal policy), ``inverse`` (inverse model toward the goal), ``model``
    (the latent model's V-greedy scores toward the goal), ``random``."""
    name = Baseline.parse(name, "baseline policy")
    heads = {"uvpn": advantage, "gred": goal_policy, "inverse": inverse, "model": model, "random": None}
    if name != "random" and heads[name] is None:
        raise ValueError(f"policy {name!r} needs its network, which was not given")
    return GoalReachingPolicy(heads[name.value], num_actions, **kwargs)
