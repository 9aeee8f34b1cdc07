"""Pieces the batched goal-conditioned envs (the Maze, the streets) share: reward / done specs and seeding."""

from __future__ import annotations

import torch
from torchrl.data import Bounded, Categorical, Composite


def batch_size_1d(batch_size) -> torch.Size:
    """``[B]`` with ``B >= 1`` from an int or a sequence; anything else raises ``ValueError``."""
    if isinstance(batch_size, int):
        batch_size = (batch_size,)
    batch_size = torch.Size(batch_size)
    if len(batch_size) != 1 or batch_size[0] < 1:
        raise ValueError(f"batch_size must be [B] with B >= 1, got {list(batch_size)}")
    return batch_size


class GoalTaskMixin:
    """Reward ``success - 1`` in ``[-1, 0]``, ``done`` / ``terminated`` / ``truncated`` flags, and the env's own
    ``torch.Generator`` (``self.rng``) for start and goal draws."""

    def _set_task_specs(self) -> None:
        B, dev = self.batch_size, self.device
        self.reward_spec = Bounded(-1.0, 0.0, shape=(*B, 1), dtype=torch.float32, device=dev)
        flag = lambda: Categorical(2, shape=(*B, 1), dtype=torch.bool, device=dev)  # noqa: E731
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), shape=B, device=dev)

    def _set_seed(self, seed: int | None) -> None:
        self.rng = torch.Generator(device=self.device)
        if seed is not None:
            self.rng.manual_seed(int(seed))
