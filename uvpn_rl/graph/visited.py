"""Visited-edge masks of the graph: one per planning query / env, read by the searches with ``mask_id``.

:class:`VisitedMasksMixin` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`.
"""

from __future__ import annotations

import numpy as np

from .indices import as_index


class VisitedMasksMixin:
    """``set_num_masks``, ``reset_visited`` and ``mark_visited`` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`
    (the masks are ``self._arrays["visited"]``, ``[num_masks, capacity, slots]``)."""

    def _mask_ids(self, mask_ids):
        if mask_ids is None:
            return np.arange(self.num_masks)
        m = as_index(mask_ids, "mask_id")
        if ((m < 0) | (m >= self.num_masks)).any():
            raise ValueError(f"mask_id {int(m[(m < 0) | (m >= self.num_masks)][0])} out of range "
                             f"[0, {self.num_masks})")
        return m

    def set_num_masks(self, n: int) -> None:
        """Resize the visited-edge masks to ``n`` (an int >= 1, else ``ValueError``); all masks are cleared.
        ``state_dict`` / ``dumps`` record the new count (a graph loads only a state with its own count)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"num_masks must be an int >= 1, got n={n!r}")
        self._arrays["visited"] = np.zeros((int(n), *self._arrays["nbr"].shape), bool)
        self.num_masks = int(n)

    def reset_visited(self, mask_ids=None) -> None:
        """Clear visited-edge masks (all, or the given ids): call when the goal is reset."""
        self._arrays["visited"][self._mask_ids(mask_ids)] = False

    def mark_visited(self, i, j, mask_id=0) -> None:
        """Mark the edge(s) ``i->j`` visited in mask ``mask_id`` (int or one per pair)."""
        i, j = self._slots(i, j)
        m = self._mask_ids(mask_id)
        if m.shape[0] == 1:
            m = np.repeat(m, i.shape[0])
        if m.shape[0] != i.shape[0]:
            raise ValueError(f"mask_id must be an int or have {i.shape[0]} entries")
        a = self._arrays
        for e in range(i.shape[0]):
            a["visited"][m[e], i[e], a["nbr"][i[e]] == j[e]] = True
