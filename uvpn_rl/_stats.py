"""Small statistics shared by the losses' diagnostics, evaluation and the figures."""

from __future__ import annotations

import numpy as np

__all__ = ["pearson"]


def pearson(a, b) -> float:
    """Pearson correlation of two equally long 1-D samples (arrays or tensors); NaN when undefined."""
    if hasattr(a, "detach"):
        a = a.detach().cpu().numpy()
    if hasattr(b, "detach"):
        b = b.detach().cpu().numpy()
    a, b = np.asarray(a, np.float64).reshape(-1), np.asarray(b, np.float64).reshape(-1)
    if a.size < 2 or a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])
