"""Stress test of the episodic memory graph: random operations with invariants and oracle search checked.

    python scripts/stress_graph.py --ops 1000000 --seed 0 --out results/stress_graph.json
    python scripts/stress_graph.py --ops 10000 --capacity 200 --r-max 0.7   # what the test suite runs

Fixed mix, so runs compare: a graph of ``--capacity`` (1000) slots, embeddings of ``--dim`` (8), max_degree 16,
trajectory_degree 2, hard pruning mode (``fail_threshold=1``), density eviction (``p=2``) through a TorchRL
``TensorDictReplayBuffer``. It is first filled past capacity (eviction runs from then on); then every operation
is drawn uniformly from

- ``insert_batch``: ``rb.extend`` of 2..64 rows, one to three interleaved episodes (random walks, consecutive
  steps, so trajectory edges appear, sometimes with a gap);
- ``insert_one``: ``rb.add`` of the next step of an episode;
- ``remove``: ``graph.remove_vertex`` of 1..3 live vertices;
- ``prune_soft`` / ``prune_hard``: ``graph.prune(i, j, soft=...)`` of 1..3 pairs (mostly existing edges);
- ``restore``: ``graph.record_success`` of 1..3 pairs (mostly blocked ones);
- ``rebuild``: ``graph.rebuild_metric_edges()``, half the time with perturbed embeddings;
- ``dumps_loads``: ``rb.dumps`` into a temporary directory, ``loads`` into a fresh buffer (arrays, vertex data,
  records and bookkeeping compared), and the run goes on with the loaded one.

After every operation :func:`uvpn_rl.graph.invariants.check_invariants` runs (plus per-operation checks: the
densest vertex is the one evicted, a new vertex links to its nearest live vertices, pruned edges are gone or
disabled, restored ones usable, ...). Every ``--oracle-every`` (100) operations, ``graph.plan`` with
``"dijkstra"`` and ``"bfs"`` on random live (start, goal) pairs is compared with scipy's Dijkstra on
``graph.edge_list()`` (reachability, path lengths, hop counts, valid paths), as are ``shortest_lengths_from``
and the ``GoalPairSampler`` targets; ``queries_checked`` counts the (start, goal) pairs compared.

Prints a short table and any violation (with the operation index: ``--ops <index + 1> --seed S`` replays the
run up to it); writes a flat JSON object with ``ops``, ``ops_per_s``, ``violations`` (a count),
``queries_checked``, ``wall_time_s``, ``seed``, ``capacity`` and ``dim``. Exit code 1 if any violation.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import shutil
import sys
import tempfile
import time
import traceback
from collections import deque
from pathlib import Path

import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from tensordict import TensorDict

OPS = ("insert_batch", "insert_one", "remove", "prune_soft", "prune_hard", "restore", "rebuild", "dumps_loads")
KNN_TOL = 1e-5  # relative tolerance of the nearest-neighbour checks (float32 ranking vs exact float64 distances)
LEN_RTOL = 1e-9  # path lengths vs scipy


class Stress:
    """One stress run: the replay buffer / graph, the episode generators and the checks."""

    def __init__(self, seed: int = 0, capacity: int = 1000, dim: int = 8, *, max_degree: int = 16,
                 trajectory_degree: int = 2, r_max: float = 0.55, fail_threshold: int = 1, queries: int = 8,
                 oracle_every: int = 100, max_print: int = 20, verbose: bool = True):
        self.seed, self.capacity, self.dim = int(seed), int(capacity), int(dim)
        self.max_degree, self.trajectory_degree = int(max_degree), int(trajectory_degree)
        self.r_max, self.fail_threshold = float(r_max), int(fail_threshold)
        self.queries, self.oracle_every = int(queries), int(oracle_every)
        self.max_print, self.verbose = int(max_print), bool(verbose)
        self.rng = np.random.default_rng(self.seed)
        torch.manual_seed(self.seed)  # the sampler draws with torch's generator
        self.violations = 0
        self.queries_checked = 0
        self.details: list[str] = []
        self.history: deque = deque(maxlen=12)
        self.op_index = -1
        self.op_name = "fill"
        self.op_time = {k: 0.0 for k in OPS}
        self.op_count = {k: 0 for k in OPS}
        self.check_time = 0.0
        self.oracle_time = 0.0
        self.stats = {"evictions": 0, "reachable": 0, "blocked_max": 0, "metric_edges": 0, "traj_edges": 0,
                      "samples": 0, "sampler_empty": 0}
        # episodes: random walks in [0, 1]^dim; episode id -> [position, next step, persistent id of the last
        # inserted step (-1: not stored), that step, step size]
        self.next_episode = 0
        self.episodes: dict[int, list] = {}
        for _ in range(6):
            self._new_episode()
        self._tmp_root = Path(tempfile.mkdtemp(prefix="stress_graph_",
                                               dir="/dev/shm" if Path("/dev/shm").is_dir() else None))
        self.rb = self.make_rb()

    # ------------------------------------------------------------------------------------------ building
    def make_rb(self):
        from torchrl.data import TensorDictReplayBuffer

        from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler

        g = EpisodicMemoryGraph(self.capacity, max_degree=self.max_degree, trajectory_degree=self.trajectory_degree,
                                r_max=self.r_max, fail_threshold=self.fail_threshold)
        return TensorDictReplayBuffer(storage=g, writer=DensityEvictionWriter(p=2.0),
                                      sampler=GoalPairSampler(sources_per_batch=2, all_pairs_max_vertices=0),
                                      batch_size=16)

    @property
    def g(self):
        return self.rb.storage

    def _new_episode(self, replace: int | None = None) -> int:
        if replace is not None:
            del self.episodes[replace]
        e = self.next_episode
        self.next_episode += 1
        sigma = float(np.exp(self.rng.uniform(np.log(0.02), np.log(0.2))))  # slow walkers cluster, fast ones spread
        self.episodes[e] = [self.rng.uniform(0, 1, self.dim), 0, -1, -10, sigma]
        return e

    def _segment(self, n: int):
        """``n`` consecutive steps of one episode: (episode, steps, embeddings [n, dim])."""
        e = int(self.rng.choice(list(self.episodes)))
        if self.rng.random() < 0.05:
            e = self._new_episode(replace=e)
        ep = self.episodes[e]
        if self.rng.random() < 0.1:
            ep[1] += 1  # a gap: no trajectory edge to the previous step
        y = ep[0] + np.cumsum(self.rng.normal(0, ep[4], (n, self.dim)), 0)
        pos = 1 - np.abs(1 - np.mod(y, 2))  # the walk reflected into [0, 1]
        ep[0] = pos[-1]
        steps = np.arange(ep[1], ep[1] + n)
        ep[1] += n
        return e, steps, pos

    def _rows(self, n: int) -> TensorDict:
        """A batch of ``n`` rows from one to three episodes, interleaved (each keeps its step order)."""
        parts = int(self.rng.integers(1, 4)) if n >= 3 else 1
        cuts = np.sort(self.rng.choice(np.arange(1, n), parts - 1, replace=False)) if parts > 1 else []
        sizes = np.diff(np.concatenate([[0], cuts, [n]])).astype(int)
        eps, sts, embs = [], [], []
        for m in sizes:
            e, s, x = self._segment(int(m))
            eps.append(np.full(m, e))
            sts.append(s)
            embs.append(x)
        # a random merge that keeps each episode's step order: sorted random keys per part, one stable argsort
        order = np.argsort(np.concatenate([np.sort(self.rng.random(int(m))) for m in sizes]), kind="stable")
        ep, st, emb = np.concatenate(eps)[order], np.concatenate(sts)[order], np.concatenate(embs)[order]
        return TensorDict(embedding=torch.from_numpy(emb.astype(np.float32)), episode=torch.from_numpy(ep),
                          step=torch.from_numpy(st), action=torch.from_numpy(self.rng.integers(0, 8, n)),
                          batch_size=[n])

    # ------------------------------------------------------------------------------------------ reporting
    def violation(self, what: str) -> None:
        self.violations += 1
        msg = f"op #{self.op_index} ({self.op_name}): {what}"
        if len(self.details) < 200:
            self.details.append(msg)
        if self.verbose and self.violations <= self.max_print:
            print("VIOLATION", msg, flush=True)
            if self.violations == 1:
                print("  recent operations:", flush=True)
                for h in self.history:
                    print("   ", h, flush=True)
                print(f"  replay up to it: python scripts/stress_graph.py --ops {self.op_index + 1} "
                      f"--seed {self.seed} --capacity {self.capacity} --dim {self.dim}", flush=True)

    def check(self, cond, what) -> bool:
        if not cond:
            self.violation(what() if callable(what) else what)
        return bool(cond)

    def invariants(self, **kw) -> None:
        from uvpn_rl.graph.invariants import check_invariants

        t0 = time.perf_counter()
        for m in check_invariants(self.g, weights_match_embeddings=True, blocked_any_kind=True, **kw):
            self.violation(m)
        self.check_time += time.perf_counter() - t0

    # ------------------------------------------------------------------------------------------ helpers
    def _live(self) -> np.ndarray:
        return self.g.live_indices().numpy()

    def _emb64(self) -> np.ndarray:
        return self.g.vertex_data("embedding").numpy().astype(np.float64)

    def _knn_check(self, u: int, what: str, exclude=()) -> None:
        """The metric out-edges of ``u`` are its ``max_degree`` nearest live vertices within (r_min, r_max)
        (less ``exclude``: blocked destinations unlinked by a rebuild), up to near ties."""
        g, a, M = self.g, self.g._arrays, self.max_degree
        emb = self._emb64()
        live = self._live()
        others = live[live != u]
        d = np.sqrt(((emb[others] - emb[u]) ** 2).sum(1))
        keep = (d > g.r_min) & (d < g.r_max)
        cand, cd = others[keep], d[keep]
        o = np.argsort(cd, kind="stable")
        cand, cd = cand[o], cd[o]
        dM = cd[M - 1] if cd.size >= M else math.inf
        row = a["nbr"][u, :M]
        have = set(int(v) for v in row[row >= 0])
        tol = KNN_TOL * (1.0 + (dM if math.isfinite(dM) else g.r_max))
        dist_of = dict(zip(cand.tolist(), cd.tolist()))
        for v in have:
            dv = dist_of.get(v, float(np.sqrt(((emb[v] - emb[u]) ** 2).sum())))
            if not dv <= dM + tol:
                self.violation(f"{what}: metric neighbour {u} -> {v} at {dv!r} is farther than the "
                               f"{M}-th nearest live vertex in range ({dM!r})")
        ex = set(int(x) for x in exclude)
        for v, dv in zip(cand[:M].tolist(), cd[:M].tolist()):
            if v in have or v in ex or dv >= dM - tol or dv >= g.r_max - tol:
                continue
            self.violation(f"{what}: vertex {u} lacks a metric edge to its near neighbour {v} at {dv!r} "
                           f"({len(have)} metric edges, {M}-th nearest at {dM!r})")

    def _pairs(self, n: int, edge_share: float = 0.85):
        """Up to ``n`` distinct (i, j) live pairs, i != j: mostly existing edges, else random live pairs."""
        src, dst, _, _ = self.g.edge_list(include_disabled=True)
        live = self._live()
        out = set()
        for _ in range(n):
            if src.numel() and self.rng.random() < edge_share:
                e = int(self.rng.integers(0, src.numel()))
                out.add((int(src[e]), int(dst[e])))
            elif live.size >= 2:
                i, j = self.rng.choice(live, 2, replace=False)
                out.add((int(i), int(j)))
        out = sorted(out)
        return np.array([p[0] for p in out], np.int64), np.array([p[1] for p in out], np.int64)

    def _edges_between(self, i: int, j: int) -> np.ndarray:
        return np.nonzero(self.g._arrays["nbr"][i] == j)[0]

    # ------------------------------------------------------------------------------------------ operations
    def fill(self) -> None:
        """Fill the graph past capacity (eviction runs from then on); not counted as operations."""
        n = 0
        while n < self.capacity + self.capacity // 5:
            b = int(min(64, self.capacity + self.capacity // 5 - n))
            self._extend(self._rows(b))
            n += b
        self.invariants()

    def _extend(self, td: TensorDict):
        g = self.g
        n0 = g.num_vertices
        max_vid = g._next_vid
        idx = self.rb.extend(td).numpy()
        B = td.shape[0]
        live = g._arrays["live"]
        ok = idx >= 0
        self.check(idx.shape == (B,), f"extend returned shape {idx.shape} for {B} rows")
        self.check(np.unique(idx[ok]).size == ok.sum(), "extend returned a slot twice")
        self.check(live[idx[ok]].all(), "extend returned a dead slot")
        self.check(g.num_vertices == min(self.capacity, n0 + B),
                   lambda: f"num_vertices {g.num_vertices} != min(capacity, {n0} + {B})")
        self.check(ok[-1], "the last row of a batch was not stored")
        emb = g.vertex_data("embedding")
        self.check(torch.equal(emb[torch.from_numpy(idx[ok])], td["embedding"][torch.from_numpy(ok)]),
                   "stored embeddings differ from the inserted rows")
        vids = g._arrays["vid"][idx[ok]]
        self.check((vids >= max_vid).all(), "an inserted vertex got an old persistent id")
        ev = g._last_evicted.numpy()
        self.stats["evictions"] += int((ev >= 0).sum())
        # trajectory edges: each stored row whose previous step (same episode) is still live has prev -> row
        ep, st = td["episode"].numpy(), td["step"].numpy()
        last = {e: (v[2], v[3]) for e, v in self.episodes.items()}
        a = g._arrays
        pred = np.full(B, -1, np.int64)  # persistent id of each row's previous step, if it was stored
        for r in range(B):
            e, s = int(ep[r]), int(idx[r])
            pv, ps = last.get(e, (-1, -10))
            if pv >= 0 and ps == int(st[r]) - 1:
                pred[r] = pv
            last[e] = (int(a["vid"][s]) if s >= 0 else -1, int(st[r]))
        ps_ = g.slots_of(pred).numpy()
        for r in np.nonzero((pred >= 0) & (ps_ >= 0) & ok)[0]:
            p, s = int(ps_[r]), int(idx[r])
            k = np.nonzero((a["nbr"][p] == s) & (a["kind"][p] == 1))[0]
            self.check(k.size == 1, lambda: f"no trajectory edge {p} -> {s} (episode {int(ep[r])}, steps "
                                             f"{int(st[r]) - 1} -> {int(st[r])})")
        for e, (v, t) in last.items():
            if e in self.episodes:
                self.episodes[e][2:4] = [v, t]
        # the last row linked to its nearest live vertices (nothing changed after it)
        self._knn_check(int(idx[-1]), "insert (last row of a batch)")
        return idx

    def op_insert_batch(self) -> str:
        n = int(self.rng.integers(2, 65))
        self._extend(self._rows(n))
        return f"insert_batch n={n}"

    def op_insert_one(self) -> str:
        g = self.g
        full = g.num_vertices == self.capacity
        dens = g.density.copy()
        live0 = g._arrays["live"].copy()
        td = self._rows(1)
        e = int(td["episode"][0])
        pv, pst = self.episodes[e][2], self.episodes[e][3]
        s = self.rb.add(td[0])
        ev = int(g._last_evicted[0])
        a = g._arrays
        if full:
            want = int(np.nonzero(live0)[0][np.argmax(dens[live0])])
            self.check(ev == want, lambda: f"evicted {ev}, the densest live vertex is {want} "
                                           f"({dens[ev] if ev >= 0 else None!r} vs {dens[want]!r})")
            self.check(s == ev, f"the new vertex went to slot {s}, not the evicted slot {ev}")
            self.stats["evictions"] += 1
        else:
            self.check(ev == -1 and not live0[s], f"insert into a non-full graph evicted {ev} / reused live {s}")
        self.check(a["live"][s] and torch.equal(g.vertex_data("embedding")[s], td["embedding"][0]),
                   "the inserted vertex is not stored")
        self._knn_check(s, "insert_one")
        # reverse metric edges t -> s: present unless t's metric row was full of nearer neighbours
        M = self.max_degree
        for t in a["nbr"][s, :M][a["nbr"][s, :M] >= 0]:
            row = a["nbr"][t, :M]
            if not (row == s).any():
                w = a["wgt"][s][a["nbr"][s] == t].min()
                self.check((row >= 0).all() and a["wgt"][t, :M].max() <= w,
                           lambda: f"no reverse metric edge {t} -> {s} although {t}'s row is not full of nearer "
                                   f"neighbours")
        # trajectory edge from the previous step
        p = int(g.slots_of([pv])[0]) if pv >= 0 and pst == int(td["step"][0]) - 1 else -1
        if p >= 0:
            k = np.nonzero((a["nbr"][p] == s) & (a["kind"][p] == 1))[0]
            self.check(k.size == 1 and a["act"][p, k[0]] == a["vert_action"][p],
                       lambda: f"no trajectory edge {p} -> {s} carrying {p}'s action")
        self.episodes[e][2:4] = [int(a["vid"][s]), int(td["step"][0])]
        return f"insert_one slot={s} evicted={ev}"

    def op_remove(self) -> str:
        g = self.g
        live = self._live()
        if live.size <= 2:
            return "remove skipped"
        n = int(self.rng.integers(1, 4))
        idx = self.rng.choice(live, n, replace=self.rng.random() < 0.2)  # sometimes a slot twice
        vids = g._arrays["vid"][idx].copy()
        n0 = g.num_vertices
        g.remove_vertex(torch.from_numpy(idx))
        a = g._arrays
        self.check(not a["live"][idx].any() and (a["vid"][idx] == -1).all(), "removed slots still live / keep ids")
        self.check((g.slots_of(vids) == -1).all(), "slots_of finds a removed vertex")
        self.check(g.num_vertices == n0 - np.unique(idx).size, "num_vertices did not drop by the removed count")
        self.check(not np.isin(a["nbr"], idx).any(), "an edge still points to a removed vertex")
        return f"remove {idx.tolist()}"

    def _prune(self, soft: bool) -> str:
        g = self.g
        i, j = self._pairs(int(self.rng.integers(1, 4)))
        if i.size == 0:
            return "prune skipped"
        a = g._arrays
        before = [self._edges_between(u, v) for u, v in zip(i, j)]
        existed = np.array([ks.size > 0 for ks in before])
        rec0 = [g.edge_record(int(u), int(v))[0] for u, v in zip(i, j)]
        usable0 = g.edge_usable(i, j)
        ev0 = g.pruned_events
        found = g.prune(i, j, soft=soft).numpy()
        self.check(np.array_equal(found, existed), f"prune returned {found.tolist()}, edges existed "
                                                   f"{existed.tolist()}")
        for q, (u, v) in enumerate(zip(i.tolist(), j.tolist())):
            ks = self._edges_between(u, v)
            if soft:
                self.check(np.array_equal(ks, before[q]), f"soft prune changed the edges {u} -> {v}")
                if ks.size and rec0[q] + 1 >= self.fail_threshold:
                    self.check(a["dis"][u, ks].all(), f"soft prune left {u} -> {v} enabled")
            else:
                self.check(ks.size == 0, f"hard prune left an edge {u} -> {v}")
            self.check(g.edge_record(u, v)[0] == rec0[q] + 1, f"the failure record of {u} -> {v} did not grow")
        usable1 = g.edge_usable(i, j)
        self.check(g.pruned_events - ev0 == int((usable0 & ~usable1).sum()), "pruned_events miscounted")
        return f"prune soft={soft} {list(zip(i.tolist(), j.tolist()))}"

    def op_prune_soft(self) -> str:
        return self._prune(True)

    def op_prune_hard(self) -> str:
        return self._prune(False)

    def op_restore(self) -> str:
        g = self.g
        bs, bd = g.blocked_pairs()
        n = int(self.rng.integers(1, 4))
        pairs = set()
        if bs.numel() and self.rng.random() < 0.7:
            for e in self.rng.integers(0, bs.numel(), n):
                pairs.add((int(bs[e]), int(bd[e])))
        else:
            i, j = self._pairs(n, edge_share=0.9)
            pairs.update(zip(i.tolist(), j.tolist()))
        if not pairs:
            return "restore skipped"
        pairs = sorted(pairs)
        i = np.array([p[0] for p in pairs], np.int64)
        j = np.array([p[1] for p in pairs], np.int64)
        was_blocked = [g.edge_record(u, v)[0] >= self.fail_threshold for u, v in pairs]
        succ0 = [g.edge_record(u, v)[1] for u, v in pairs]
        r0 = g.restored_events
        g.record_success(i, j)
        a = g._arrays
        for q, (u, v) in enumerate(pairs):
            ks = self._edges_between(u, v)
            self.check(not a["dis"][u, ks].any() and not a["fail"][u, ks].any(),
                       f"record_success left {u} -> {v} disabled / with failures")
            self.check(g.edge_record(u, v) == (0, succ0[q] + 1), f"record of {u} -> {v} not reset")
        self.check(g.restored_events - r0 == sum(was_blocked), "restored_events miscounted")
        bs, bd = g.blocked_pairs()
        now = set(zip(bs.tolist(), bd.tolist()))
        self.check(not (now & set(pairs)), "a restored pair is still blocked")
        return f"restore {pairs}"

    def op_rebuild(self) -> str:
        g = self.g
        a = g._arrays
        M = self.max_degree
        live = self._live()
        new = None
        form = "same"
        if self.rng.random() < 0.5:
            emb = g.vertex_data("embedding")
            if self.rng.random() < 0.6:
                x = emb[torch.from_numpy(live)] + torch.randn(live.size, self.dim) * 0.01
                form = "live"
            else:
                x = emb.clone() + torch.randn(self.capacity, self.dim) * 0.01
                form = "capacity"
            new = x.clamp_(0, 1).float()
        reserved0 = {k: a[k][:, M:].copy() for k in ("nbr", "act", "kind", "dis", "fail")}
        g.rebuild_metric_edges(new)
        if new is not None:
            stored = g.vertex_data("embedding")[torch.from_numpy(live)]
            want = new if form == "live" else new[torch.from_numpy(live)]
            self.check(torch.equal(stored, want), "rebuild did not store the new embeddings")
        for k, v in reserved0.items():
            self.check(np.array_equal(a[k][:, M:], v), f"rebuild changed the reserved slots' {k!r}")
        # the metric edges are the nearest neighbours, less the blocked pairs (hard mode: unlinked)
        from uvpn_rl.graph.invariants import blocked_pairs_readonly

        bs, bd = blocked_pairs_readonly(g)
        for u in self.rng.choice(live, min(8, live.size), replace=False):
            self._knn_check(int(u), "rebuild", exclude=bd[bs == u] if self.fail_threshold == 1 else ())
        return f"rebuild new_embeddings={form}"

    def op_dumps_loads(self) -> str:
        g, rb = self.g, self.rb
        d = self._tmp_root / f"rb_{self.op_index}"
        rb.dumps(d)
        rb2 = self.make_rb()
        rb2.loads(d)
        shutil.rmtree(d, ignore_errors=True)
        g2 = rb2.storage
        for k, v in g._arrays.items():
            w = g2._arrays.get(k)
            self.check(w is not None and w.dtype == v.dtype and np.array_equal(v, w),
                       f"array {k!r} differs after dumps/loads")
        keys = sorted(map(str, g.vertex_keys()))
        self.check(keys == sorted(map(str, g2.vertex_keys())), "vertex keys differ after dumps/loads")
        for k in g.vertex_keys():
            self.check(torch.equal(g.vertex_data(k), g2.vertex_data(k)), f"vertex data {k!r} differs after loads")
        self.check(torch.equal(g.records.to_tensor(), g2.records.to_tensor()), "edge records differ after loads")
        for k in ("_next_vid", "pruned_events", "restored_events", "num_vertices", "density_p", "density_eps",
                  "persistent_pruning"):
            self.check(getattr(g, k) == getattr(g2, k), f"{k} differs after loads")
        self.check(g2.edge_version == g.edge_version + 1, "edge_version not bumped by loads")
        self.check(len(g2) == len(g), f"len differs after loads ({len(g)} vs {len(g2)})")
        self.check(g2._traj_index == g._traj_index, "the (episode, step) index differs after loads")
        self.check((rb2.writer._write_count, rb2.writer._cursor) == (rb.writer._write_count, rb.writer._cursor),
                   "writer state differs after loads")
        self.rb = rb2
        return "dumps_loads"

    # ------------------------------------------------------------------------------------------ oracle
    def oracle(self) -> None:
        """Planner, single-source Dijkstra and sampler targets vs scipy on ``graph.edge_list()``."""
        t0 = time.perf_counter()
        g = self.g
        live = self._live()
        if live.size < 2:
            return
        N = self.capacity
        src, dst, w, _ = g.edge_list()  # enabled edges
        src, dst, w = src.numpy(), dst.numpy(), w.numpy()
        keep = np.isfinite(w)
        src, dst, w = src[keep], dst[keep], w[keep]
        o = np.lexsort((w, dst, src))  # parallel edges (metric + trajectory): the lightest
        src, dst, w = src[o], dst[o], w[o]
        first = np.ones(src.size, bool)
        first[1:] = (src[1:] != src[:-1]) | (dst[1:] != dst[:-1])
        src, dst, w = src[first], dst[first], w[first]
        self.check((w > 0).all(), "an enabled edge of weight 0 (the scipy oracle cannot represent it)")
        G = csr_matrix((w, (src, dst)), shape=(N, N))
        Q = self.queries
        s = self.rng.choice(live, Q)
        t = self.rng.choice(live, Q)
        t[0] = s[0]  # one query to itself
        us, inv = np.unique(s, return_inverse=True)
        dist = dijkstra(G, directed=True, indices=us)
        hops = dijkstra(G, directed=True, indices=us, unweighted=True)
        dq, hq = dist[inv, t], hops[inv, t]
        for prio, want in (("dijkstra", dq), ("bfs", hq)):
            res = g.plan(torch.from_numpy(s), torch.from_numpy(t), priority=prio)
            one = g.plan(int(s[1]), int(t[1]), priority=prio)  # the serial kernel (<= 2 queries)
            self.check(bool(one["reachable"][0]) == bool(res["reachable"][1])
                       and (not bool(one["reachable"][0])
                            or math.isclose(float(one["path_length"][0]), float(res["path_length"][1]),
                                            rel_tol=LEN_RTOL)),
                       f"plan({prio}) of one query differs from the same query in a batch")
            if prio == "dijkstra":  # paths longer than the first pass's buffer take the rerun branch
                from uvpn_rl.graph.search import plan as _plan

                small = _plan(g, torch.from_numpy(s), torch.from_numpy(t), priority=prio, path_capacity=2)
                self.check(all(torch.equal(small[k], res[k]) for k in ("path", "path_hops", "path_length",
                                                                        "reachable")),
                           "plan with a 2-vertex path buffer (rerun of the long paths) differs")
            reach = res["reachable"].numpy()
            for q in range(Q):
                sq, tq = int(s[q]), int(t[q])
                if not self.check(reach[q] == np.isfinite(want[q]),
                                  f"plan({prio}) {sq} -> {tq}: reachable={bool(reach[q])}, scipy "
                                  f"{'reachable' if np.isfinite(want[q]) else 'unreachable'}"):
                    continue
                if not reach[q]:
                    self.check(int(res["path_hops"][q]) == -1 and math.isinf(float(res["path_length"][q])),
                               f"plan({prio}) {sq} -> {tq}: unreachable with hops/length set")
                    continue
                hop = int(res["path_hops"][q])
                path = res["path"][q, :hop + 1].numpy()
                length = float(res["path_length"][q])
                self.check(path[0] == sq and path[-1] == tq and np.unique(path).size == path.size
                           and (res["path"][q, hop + 1:] == -1).all(),
                           f"plan({prio}) {sq} -> {tq}: bad path {path.tolist()}")
                if hop:
                    self.check(g.edge_usable(path[:-1], path[1:]).all(),
                               f"plan({prio}) {sq} -> {tq}: path uses a missing / disabled edge")
                pw = float(g.path_edge_weights(path).sum())
                self.check(math.isclose(pw, length, rel_tol=LEN_RTOL, abs_tol=1e-12),
                           f"plan({prio}) {sq} -> {tq}: path_length {length!r} != sum of its edges {pw!r}")
                if prio == "dijkstra":
                    self.check(math.isclose(length, float(want[q]), rel_tol=LEN_RTOL, abs_tol=1e-12),
                               f"plan(dijkstra) {sq} -> {tq}: length {length!r}, scipy {float(want[q])!r}")
                    self.stats["reachable"] += 1
                else:
                    self.check(hop == int(want[q]), f"plan(bfs) {sq} -> {tq}: {hop} hops, scipy {int(want[q])}")
        self.queries_checked += Q
        # full single-source Dijkstra
        d2, h2, _ = g.shortest_lengths_from(torch.from_numpy(us))
        fin = np.isfinite(dist)
        self.check(np.array_equal(np.isfinite(d2), fin)
                   and np.allclose(d2[fin], dist[fin], rtol=LEN_RTOL, atol=1e-12),
                   "shortest_lengths_from differs from scipy")
        self.check(((h2 >= hops) | ~fin).all(), "shortest_lengths_from reports fewer hops than BFS")
        # sampler targets
        if src.size:
            try:
                start, info = self.rb.sampler.sample(g, 16)
            except RuntimeError:  # no reachable pair from the sampled sources: allowed (documented)
                self.stats["sampler_empty"] += 1
            else:
                ss, gg = start.numpy(), info["goal_index"].numpy()
                dd = dijkstra(G, directed=True, indices=np.unique(ss))
                row = np.searchsorted(np.unique(ss), ss)
                want = dd[row, gg]
                got = info["target_length"].numpy()
                self.check(np.isfinite(want).all() and (ss != gg).all()
                           and np.allclose(got, want.astype(np.float32), rtol=1e-6),
                           "GoalPairSampler targets differ from scipy")
                self.stats["samples"] += 16
        # public blocked_pairs (forgets dead records) == the read-only view
        from uvpn_rl.graph.invariants import blocked_pairs_readonly

        bs, bd = blocked_pairs_readonly(g)
        ps, pd = g.blocked_pairs()
        self.check(set(zip(bs.tolist(), bd.tolist())) == set(zip(ps.tolist(), pd.tolist())),
                   "blocked_pairs() differs from the records")
        self.stats["blocked_max"] = max(self.stats["blocked_max"], int(bs.size))
        self.stats["metric_edges"] += g.num_edges(kind="metric")
        self.stats["traj_edges"] += g.num_edges(kind="trajectory")
        self.oracle_time += time.perf_counter() - t0

    # ------------------------------------------------------------------------------------------ loop
    def run(self, ops: int, progress: int = 0) -> dict:
        try:
            return self._run(ops, progress)
        finally:
            shutil.rmtree(self._tmp_root, ignore_errors=True)

    def _run(self, ops: int, progress: int) -> dict:
        self.fill()
        t0 = time.perf_counter()
        for k in range(int(ops)):
            self.op_index = k
            name = OPS[int(self.rng.integers(0, len(OPS)))]
            self.op_name = name
            t1 = time.perf_counter()
            try:
                desc = getattr(self, "op_" + name)()
            except Exception:  # an operation raising on valid input is a bug too
                desc = name + " (raised)"
                self.violation("raised:\n" + traceback.format_exc())
            self.history.append(f"#{k} {desc}")
            try:
                self.invariants(after_rebuild=name == "rebuild")
                if (k + 1) % self.oracle_every == 0:
                    self.oracle()
            except Exception:
                self.violation("check raised:\n" + traceback.format_exc())
            self.op_time[name] += time.perf_counter() - t1
            self.op_count[name] += 1
            if progress and (k + 1) % progress == 0 and self.verbose:
                el = time.perf_counter() - t0
                print(f"  {k + 1} ops, {(k + 1) / el:.0f} ops/s, {self.violations} violations, "
                      f"{self.queries_checked} queries", flush=True)
        wall = time.perf_counter() - t0
        return {"ops": int(ops), "ops_per_s": float(ops / wall) if wall > 0 else 0.0, "violations": self.violations,
                "queries_checked": self.queries_checked, "wall_time_s": wall, "seed": self.seed,
                "capacity": self.capacity, "dim": self.dim}


def run(ops: int = 10_000, seed: int = 0, capacity: int = 1000, dim: int = 8, *, verbose: bool = False,
        progress: int = 0, return_stress: bool = False, **kw):
    """Run the stress test in-process; returns the result dict (and the :class:`Stress` with ``return_stress``)."""
    import torchrl  # noqa: F401  (it sets its logger's level on import)

    logging.getLogger("torchrl").setLevel(logging.WARNING)
    st = Stress(seed, capacity, dim, verbose=verbose, **kw)
    out = st.run(ops, progress=progress)
    return (out, st) if return_stress else out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ops", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="JSON file to write")
    ap.add_argument("--capacity", type=int, default=1000)
    ap.add_argument("--dim", type=int, default=8)
    ap.add_argument("--r-max", type=float, default=0.55)
    ap.add_argument("--fail-threshold", type=int, default=1)
    ap.add_argument("--oracle-every", type=int, default=100)
    ap.add_argument("--queries", type=int, default=8, help="(start, goal) pairs per oracle check")
    ap.add_argument("--progress", type=int, default=0, help="print a progress line every N operations")
    ap.add_argument("--max-print", type=int, default=20, help="violations printed in full")
    args = ap.parse_args(argv)
    out, st = run(args.ops, args.seed, args.capacity, args.dim, verbose=True, progress=args.progress,
                  return_stress=True, r_max=args.r_max, fail_threshold=args.fail_threshold,
                  oracle_every=args.oracle_every, queries=args.queries, max_print=args.max_print)
    rows = [("ops", f"{out['ops']}"), ("ops/s", f"{out['ops_per_s']:.1f}"), ("violations", f"{out['violations']}"),
            ("queries checked", f"{out['queries_checked']}"), ("wall time (s)", f"{out['wall_time_s']:.1f}")]
    print(f"\nstress_graph seed={out['seed']} capacity={out['capacity']} dim={out['dim']}")
    for k, v in rows:
        print(f"  {k:<18} {v:>12}")
    print("  per operation (mean ms, incl. its checks): " + ", ".join(
        f"{k} {1e3 * st.op_time[k] / max(st.op_count[k], 1):.2f}" for k in OPS))
    n_or = max(out["ops"] // st.oracle_every, 1)
    print(f"  invariant checks {1e3 * st.check_time / max(out['ops'], 1):.2f} ms/op, oracle "
          f"{1e3 * st.oracle_time / n_or:.1f} ms/check; evictions {st.stats['evictions']}, mean metric edges "
          f"{st.stats['metric_edges'] / n_or:.0f}, trajectory edges {st.stats['traj_edges'] / n_or:.0f}, "
          f"reachable dijkstra queries {st.stats['reachable']}, max blocked pairs {st.stats['blocked_max']}")
    if out["violations"] > len(st.details[:args.max_print]):
        print(f"  ({out['violations']} violations; first {min(len(st.details), args.max_print)} printed)")
    if args.out:
        p = Path(args.out)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(out, indent=1) + "\n")
        print(f"  wrote {p}")
    return 1 if out["violations"] else 0


if __name__ == "__main__":
    sys.exit(main())
