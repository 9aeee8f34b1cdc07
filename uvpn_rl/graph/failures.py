"""Traversal failures of the graph: pruning, persistent records by vertex id, blocked pairs, reports.

:class:`FailureRecordsMixin` of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`; the records themselves are an
:class:`~uvpn_rl.graph.records.EdgeRecords` (``self.records``).
"""

from __future__ import annotations

import numpy as np
import torch

from . import kernels as K


class FailureRecordsMixin:
    """``prune`` / ``record_success``, persistent vertex ids (``vertex_ids``, ``slots_of``), the records kept by
    id (``edge_record``, ``blocked_pairs``, ``has_failures``), reported traversals and walks, and the rule that
    keeps blocked pairs out after a rebuild (``_enforce_records``), of :class:`~uvpn_rl.graph.EpisodicMemoryGraph`
    (``fail_threshold``, ``persistent_pruning``, ``pruned_events``, ``restored_events``). Expects the edge state."""

    def prune(self, i, j, soft: bool | None = None) -> torch.Tensor:
        """The agent failed to traverse ``i->j``. Hard (``soft=False``): the edge(s) ``i->j`` are removed.
        Soft: the failure count grows and the edge is disabled once it reaches ``fail_threshold``;
        :meth:`record_success` restores it. ``soft=None`` means soft iff ``fail_threshold > 1``.
        With ``persistent_pruning`` the failure is also recorded for the vertices' persistent ids (see
        :mod:`uvpn_rl.graph.records`), so a metric-edge rebuild does not bring the edge back.
        Returns bool ``[E]``: an edge ``i->j`` existed."""
        i, j = self._slots(i, j)
        soft = self.fail_threshold > 1 if soft is None else bool(soft)
        a = self._arrays
        found = np.zeros(i.shape[0], bool)
        touched = set()
        for e in range(i.shape[0]):
            ks = np.nonzero(a["nbr"][i[e]] == j[e])[0]
            found[e] = ks.size > 0
            was_usable = bool((~a["dis"][i[e], ks]).any()) if ks.size else False
            recorded = self.records.fail(a["vid"][i[e]], a["vid"][j[e]]) if self.persistent_pruning else 0
            for k in ks:
                if soft:
                    a["fail"][i[e], k] = max(a["fail"][i[e], k] + 1, recorded)  # failures survive rebuilds
                    if a["fail"][i[e], k] >= self.fail_threshold:
                        a["dis"][i[e], k] = True
                else:
                    K.unlink_slot(*self._kargs(), i[e], k)
                    touched.add(int(i[e]))
            if was_usable and not bool((~a["dis"][i[e]][a["nbr"][i[e]] == j[e]]).any()):
                self.pruned_events += 1
        for u in touched:
            a["density"][u] = K.row_density(a["nbr"], a["wgt"], self.max_degree, u, self.density_p,
                                             self.density_eps)
        self._bump_edges()
        return torch.from_numpy(found)

    def record_success(self, i, j) -> None:
        """A traversal of ``i->j`` succeeded: reset its failure count and re-enable it (and, with
        ``persistent_pruning``, unblock the pair's record)."""
        i, j = self._slots(i, j)
        a = self._arrays
        for e in range(i.shape[0]):
            ks = a["nbr"][i[e]] == j[e]
            a["fail"][i[e], ks] = 0
            a["dis"][i[e], ks] = False
            if self.persistent_pruning and self.records.succeed(a["vid"][i[e]], a["vid"][j[e]]) >= self.fail_threshold:
                self.restored_events += 1
        self._bump_edges()

    def vertex_ids(self, index=None) -> torch.Tensor:
        """Persistent ids of the vertex slots (all, or ``index``); -1 for empty slots. Ids are never reused."""
        v = torch.from_numpy(self._arrays["vid"].copy())
        return v if index is None else v[torch.as_tensor(index)]

    def slots_of(self, ids) -> torch.Tensor:
        """The slot holding each persistent id (-1 where that vertex is no longer in the graph)."""
        ids = np.asarray(torch.as_tensor(ids).reshape(-1).numpy(), np.int64)
        a = self._arrays
        live = np.nonzero(a["live"])[0]
        out = np.full(ids.shape, -1, np.int64)
        if live.size and ids.size:
            vids = a["vid"][live]
            order = np.argsort(vids)
            sv = vids[order]
            pos = np.clip(np.searchsorted(sv, ids), 0, sv.size - 1)
            hit = sv[pos] == ids
            out[hit] = live[order][pos[hit]]
        return torch.from_numpy(out)

    def edge_record(self, i, j) -> tuple[int, int]:
        """``(failures, successes)`` recorded for traversals of the live vertices ``i -> j``."""
        i, j = self._slots(i, j)
        return self.records.get(self._arrays["vid"][i[0]], self._arrays["vid"][j[0]])

    def _forget_dead_records(self) -> None:
        a = self._arrays
        self.records.forget_dead(a["vid"][a["live"]])

    def blocked_pairs(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(src, dst)`` slots of the live vertex pairs whose traversal failures currently block their edge."""
        self._forget_dead_records()
        rec = self.records.blocked(self.fail_threshold)
        if not rec:
            e = torch.zeros(0, dtype=torch.int64)
            return e, e.clone()
        ids = torch.tensor([[u, v] for u, v, _ in rec], dtype=torch.int64)
        src, dst = self.slots_of(ids[:, 0]), self.slots_of(ids[:, 1])
        ok = (src >= 0) & (dst >= 0)
        return src[ok], dst[ok]

    @property
    def num_blocked_pairs(self) -> int:
        return int(self.blocked_pairs()[0].numel())

    def has_failures(self) -> bool:
        """Whether any traversal failure is on record: a pair's record, or a failure count on an edge."""
        return bool(self.records.blocked(1)) or bool(self._arrays["fail"].any())

    def report_walks(self, src_ids, dst_ids) -> int:
        """The agent walked ``u -> v`` (by persistent id): one env step led from the observation of vertex ``u``
        to that of ``v``, exactly. That is a traversal that succeeded, whatever the planner's attempts at it
        failed (the low level missed the move): a pair with failures on record is recorded as a success (failures
        reset, its edges re-enabled, unblocked); pairs without failures are left as they are (no record is
        made). Pairs whose vertices left the graph are ignored. Returns the number of pairs restored."""
        src, dst = self.slots_of(src_ids).numpy(), self.slots_of(dst_ids).numpy()
        ok = (src >= 0) & (dst >= 0) & (src != dst)
        if not ok.any():
            return 0
        a = self._arrays
        pairs = sorted({(int(u), int(v)) for u, v in zip(src[ok], dst[ok])})
        failed = [(u, v) for u, v in pairs
                  if self.records.get(a["vid"][u], a["vid"][v])[0] > 0
                  or bool((a["fail"][u][a["nbr"][u] == v] > 0).any())]
        if failed:
            f = np.asarray(failed, np.int64)
            self.record_success(f[:, 0], f[:, 1])
        return len(failed)

    def report_traversals(self, src_ids, dst_ids, success: bool) -> int:
        """Apply traversals reported by id (e.g. by collector workers acting on a snapshot of this graph):
        failures prune (and record) ``u -> v``, successes record it (restoring a blocked pair). Pairs whose
        vertices left the graph are ignored. Returns the number applied."""
        src, dst = self.slots_of(src_ids), self.slots_of(dst_ids)
        ok = ((src >= 0) & (dst >= 0) & (src != dst)).numpy()
        if not ok.any():
            return 0
        s, d = src.numpy()[ok], dst.numpy()[ok]
        if success:
            self.record_success(s, d)
        else:
            self.prune(s, d)
        return int(ok.sum())

    def _enforce_records(self) -> None:
        """Blocked pairs keep their metric edges out after a rebuild (hard mode: unlinked; soft: disabled)."""
        self._forget_dead_records()
        rec = self.records.blocked(self.fail_threshold)
        if not rec or not self.persistent_pruning:
            return
        ids = torch.tensor([[u, v] for u, v, _ in rec], dtype=torch.int64)
        src, dst = self.slots_of(ids[:, 0]).numpy(), self.slots_of(ids[:, 1]).numpy()
        a, M = self._arrays, self.max_degree
        touched = set()
        for (_, _, fails), u, v in zip(rec, src, dst):
            if u < 0 or v < 0:
                continue
            for k in np.nonzero(a["nbr"][u, :M] == v)[0]:
                if self.fail_threshold > 1:
                    a["dis"][u, k], a["fail"][u, k] = True, fails
                else:
                    K.unlink_slot(*self._kargs(), u, k)
                    touched.add(int(u))
        for u in touched:
            a["density"][u] = K.row_density(a["nbr"], a["wgt"], M, u, self.density_p, self.density_eps)
