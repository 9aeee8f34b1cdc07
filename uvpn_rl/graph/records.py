"""What the agent learned about edges, kept by persistent vertex identity (paper 2.3, causal structure learning).

Vertex slots are reused after eviction, so the graph gives every inserted vertex a persistent id
(:meth:`EpisodicMemoryGraph.vertex_ids`) and keeps, per directed id pair ``(u, v)``, the failures and successes of
traversals ``u -> v``. A pair is *blocked* while its failures reach the graph's ``fail_threshold``: metric-edge
rebuilds then never recreate the edge (hard mode, ``fail_threshold == 1``: not linked; soft mode: linked
disabled). A success resets the failures and unblocks it. A record is forgotten once either vertex is evicted.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["EdgeRecords"]


class EdgeRecords:
    """``(src_id, dst_id) -> [failures, successes]``; saved as an int64 ``[R, 4]`` tensor."""

    def __init__(self) -> None:
        self._r: dict[tuple[int, int], list[int]] = {}

    def __len__(self) -> int:
        return len(self._r)

    def get(self, u: int, v: int) -> tuple[int, int]:
        rec = self._r.get((int(u), int(v)))
        return (rec[0], rec[1]) if rec is not None else (0, 0)

    def items(self):
        """``((src_id, dst_id), [failures, successes])`` of every record (a view: do not change it)."""
        return self._r.items()

    def fail(self, u: int, v: int) -> int:
        """One more failure of ``u -> v``; returns the failure count."""
        rec = self._r.setdefault((int(u), int(v)), [0, 0])
        rec[0] += 1
        return rec[0]

    def succeed(self, u: int, v: int) -> int:
        """A success of ``u -> v`` (failures reset); returns the failure count it had."""
        rec = self._r.setdefault((int(u), int(v)), [0, 0])
        before, rec[0] = rec[0], 0
        rec[1] += 1
        return before

    def blocked(self, threshold: int) -> list[tuple[int, int, int]]:
        """``(src_id, dst_id, failures)`` of the pairs with at least ``threshold`` failures."""
        return [(u, v, r[0]) for (u, v), r in self._r.items() if r[0] >= threshold]

    def forget_dead(self, alive_ids: np.ndarray) -> int:
        """Drop the records of pairs whose vertices are not all in ``alive_ids``; returns how many."""
        alive = set(int(x) for x in alive_ids)
        dead = [k for k in self._r if k[0] not in alive or k[1] not in alive]
        for k in dead:
            del self._r[k]
        return len(dead)

    def to_tensor(self) -> torch.Tensor:
        if not self._r:
            return torch.zeros(0, 4, dtype=torch.int64)
        return torch.tensor([[u, v, r[0], r[1]] for (u, v), r in self._r.items()], dtype=torch.int64)

    def load_tensor(self, t) -> None:
        t = torch.as_tensor(t).reshape(-1, 4).tolist()
        self._r = {(int(u), int(v)): [int(f), int(s)] for u, v, f, s in t}
