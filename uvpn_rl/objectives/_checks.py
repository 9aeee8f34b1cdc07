"""Input validation shared by the uvpn_rl losses: every failure is a ValueError naming the bad value."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey


def get_key(td: TensorDictBase, key: NestedKey, what: str) -> torch.Tensor:
    value = td.get(key, None)
    if value is None:
        raise ValueError(f"{what}: the input tensordict has no entry {key!r} (keys: "
                         f"{sorted(map(str, td.keys(True, True)))})")
    return value


def check_finite(x: torch.Tensor, name: str) -> None:
    if not torch.is_floating_point(x):
        raise ValueError(f"{name} must be a floating tensor, got dtype {x.dtype}")
    if not bool(torch.isfinite(x).all()):
        bad = (~torch.isfinite(x)).nonzero()[0].tolist()
        raise ValueError(f"{name} holds non-finite values (first at index {bad}: {x[tuple(bad)].item()})")


def check_batch(x: torch.Tensor, batch_shape: torch.Size, name: str, ref: str) -> None:
    """``x`` must have exactly ``batch_shape`` (no trailing singleton, no broadcasting)."""
    if tuple(x.shape) != tuple(batch_shape):
        raise ValueError(f"{name} has shape {tuple(x.shape)} but must have shape {tuple(batch_shape)} to match {ref}; "
                         "uvpn_rl losses never broadcast (a [B, 1] tensor is not accepted for [B])")


def check_actions(action: torch.Tensor, num_actions: int, batch_shape: torch.Size, name: str = "action") -> None:
    if action.dtype in (torch.float16, torch.float32, torch.float64, torch.bfloat16, torch.bool):
        raise ValueError(f"{name} must be an integer index tensor (int64), got dtype {action.dtype}")
    check_batch(action, batch_shape, name, "the observation batch")
    if action.numel():
        lo, hi = int(action.min()), int(action.max())
        if lo < 0 or hi >= num_actions:
            raise ValueError(f"{name} holds values outside [0, {num_actions}): min {lo}, max {hi}")


REDUCTIONS = ("mean", "sum", "none")


def reduce(x: torch.Tensor, reduction: str, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Reduce a per-sample loss. ``"mean"`` / ``"sum"`` over the rows kept by ``mask`` (all rows without one; the
    mean of no row is 0). ``"none"`` returns ``x`` itself (its shape), with the rows dropped by ``mask`` set to 0:
    its sum equals the ``"sum"`` output and, without a mask, its mean the ``"mean"`` output."""
    if reduction == "none":
        return x if mask is None else torch.where(mask, x, torch.zeros((), dtype=x.dtype, device=x.device))
    if mask is not None:
        x = x[mask]
    if reduction == "mean":
        return x.mean() if x.numel() else x.sum()
    if reduction == "sum":
        return x.sum()
    raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")


def check_reduction(reduction: str) -> str:
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    return reduction
