"""One timing helper for every ``time/`` metric: ``with timer("collect"): ...`` then ``timer.pop()``."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Iterator

__all__ = ["Timer", "matmul_gflops"]


class Timer:
    """Accumulates wall-clock seconds per phase; :meth:`pop` returns ``{"time/<phase>_s": seconds}`` and clears."""

    def __init__(self, prefix: str = "time") -> None:
        self.prefix = prefix
        self._totals: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._totals[name] = self._totals.get(name, 0.0) + time.perf_counter() - t0

    def pop(self) -> dict[str, float]:
        out = {f"{self.prefix}/{k}_s": v for k, v in self._totals.items()}
        self._totals.clear()
        return out


def matmul_gflops(n: int = 2048, reps: int = 10) -> float:
    """float32 GEMM rate of this machine (GFLOP/s, best of ``reps`` ``n x n`` products on torch's current
    threads): the figure printed beside every wall time, since machines of one kind differ several-fold."""
    import torch

    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n ** 3 / best / 1e9
