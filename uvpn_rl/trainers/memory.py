"""The learner's memory: a trajectory replay buffer of transitions beside the episodic memory graph.

:class:`Memory` stores collected batches in both, and builds the training batches of every loss from them:
transitions (local metric, UVPN, inverse model), graph shortest-path pairs (value distillation, Eq. 1) and
planned paths (GRED). It uses the graph's public API only.

Pixel replays live on disk (``LazyMemmapStorage``, ``replay.storage=auto|memmap``): a 200k-transition replay of
3x64x64 frames is about 4.9 GB. Its files sit in ``<run_dir>/replay`` and checkpoints refer to them (directory,
length, writer cursor) instead of copying them: :meth:`Memory.state_dict` only refreshes the files' metadata in
place. The files are written as the run goes, so a resumed run finds in them the rows stored up to the crash;
its writer restarts at the checkpoint's cursor and overwrites those rows in order.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer

from ..graph import EpisodicMemoryGraph, GoalPairSampler

__all__ = ["Memory", "make_storage", "check_finite_batch", "first_seen_ids", "ReplayStorage", "MemmapReplayStorage"]


def check_finite_batch(td: TensorDictBase, keys) -> None:
    """Raise ``ValueError`` naming the key, the count and the first row if a float entry of ``td[key]`` is NaN or
    infinite (an env that emits them would poison the metric, the graph and every loss)."""
    for key in keys:
        x = td.get(key, None)
        if x is None or not torch.is_floating_point(x):
            continue
        bad = ~torch.isfinite(x.reshape(x.shape[0], -1)).all(-1)
        if bad.any():
            row = int(bad.nonzero()[0])
            raise ValueError(f"the collected batch has non-finite values (NaN or inf) in {key!r}: {int(bad.sum())} of "
                             f"{x.shape[0]} rows, first at row {row} ({x[row].reshape(-1)[:6].tolist()}...); nothing "
                             f"of this batch was stored (check the env's observations)")


def first_seen_ids(ids: torch.Tensor) -> torch.Tensor:
    """``ids`` renumbered 0, 1, ... in order of first appearance (row-major). A multi-process collector's workers
    draw trajectory ids from one shared counter as their episodes end, in an order that changes from run to run;
    what rows share an episode does not, so the renumbered ids are the same in every run of one seed."""
    flat = ids.reshape(-1)
    if flat.numel() == 0:
        return ids.clone()
    uniq, inverse = torch.unique(flat, return_inverse=True)
    first = torch.full((uniq.numel(),), flat.numel(), dtype=torch.int64).scatter_reduce_(
        0, inverse, torch.arange(flat.numel()), "amin")
    rank = torch.zeros_like(first)
    rank[first.argsort()] = torch.arange(first.numel())
    return rank[inverse].reshape(ids.shape)


class _WrittenLengthMixin:
    """The one write of a lazy TorchRL storage's length that a resumed run needs, as a public method."""

    def set_written_length(self, length: int) -> None:
        """Count only the first ``length`` rows as written (``0 <= length <= len(self)``, else ``ValueError``): after
        ``loads`` of files newer than a checkpoint, the rows past its length are overwritten as the run goes on."""
        length = int(length)
        if not 0 <= length <= len(self):
            raise ValueError(f"written length must be in [0, {len(self)}], got {length}")
        self._len = length


class ReplayStorage(_WrittenLengthMixin, LazyTensorStorage):
    """The in-RAM replay storage of :func:`make_storage`: a ``LazyTensorStorage`` with
    :meth:`set_written_length`."""


class MemmapReplayStorage(_WrittenLengthMixin, LazyMemmapStorage):
    """The memory-mapped replay storage of :func:`make_storage`: a ``LazyMemmapStorage`` with
    :meth:`set_written_length` (so a checkpoint can refer to its files instead of copying them)."""


def make_storage(capacity: int, memmap: bool = False, scratch_dir: str | Path | None = None):
    """A lazy TorchRL storage: in RAM (:class:`ReplayStorage`, a ``LazyTensorStorage``) or memory-mapped files in
    ``scratch_dir`` (:class:`MemmapReplayStorage`, a ``LazyMemmapStorage``; ``None``: a temporary directory removed
    at exit)."""
    if not memmap:
        return ReplayStorage(int(capacity))
    if scratch_dir is not None:
        Path(scratch_dir).mkdir(parents=True, exist_ok=True)
    return MemmapReplayStorage(int(capacity), scratch_dir=None if scratch_dir is None else str(scratch_dir),
                               existsok=True)


def _by_reference(rb: TensorDictReplayBuffer) -> bool:
    """Whether ``rb``'s payload stays out of checkpoints: memory-mapped files in a directory that outlives the run
    (not a temporary one), in a storage that can be resumed at a checkpoint's length (:func:`make_storage`'s;
    another ``LazyMemmapStorage`` is saved inside the checkpoints)."""
    st = rb.storage
    return isinstance(st, MemmapReplayStorage) and st.scratch_dir is not None  # None: a temporary directory


def _buffer_state(rb: TensorDictReplayBuffer) -> dict:
    if not _by_reference(rb):
        return _rows_only(rb.state_dict(), rb.storage)
    st = rb.storage
    if st.initialized:
        st.dumps(Path(st.scratch_dir))  # in place: refreshes the files' metadata, copies nothing
    return {"memmap_dir": str(st.scratch_dir), "initialized": bool(st.initialized), "length": len(st),
            "writer": rb.writer.state_dict(), "sampler": rb.sampler.state_dict()}


def _rows_only(sd: dict, st) -> dict:
    """An in-RAM replay's state with only the rows written so far (a lazy storage holds ``max_size`` rows from its
    first write: a 200k street replay is 242 MB, of which a default run fills a quarter; checkpoints wrote it all each
    iteration). A full storage, or one that is not a TensorDict, is kept as TorchRL gives it."""
    if not (isinstance(st, LazyTensorStorage) and st.initialized):
        return sd
    n = len(st)
    if n >= st.max_size:
        return sd
    rows = st.get(slice(0, n))  # the first n rows, as TorchRL reads them
    if not isinstance(rows, TensorDictBase):
        return sd
    return {**sd, "_storage": {"rows": rows.clone(), "max_size": int(st.max_size),
                               "initialized": True, "_len": sd["_storage"]["_len"]}}


def _full_rows(storage_sd: dict) -> dict:
    """The storage state TorchRL loads, from :func:`_rows_only`'s: the rows at the start of a ``max_size`` storage."""
    rows, size = storage_sd["rows"], storage_sd["max_size"]
    full = rows.apply(lambda t: t.new_zeros((size, *t.shape[1:])), batch_size=[size])
    full[: rows.shape[0]] = rows
    return {"_storage": full.state_dict(), "initialized": True, "_len": storage_sd["_len"]}


def _load_buffer(rb: TensorDictReplayBuffer, sd: dict) -> None:
    if "memmap_dir" not in sd:
        if "rows" in sd["_storage"]:
            sd = {**sd, "_storage": _full_rows(sd["_storage"])}
        rb.load_state_dict(sd)
        return
    if sd["initialized"]:
        path = Path(sd["memmap_dir"])
        if not (path / "storage_metadata.json").exists():
            raise FileNotFoundError(f"the checkpoint's replay files are missing: no {path / 'storage_metadata.json'}"
                                    f" (the replay is stored by reference in {path}; keep that folder with the run)")
        rb.storage.loads(path)  # maps the files in place when they are this storage's own directory
        # the files' own length is that of the newest save, which may be newer than this checkpoint (one skipped as
        # corrupt, or a save killed after the replay's metadata was written): the rows past the checkpoint's length
        # are overwritten as the run goes on, and the storage, which counts every write as new, must not count them
        files = len(rb.storage)
        if files < sd["length"]:
            raise ValueError(f"the checkpoint's replay in {path} holds {files} rows, fewer than the checkpoint's "
                             f"{sd['length']} (the folder was written by another run or an older copy of this one)")
        rb.storage.set_written_length(sd["length"])
    rb.writer.load_state_dict(sd["writer"])
    rb.sampler.load_state_dict(sd["sampler"])


class Memory:
    """Replay buffer + graph of one learner.

    Args:
        graph_rb: a ``TensorDictReplayBuffer`` whose storage is an :class:`EpisodicMemoryGraph` (its sampler a
            :class:`GoalPairSampler`: value-distillation pairs).
        replay: the trajectory replay buffer of transitions.
        path_sampler: a :class:`GoalPairSampler` with ``return_path=True`` (GRED paths).
        observation_key, goal_key: the env's observation and goal keys.
        insert_per_iteration: at most this many rows of each stored batch (the latest) enter the graph.
        embed_batch_size: vertices per local-metric call when the graph is re-embedded.
        restore_walked: a collected step from one vertex's exact observation to another's counts as a
            traversal that succeeded (:meth:`EpisodicMemoryGraph.report_walks`, in :meth:`apply_reports`): an edge
            that the planner failed because its low level missed the move, but that the agent walked, is not lost.
    """

    def __init__(self, graph_rb: TensorDictReplayBuffer, replay: TensorDictReplayBuffer,
                 path_sampler: GoalPairSampler, *, observation_key="observation", goal_key="goal",
                 insert_per_iteration: int = 4000, embed_batch_size: int = 4096,
                 failure_capacity: int = 20_000, failures: TensorDictReplayBuffer | None = None,
                 restore_walked: bool = True) -> None:
        if not isinstance(graph_rb.storage, EpisodicMemoryGraph):
            raise TypeError(f"graph_rb must store into an EpisodicMemoryGraph, got {type(graph_rb.storage).__name__}")
        self.graph_rb, self.replay, self.path_sampler = graph_rb, replay, path_sampler
        self.obs_key, self.goal_key = observation_key, goal_key
        self.insert_per_iteration = int(insert_per_iteration)
        self.embed_batch_size = int(embed_batch_size)
        self.restore_walked = bool(restore_walked)
        self._warned_no_trajectory = False
        # observations at both ends of failed traversals (negatives for the local metric), a FIFO ring
        self.failures = failures if failures is not None else TensorDictReplayBuffer(
            storage=LazyTensorStorage(int(failure_capacity)))

    @classmethod
    def from_config(cls, graph_cfg, replay_cfg, *, num_masks: int, batch_size: int, observation_key="observation",
                    goal_key="goal", pixels: bool = False, run_dir: str | Path | None = None) -> "Memory":
        """Build the graph (with its writer and sampler) and the replay buffers from the ``graph`` and ``replay``
        slices. ``replay.storage=auto`` memory-maps the replays when ``pixels``; their files go to
        ``replay.scratch_dir``, else ``<run_dir>/replay``, else a temporary directory."""

        g = graph_cfg
        graph = EpisodicMemoryGraph(g.capacity, max_degree=g.max_degree, trajectory_degree=g.trajectory_degree,
                                    r_max=g.r_max, r_min=g.r_min, fail_threshold=g.fail_threshold,
                                    num_masks=num_masks, density_p=g.density_p,
                                    persistent_pruning=g.persistent_pruning,
                                    reverse_trajectory=g.reverse_trajectory, trajectory_weight=g.trajectory_weight,
                                    shortcut_jaccard=g.shortcut_jaccard, shortcut_passes=g.shortcut_passes,
                                    knn_index=g.knn_index)
        writer = g.writer.make(p=g.density_p, r_min=g.r_min, skip_duplicates=g.skip_duplicates,
                               duplicate_key=observation_key)
        graph_rb = TensorDictReplayBuffer(storage=graph, writer=writer,
                                          sampler=GoalPairSampler(min_distance=g.min_target_distance,
                                                                  distance_power=g.target_distance_power),
                                          batch_size=batch_size)
        path_sampler = GoalPairSampler(min_distance=max(g.min_target_distance, 1e-6), return_path=True)
        r = replay_cfg
        memmap = r.storage == "memmap" or (r.storage == "auto" and pixels)
        root = r.scratch_dir if r.scratch_dir is not None else (None if run_dir is None else Path(run_dir) / "replay")
        sub = (lambda name: None) if root is None else (lambda name: Path(root) / name)
        replay = TensorDictReplayBuffer(storage=make_storage(r.capacity, memmap, sub("transitions")),
                                        batch_size=batch_size)
        failures = TensorDictReplayBuffer(storage=make_storage(r.failure_capacity, memmap, sub("failures")))
        return cls(graph_rb, replay, path_sampler, observation_key=observation_key, goal_key=goal_key,
                   insert_per_iteration=g.insert_per_iteration, embed_batch_size=g.embed_batch_size,
                   failures=failures, restore_walked=g.restore_walked)

    @property
    def graph(self) -> EpisodicMemoryGraph:
        return self.graph_rb.storage

    @property
    def ready(self) -> bool:
        """Enough data for the losses: two transitions and two vertices."""
        return len(self.replay) >= 2 and self.graph.num_vertices >= 2

    # -------------------------------------------------------------------------------------------- storing
    def store(self, batch: TensorDictBase, embed: Callable[[torch.Tensor], torch.Tensor],
              episode_offset: int = 0) -> tuple[int, int]:
        """Flatten a collected batch into transitions; extend the replay buffer; insert the latest
        ``insert_per_iteration`` rows into the graph as vertices (embedded by ``embed``; their trajectory ids
        renumbered ``episode_offset, episode_offset + 1, ...`` in order of first appearance, see
        :func:`first_seen_ids`). Returns ``(frames, largest episode id stored or -1)``."""
        flat = batch.reshape(-1)
        nxt = ("next", self.obs_key)
        keys = [self.obs_key, "action", nxt, "position", ("next", "position")]
        check_finite_batch(flat, (self.obs_key, nxt))  # before anything is stored: a bad batch changes nothing
        self.replay.extend(flat.select(*keys, strict=False))
        n = min(flat.numel(), self.insert_per_iteration)
        rows = flat[-n:] if n < flat.numel() else flat
        episode = rows.get(("collector", "traj_ids"), None)
        step = rows.get("step_count", None)
        links = self.graph.trajectory_edges and self.graph.trajectory_degree > 0  # the graph would link them
        if (episode is None or step is None) and links and not self._warned_no_trajectory:
            self._warned_no_trajectory = True
            missing = [k for k, v in ((("collector", "traj_ids"), episode), ("step_count", step)) if v is None]
            warnings.warn(f"the collected batch has no {' or '.join(map(repr, missing))}: its rows enter the graph "
                          f"without trajectory edges (only the learned metric links them); collect with a TorchRL "
                          f"collector and an env that writes 'step_count' (e.g. TransformedEnv(env, StepCounter()))",
                          stacklevel=2)
        if episode is not None and step is not None:
            episode = first_seen_ids(episode.reshape(-1).long()) + episode_offset
        return flat.numel(), self.insert_vertices(rows, embed, episode, step)

    def insert_vertices(self, rows: TensorDictBase, embed: Callable[[torch.Tensor], torch.Tensor],
                        episode: torch.Tensor | None = None, step: torch.Tensor | None = None) -> int:
        """Offer ``rows`` (observation, action, optional position) to the graph as vertices, embedded by ``embed``;
        with ``episode`` / ``step`` ids, consecutive steps of one episode get trajectory edges. Returns the largest
        episode id offered, or -1."""
        with torch.no_grad():
            emb = embed(rows[self.obs_key])
        vertices = TensorDict({self.obs_key: rows[self.obs_key], "embedding": emb.float(),
                               "action": rows["action"].long()}, batch_size=[rows.numel()])
        if "position" in rows.keys():
            vertices["position"] = rows["position"]
        max_episode = -1
        if episode is not None and step is not None:
            vertices["episode"] = episode.reshape(-1).long()
            vertices["step"] = step.reshape(-1).long()
            max_episode = int(vertices["episode"].max())
        self.graph_rb.extend(vertices)
        return max_episode

    def store_dataset(self, data: TensorDictBase) -> int:
        """Put a dataset's transitions ``[N]`` (:func:`uvpn_rl.data.load_goal_dataset`) into the replay, all of them,
        checked first (a dataset larger than the replay, or with non-finite observations, stores nothing). Returns
        ``N``. The graph gets its vertices through :meth:`insert_vertices`."""
        room = self.replay.storage.max_size
        if data.numel() + len(self.replay) > room:
            raise ValueError(f"the dataset has {data.numel()} transitions and the replay holds {len(self.replay)} of "
                             f"replay.capacity={room}: raise replay.capacity to at least "
                             f"{data.numel() + len(self.replay)} (a FIFO replay would drop the dataset's first ones)")
        check_finite_batch(data, (self.obs_key, ("next", self.obs_key)))
        keys = [self.obs_key, "action", ("next", self.obs_key), "position", ("next", "position")]
        self.replay.extend(data.select(*keys, strict=False))
        return data.numel()

    def refresh(self, embed: Callable[[torch.Tensor], torch.Tensor]) -> None:
        """Re-embed every vertex with the retrained local metric and rebuild the metric edges."""
        graph = self.graph
        if graph.num_vertices == 0:
            return
        emb = graph.embed_vertices(embed, self.obs_key, self.embed_batch_size, index=graph.live_indices())
        graph.rebuild_metric_edges(embeddings=emb.float())

    def apply_reports(self, batch: TensorDictBase) -> dict:
        """Apply what a collected batch tells about edges to the graph, before the batch is stored (its vertices
        may evict the reported ones):

        * the traversal reports of plan-following rows (``("graph_report", ...)`` keys, persistent vertex ids, -1
          padded): a failure prunes and is remembered, a completed traversal is recorded as a success; the
          observations at both ends of each failure join :attr:`failures`;
        * with :attr:`restore_walked`, the walks: a step from the exact observation of one vertex to that of
          another is a success of that pair (:meth:`EpisodicMemoryGraph.report_walks`: only pairs with failures
          on record change).

        Per vertex pair the latest of its reports and walks in time wins. Returns counts."""
        graph = self.graph
        t_len = batch.shape[-1] if batch.batch_dims else 1

        def times(shape):  # the time index of each entry of a [..., T, *] tensor
            if not batch.batch_dims:
                return torch.zeros(shape, dtype=torch.int64)
            rest = len(shape) - batch.batch_dims
            return torch.arange(t_len).reshape(*([1] * (batch.batch_dims - 1)), t_len, *([1] * rest)).expand(shape)

        FAILED, REACHED, WALKED = 0, 1, 2
        last: dict[tuple[int, int], tuple[int, int]] = {}  # pair -> (time, kind) of its latest report

        def note(src, dst, t, kind):
            for u, v, tt in zip(src.tolist(), dst.tolist(), t.tolist()):
                if (u, v) not in last or tt >= last[(u, v)][0]:
                    last[(u, v)] = (tt, kind)

        counts = {"reports_failed": 0, "reports_reached": 0, "walks_restored": 0}
        if ("graph_report", "failed_src") in batch.keys(True):
            def flat(key):  # [..., T, K] -> (ids [N], time [N])
                x = batch["graph_report", key]
                return x.reshape(-1), times(x.shape).reshape(-1)

            fs, ft = flat("failed_src")
            fd, _ = flat("failed_dst")
            rs, rt = flat("reached_src")
            rd, _ = flat("reached_dst")
            ok, ok_r = (fs >= 0) & (fd >= 0), (rs >= 0) & (rd >= 0)
            fs, fd, ft, rs, rd, rt = fs[ok], fd[ok], ft[ok], rs[ok_r], rd[ok_r], rt[ok_r]
            counts["reports_failed"], counts["reports_reached"] = int(fs.numel()), int(rs.numel())
            if fs.numel():
                su, sw = graph.slots_of(fs), graph.slots_of(fd)
                known = (su >= 0) & (sw >= 0)
                if known.any():
                    self.failures.extend(TensorDict(
                        {"failure_observation": graph.vertex_data(self.obs_key, su[known]),
                         "failure_other": graph.vertex_data(self.obs_key, sw[known])}, batch_size=[int(known.sum())]))
            note(fs, fd, ft, FAILED)
            note(rs, rd, rt, REACHED)
        nxt = ("next", self.obs_key)
        if self.restore_walked and graph.num_vertices >= 2 and graph.has_failures() and nxt in batch.keys(True):
            lead = batch.batch_size
            obs, obs_next = batch.get(self.obs_key), batch.get(nxt)
            u = graph.exact_vertices(self.obs_key, obs.reshape(-1, *obs.shape[len(lead):]))
            v = graph.exact_vertices(self.obs_key, obs_next.reshape(-1, *obs_next.shape[len(lead):]))
            ok = (u >= 0) & (v >= 0) & (u != v)
            if ok.any():
                ids = graph.vertex_ids()
                note(ids[u[ok]], ids[v[ok]], times(tuple(lead)).reshape(-1)[ok], WALKED)
        for kind in (FAILED, REACHED, WALKED):
            pairs = [k for k, (_, kd) in last.items() if kd == kind]
            if not pairs:
                continue
            ids = torch.tensor(pairs, dtype=torch.int64)
            if kind == WALKED:
                counts["walks_restored"] = graph.report_walks(ids[:, 0], ids[:, 1])
            else:
                graph.report_traversals(ids[:, 0], ids[:, 1], success=kind == REACHED)
        return counts

    # ------------------------------------------------------------------------------------------- batches
    def transitions(self, batch_size: int | None = None) -> TensorDictBase:
        """A batch of stored transitions (local metric, UVPN, inverse model; ``None``: the buffer's batch size)."""
        return self.replay.sample(batch_size)

    def metric_batch(self, batch_size: int | None = None) -> TensorDictBase:
        """Transitions plus, once any traversal failed, as many failed pairs (``failure_observation``,
        ``failure_other``): the local metric's positives and the failures' negatives."""
        td = self.replay.sample(batch_size)
        if len(self.failures) == 0:
            return td
        f = self.failures.sample(td.batch_size[0])
        return td.update(f.select("failure_observation", "failure_other"))

    def value_batch(self, batch_size: int | None = None) -> TensorDict:
        """Start / goal observations with the graph shortest-path length between them (Eq. 1 targets)."""
        td = self.graph_rb.sample(batch_size)
        goal_obs = self.graph.vertex_data(self.obs_key, td["goal_index"])
        return TensorDict({self.obs_key: td[self.obs_key], self.goal_key: goal_obs,
                           "target_length": td["target_length"].float()}, batch_size=td.batch_size)

    def path_batch(self, num_paths: int, spacing: float) -> TensorDict:
        """``num_paths`` planned paths as observation sequences (GRED), thinned to about ``spacing`` apart."""
        idx, info = self.path_sampler.sample(self.graph, num_paths)
        path = info["path"]
        if spacing > 0:
            path = self.thin_paths(path, spacing)
        obs = self.graph.vertex_data(self.obs_key, path.clamp_min(0))
        return TensorDict({"path_observations": obs, "path_mask": path >= 0}, batch_size=[path.shape[0]])

    def thin_paths(self, path: torch.Tensor, spacing: float) -> torch.Tensor:
        """Keep the vertices of each path where its length crosses a multiple of ``spacing`` (and both ends), so
        that the inverse-model teacher of GRED sees successive vertices about one step apart."""
        out = torch.full_like(path, -1)
        for r, row in enumerate(path.numpy()):
            p = row[row >= 0]
            if len(p) < 2:
                out[r, : len(p)] = torch.as_tensor(p)
                continue
            cum = np.concatenate([[0.0], np.cumsum(self.graph.path_edge_weights(p))])
            keep = np.flatnonzero(np.diff(np.floor(cum / spacing), prepend=-1.0) > 0)
            if keep[-1] != len(p) - 1:
                keep = np.append(keep, len(p) - 1)
            out[r, : len(keep)] = torch.as_tensor(p[keep])
        return out

    # ------------------------------------------------------------------------------------------ checkpoints
    @property
    def replay_by_reference(self) -> bool:
        """Whether checkpoints refer to the replay's memory-mapped files instead of holding its rows."""
        return _by_reference(self.replay)

    def state_dict(self) -> dict:
        """The graph with its writer, and the replays: their rows, or for memory-mapped replays in a lasting
        directory a reference (directory, length, writer cursor)."""
        return {"graph": self.graph.state_dict(), "graph_writer": self.graph_rb.writer.state_dict(),
                "replay": _buffer_state(self.replay), "failures": _buffer_state(self.failures)}

    def load_state_dict(self, sd: dict) -> None:
        self.graph.load_state_dict(sd["graph"])
        self.graph_rb.writer.load_state_dict(sd["graph_writer"])
        _load_buffer(self.replay, sd["replay"])
        _load_buffer(self.failures, sd["failures"])
