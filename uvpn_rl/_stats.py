"""Small statistics shared by the losses' diagnostics, evaluation and the figures."""

from __future__ import annotations

import numpy as np

__all__ = ["pearson", "steps_array", "success_curve"]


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


def steps_array(steps) -> np.ndarray:
    """Per-episode first-arrival steps (``None`` / NaN: never arrived) as float64 with NaN for failures."""
    return np.array([np.nan if v is None else float(v) for v in steps], dtype=np.float64)


def success_curve(steps, max_steps: int) -> np.ndarray:
    """float64 ``[max_steps]``: entry ``k - 1`` is the share of episodes that reached the goal within ``k`` steps
    (``steps``: per-episode first-arrival step, ``None`` or NaN for an episode that never arrived)."""
    a = steps_array(steps)
    if a.size == 0:
        return np.full(int(max_steps), np.nan)
    ks = np.arange(1, int(max_steps) + 1)
    reached = np.where(np.isfinite(a), a, np.inf)
    return (reached[None, :] <= ks[:, None]).mean(1)
