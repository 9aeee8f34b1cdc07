"""Index arguments of the graph's methods: integer vertex / mask indices as a flat int64 numpy array."""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["as_index"]


def as_index(x, name) -> np.ndarray:
    """``x`` (an int, a sequence, a numpy array or a tensor of integers) as a contiguous flat int64 array; a float
    or bool tensor, or a non-integer array, raises ``TypeError`` naming ``name``."""
    if isinstance(x, torch.Tensor):
        if x.dtype.is_floating_point or x.dtype == torch.bool:
            raise TypeError(f"{name} must be integer vertex indices, got dtype {x.dtype}")
        a = x.detach().cpu().numpy()
    else:
        a = np.asarray(x)
        if a.dtype.kind not in "iu":
            raise TypeError(f"{name} must be integer vertex indices, got {x!r}")
    return np.ascontiguousarray(a.reshape(-1).astype(np.int64))
