"""One timing helper for every ``time/`` metric: ``with timer("collect"): ...`` then ``timer.pop()``."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Iterator

__all__ = ["Timer"]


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
