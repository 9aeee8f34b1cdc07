"""Samplers of the episodic memory graph: goal pairs with their shortest-path length, and live vertices without
replacement; and the check that refuses TorchRL samplers which cannot skip evicted slots."""

from __future__ import annotations

import math

import numpy as np
import torch
from torchrl.data.replay_buffers.samplers import (
    ConsumingSampler,
    PrioritizedSampler,
    Sampler,
    SamplerWithoutReplacement,
    SliceSampler,
)

from . import kernels as K
from ._jsonstate import JsonStateMixin
from .storage import EpisodicMemoryGraph


class GoalPairSampler(JsonStateMixin, Sampler):
    """Samples reachable (start, goal) vertex pairs with graph shortest-path targets (value distillation).

    The cheap route (paper 2.4): per batch, ``sources_per_batch`` random live sources with one full Dijkstra
    each; or, when the graph has at most ``all_pairs_max_vertices`` live vertices, an all-pairs table that is
    cached and refreshed when the storage's ``edge_version`` changes. Pairs are drawn uniformly among the valid
    pairs: reachable, ``goal != start`` (unless ``include_self``) and ``length >= min_distance`` (set it to the
    local radius to let the graph, not the metric, supervise long range). With ``distance_power`` ``a > 0`` a
    pair of length ``d`` is drawn with probability proportional to ``max(d, 1) ** -a`` instead: in a 2-D map the
    number of pairs at distance ``d`` grows about as ``d``, so ``a = 1`` draws every distance range about equally
    often, and the short pairs that a search's heuristic must get right near its goal are not drowned by the
    many long ones.

    ``sample(storage, batch_size)`` returns ``(start_index [B], info)`` with ``info`` keys ``"goal_index"``
    (int64), ``"target_length"`` (float32, sum of weights), ``"target_hops"`` (int64) and, with
    ``return_path``, ``"path"`` (int64 ``[B, Lmax]`` vertex slots start..goal, -1 padded). In a
    ``TensorDictReplayBuffer`` these keys land in the sampled TensorDict (whose rows are the start vertices).
    """

    requires_shared_state = False
    _state_file = "sampler.json"  # dumps / loads

    def __init__(self, min_distance: float = 0.0, sources_per_batch: int = 8, all_pairs_max_vertices: int = 2000,
                 return_path: bool = False, include_self: bool = False, distance_power: float = 0.0):
        super().__init__()
        if not math.isfinite(float(min_distance)) or float(min_distance) < 0:
            raise ValueError(f"min_distance must be finite and >= 0, got {min_distance!r}")
        if not math.isfinite(float(distance_power)) or float(distance_power) < 0:
            raise ValueError(f"distance_power must be finite and >= 0, got {distance_power!r}")
        if int(sources_per_batch) < 1:
            raise ValueError(f"sources_per_batch must be >= 1, got {sources_per_batch!r}")
        self.min_distance = float(min_distance)
        self.sources_per_batch = int(sources_per_batch)
        self.all_pairs_max_vertices = int(all_pairs_max_vertices)
        self.return_path = bool(return_path)
        self.include_self = bool(include_self)
        self.distance_power = float(distance_power)
        self._cache = None
        self._rng = None

    # ------------------------------------------------------------------------------------------ tables
    @staticmethod
    def _tables(storage, sources, live):
        N = storage.capacity
        col_of = np.full(N + 1, -1, np.int64)  # index N maps parent -1 to -1
        col_of[live] = np.arange(live.size)
        dist = np.empty((sources.size, live.size))
        hops = np.empty((sources.size, live.size), np.int64)
        par = np.empty((sources.size, live.size), np.int64)
        chunk = max(1, (1 << 24) // max(N, 1))
        for c in range(0, sources.size, chunk):
            d, h, p = storage.shortest_lengths_from(sources[c:c + chunk])
            dist[c:c + chunk] = d[:, live]
            hops[c:c + chunk] = h[:, live]
            pp = p[:, live]
            par[c:c + chunk] = col_of[np.where(pp < 0, N, pp)]
        return dist, hops, par

    def _valid(self, dist, sources_col):
        v = np.isfinite(dist) & (dist >= self.min_distance)
        if not self.include_self:
            v[np.arange(dist.shape[0]), sources_col] = False
        return np.flatnonzero(v)

    def _randint(self, high, n):
        return torch.randint(high, (n,), generator=self._rng).numpy()

    def _cdf(self, dist, flat):
        """Cumulative draw weights of the valid pairs ``flat`` (None: uniform)."""
        if self.distance_power == 0:
            return None
        w = np.maximum(dist.reshape(-1)[flat], 1.0) ** -self.distance_power
        return np.cumsum(w)

    def _draw(self, flat, cdf, n):
        """``n`` positions into ``flat``: uniform, or by the cumulative weights ``cdf``."""
        if cdf is None:
            return self._randint(flat.size, n)
        u = torch.rand(n, generator=self._rng, dtype=torch.float64).numpy() * cdf[-1]
        return np.minimum(np.searchsorted(cdf, u, side="right"), flat.size - 1)

    def sample(self, storage, batch_size: int):
        if not isinstance(storage, EpisodicMemoryGraph):
            raise TypeError(f"GoalPairSampler needs an EpisodicMemoryGraph storage, got {type(storage).__name__}")
        live = storage.live_indices().numpy()
        if live.size == 0:
            raise RuntimeError("GoalPairSampler: the graph has no vertex")
        if live.size <= self.all_pairs_max_vertices:
            key = (storage.edge_version, id(storage))
            if self._cache is None or self._cache[0] != key:
                dist, hops, par = self._tables(storage, live, live)
                flat = self._valid(dist, np.arange(live.size))
                self._cache = (key, live, live, dist, hops, par, flat, self._cdf(dist, flat))
            _, src_slots, cols, dist, hops, par, flat, cdf = self._cache
        else:
            pick = self._randint(live.size, self.sources_per_batch)
            src_slots = live[pick]
            dist, hops, par = self._tables(storage, src_slots, live)
            flat = self._valid(dist, pick)
            cdf = self._cdf(dist, flat)
            cols = live
        if flat.size == 0:
            raise RuntimeError("GoalPairSampler: no reachable (start, goal) pair with length >= "
                               f"{self.min_distance} in the graph")
        C = dist.shape[1]
        pair = flat[self._draw(flat, cdf, int(batch_size))]
        rows, gcol = pair // C, pair % C
        info = {
            "goal_index": torch.from_numpy(cols[gcol]),
            "target_length": torch.from_numpy(dist[rows, gcol].astype(np.float32)),
            "target_hops": torch.from_numpy(hops[rows, gcol]),
        }
        if self.return_path:
            lmax = int(hops[rows, gcol].max()) + 1
            out = np.full((rows.size, lmax), -1, np.int64)
            K.paths_from_parents(par, rows.astype(np.int64), gcol.astype(np.int64), lmax, out)
            info["path"] = torch.from_numpy(np.where(out >= 0, cols[np.maximum(out, 0)], -1))
        return torch.from_numpy(src_slots[rows]), info

    # ------------------------------------------------------------------------------------------ protocol
    def _empty(self):
        self._cache = None

    def state_dict(self):
        return {"min_distance": self.min_distance, "sources_per_batch": self.sources_per_batch,
                "all_pairs_max_vertices": self.all_pairs_max_vertices, "return_path": self.return_path,
                "include_self": self.include_self, "distance_power": self.distance_power}

    def load_state_dict(self, state_dict):
        """Take the settings of :meth:`state_dict`: every key checked (a known one, of its type and range) before
        any is set, so a bad state raises one ``ValueError`` naming the key and changes nothing."""
        if not isinstance(state_dict, dict):
            raise ValueError(f"{type(self).__name__} state must be a dict, got {type(state_dict).__name__}")
        known = self.state_dict()
        unknown = sorted(set(state_dict) - set(known), key=str)
        if unknown:
            raise ValueError(f"{type(self).__name__} state has unknown key {unknown[0]!r} (known: {sorted(known)})")
        new = {}
        for k, v in state_dict.items():
            kind = type(known[k])
            ok = isinstance(v, bool) if kind is bool else (
                isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                and math.isfinite(float(v)) and float(v) >= 0 and (kind is float or float(v) == int(v)))
            if not ok:
                raise ValueError(f"{type(self).__name__} state {k!r}={v!r} is not a finite {kind.__name__} >= 0")
            new[k] = kind(v)
        if new.get("sources_per_batch", self.sources_per_batch) < 1:
            raise ValueError(f"{type(self).__name__} state 'sources_per_batch'={new['sources_per_batch']} must be >= 1")
        for k, v in new.items():
            setattr(self, k, v)
        self._cache = None

    def __repr__(self):
        return (f"{type(self).__name__}(min_distance={self.min_distance}, sources_per_batch="
                f"{self.sources_per_batch}, all_pairs_max_vertices={self.all_pairs_max_vertices}, "
                f"distance_power={self.distance_power})")


#: TorchRL samplers that cannot skip evicted slots: they draw positions in ``range(len(storage))`` or keep their
#: own per-slot state that removals (``remove_vertex``, density eviction) never update.
_UNSUPPORTED_SAMPLERS = (SamplerWithoutReplacement, ConsumingSampler, SliceSampler, PrioritizedSampler)


def check_graph_sampler(sampler) -> None:
    """Raise ``TypeError`` naming ``sampler`` if it is a TorchRL sampler that cannot skip evicted slots (the graph
    calls this when a buffer attaches it and before reads)."""
    if sampler is None or isinstance(sampler, LiveSamplerWithoutReplacement):
        return
    if isinstance(sampler, _UNSUPPORTED_SAMPLERS):
        name = type(sampler).__name__
        raise TypeError(
            f"{name} is not supported on an EpisodicMemoryGraph: it draws storage positions "
            f"range(len(storage)) or tracks slots itself, so it would return empty or evicted vertex slots. "
            f"Use RandomSampler (uniform over live vertices), "
            f"uvpn_rl.graph.LiveSamplerWithoutReplacement (without replacement over live vertices) "
            f"or uvpn_rl.graph.GoalPairSampler (start, goal) pairs.")


class LiveSamplerWithoutReplacement(SamplerWithoutReplacement):
    """:class:`~torchrl.data.SamplerWithoutReplacement` over the live vertex slots of an
    :class:`EpisodicMemoryGraph` (the stock one draws ``range(len(storage))`` positions and is refused there).

    Each epoch is a permutation (or, with ``shuffle=False``, the ascending order) of the live slots at the time it
    starts; any change of the vertices (``storage.vertex_version``: inserts, evictions, removals) starts a new
    epoch, as the stock sampler does when the storage length changes. ``drop_last`` as in the stock sampler.
    """

    def __init__(self, drop_last: bool = False, shuffle: bool = True):
        super().__init__(drop_last=drop_last, shuffle=shuffle)
        self._live = None
        self._live_key = None

    def _get_sample_list(self, storage, len_storage: int, batch_size: int):
        live = self._live
        if self.shuffle:
            live = live[torch.randperm(live.numel(), generator=self._rng)]
        self._sample_list = live.clone()
        if self.drop_last:
            self._remaining_batches = self._sample_list.numel() // batch_size
        else:
            self._remaining_batches = -(self._sample_list.numel() // -batch_size)

    def _storage_len(self, storage):
        return len(storage)

    def sample(self, storage, batch_size: int):
        if not isinstance(storage, EpisodicMemoryGraph):
            raise TypeError(f"LiveSamplerWithoutReplacement needs an EpisodicMemoryGraph storage, got "
                            f"{type(storage).__name__} (use torchrl's SamplerWithoutReplacement there)")
        key = (id(storage), storage.vertex_version)
        if self._live is None or self._live_key != key or self._sample_list is None:
            self._live = storage.live_indices()
            self._live_key = key
            if self._live.numel() == 0:
                raise RuntimeError("Cannot sample from an empty storage.")
            self._get_sample_list(storage, self._live.numel(), batch_size)
        n = self._live.numel()
        if n < batch_size and self.drop_last:
            raise ValueError(f"The batch size ({batch_size}) is greater than the number of live vertices ({n}); "
                             "set drop_last=False to sample without repeating indices within an epoch")
        self.len_storage = n
        return self._single_sample(n, batch_size), {}

    def _empty(self):
        super()._empty()
        self._live = None
        self._live_key = None

    def load_state_dict(self, state_dict) -> None:
        super().load_state_dict(state_dict)
        self._live = None  # a new epoch over the (loaded) storage's live slots at the next sample
        self._live_key = None
