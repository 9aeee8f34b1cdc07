"""Ground-truth geodesic distances in the Maze, for scoring learned values.

:class:`GeodesicOracle` is exact: in a plane with rectangular obstacles a shortest path is a polyline through
obstacle corners, so the distance is the shortest path on the visibility graph of the wall corners with the
two end points added (corners inside another wall or outside the arena are dropped). It is batched in
numpy and cached per layout.

:class:`GridGeodesic` is the classic approximation, used as an independent reference in the tests. The free
space is discretised on a grid of square cells of side ``resolution``; a cell is free when it does
not overlap any wall. Cells are linked 8-connected (a diagonal move needs both side cells free, so paths
never cut a wall corner), with edge length the distance between cell centres, and distances are found with
scipy's Dijkstra. Distance fields are cached per source cell, and oracles are cached per layout.

``distance(p, q)`` is the grid path length between the cells of ``p`` and ``q`` (cell centre to cell centre),
never below the straight-line distance. The 8-connected metric over-estimates a free-space geodesic by at
most ~8% (the octile bound), plus up to one cell diagonal for the snapping of the end points.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.ndimage import distance_transform_edt
from scipy.sparse.csgraph import dijkstra

from .layout import Layout, load_layout

__all__ = ["GeodesicOracle", "GridGeodesic", "occupancy_grid", "segment_blocked", "wall_crossing_share"]


def occupancy_grid(layout: Layout, resolution: float) -> np.ndarray:
    """Bool ``[n, n]`` grid (row = y index from the bottom, column = x index): True where a cell is free."""
    n = int(math.ceil(2 * layout.size / resolution))
    edges = -layout.size + np.arange(n + 1) * resolution
    lo, hi = edges[:-1], edges[1:]
    free = np.ones((n, n), dtype=bool)
    for x0, y0, x1, y1 in layout.walls:
        cols = (hi > x0) & (lo < x1)
        rows = (hi > y0) & (lo < y1)
        free[np.ix_(rows, cols)] = False
    return free


class GridGeodesic:
    """Geodesic distances on an 8-connected occupancy grid (a reference; see :class:`GeodesicOracle`)."""

    def __init__(self, layout, resolution: float = 0.025, cache_size: int = 4096) -> None:
        self.layout = load_layout(layout)
        if not resolution > 0:
            raise ValueError(f"resolution must be positive, got {resolution!r}")
        self.resolution = float(resolution)
        self.free = occupancy_grid(self.layout, self.resolution)
        n = self.free.shape[0]
        self.n = n
        if not self.free.any():
            raise ValueError(f"layout {self.layout.name!r} has no free cell at resolution {resolution}")
        # Points near a wall can sit in a cell that overlaps it: they are snapped to the nearest free cell.
        _, (iy, ix) = distance_transform_edt(~self.free, return_indices=True)
        self._snap = (iy * n + ix).reshape(-1)
        self._walls = self.layout.walls_tensor().numpy()
        self._graph = self._build_graph()
        self._cache: dict[int, np.ndarray] = {}
        self._cache_size = cache_size

    def _build_graph(self):
        n, free = self.n, self.free
        idx = np.arange(n * n).reshape(n, n)
        rows, cols, w = [], [], []
        r = self.resolution
        for dy, dx in [(0, 1), (1, 0), (1, 1), (1, -1)]:
            ys, xs = np.nonzero(free)
            ty, tx = ys + dy, xs + dx
            ok = (ty >= 0) & (ty < n) & (tx >= 0) & (tx < n)
            ys, xs, ty, tx = ys[ok], xs[ok], ty[ok], tx[ok]
            ok = free[ty, tx]
            if dy and dx:  # diagonal: both side cells must be free (no corner cutting)
                ok &= free[ys, tx] & free[ty, xs]
            ys, xs, ty, tx = ys[ok], xs[ok], ty[ok], tx[ok]
            rows.append(idx[ys, xs])
            cols.append(idx[ty, tx])
            w.append(np.full(len(ys), r * math.hypot(dx, dy)))
        rows, cols, w = map(np.concatenate, (rows, cols, w))
        return coo_matrix((w, (rows, cols)), shape=(n * n, n * n)).tocsr()

    def cell_of(self, points: np.ndarray) -> np.ndarray:
        """Flat cell index of each point (clipped to the arena)."""
        ij = np.floor((points + self.layout.size) / self.resolution).astype(np.int64)
        ij = np.clip(ij, 0, self.n - 1)
        return self._snap[ij[..., 1] * self.n + ij[..., 0]]

    def _not_free(self, pts: np.ndarray) -> np.ndarray:
        outside = (np.abs(pts) > self.layout.size).any(-1)
        if len(self._walls) == 0:
            return outside
        x, y = pts[:, None, 0], pts[:, None, 1]
        w = self._walls
        inside = ((x > w[:, 0]) & (x < w[:, 2]) & (y > w[:, 1]) & (y < w[:, 3])).any(-1)
        return outside | inside

    def cell_center(self, cells: np.ndarray) -> np.ndarray:
        y, x = np.divmod(cells, self.n)
        return np.stack([x, y], -1) * self.resolution - self.layout.size + self.resolution / 2

    def _fields(self, sources: np.ndarray) -> np.ndarray:
        missing = [int(s) for s in np.unique(sources) if int(s) not in self._cache]
        if missing:
            d = dijkstra(self._graph, directed=False, indices=missing)
            d = np.atleast_2d(d)
            if len(self._cache) + len(missing) > self._cache_size:
                self._cache.clear()
            for s, row in zip(missing, d):
                self._cache[s] = row.astype(np.float32)
        return np.stack([self._cache[int(s)] for s in sources])

    def distance(self, p, q) -> torch.Tensor:
        """Geodesic distance between points ``p [..., 2]`` and ``q [..., 2]``; ``inf`` if disconnected."""
        as_torch = isinstance(p, torch.Tensor)
        pn = np.asarray(p.detach().cpu() if as_torch else p, dtype=np.float64)
        qn = np.asarray(q.detach().cpu() if isinstance(q, torch.Tensor) else q, dtype=np.float64)
        pn, qn = np.broadcast_arrays(pn, qn)
        shape = pn.shape[:-1]
        pn, qn = pn.reshape(-1, 2), qn.reshape(-1, 2)
        cp, cq = self.cell_of(pn), self.cell_of(qn)
        for pts in (pn, qn):
            bad = self._not_free(pts)
            if bad.any():
                raise ValueError(f"point {pts[bad][0].tolist()} is not in free space of layout {self.layout.name!r}")
        grid = self._fields(cp)[np.arange(len(cp)), cq].astype(np.float64)
        euclid = np.linalg.norm(pn - qn, axis=-1)
        d = np.where(cp == cq, euclid, np.maximum(euclid, grid)).reshape(shape)
        return torch.as_tensor(d, dtype=torch.float32) if as_torch else d




def segment_blocked(a: np.ndarray, b: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Bool ``[...]``: the segment ``a -> b`` passes through the open interior of some wall.

    ``a``, ``b``: ``[..., 2]`` (broadcast); ``walls``: ``[W, 4]``. Touching a wall's boundary is allowed.
    """
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    if len(walls) == 0:
        return np.zeros(a.shape[:-1], dtype=bool)
    d = (b - a)[..., None, :]  # [..., 1, 2]
    p = a[..., None, :]
    lo, hi = walls[:, :2], walls[:, 2:]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - p) / d, (hi - p) / d
    still = d == 0
    inside = (p > lo) & (p < hi)
    tmin = np.where(still, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(still, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    t_in, t_out = tmin.max(-1), tmax.min(-1)
    eps = 1e-9
    return ((t_in < t_out - eps) & (t_in < 1 - eps) & (t_out > eps)).any(-1)


class GeodesicOracle:
    """Exact shortest free-space path length between points of a layout (visibility graph of wall corners).

    ``distance(p, q)`` takes points ``[..., 2]`` (numpy or torch, broadcast) and returns the geodesic length
    (``inf`` if no free path exists). A point outside the arena or inside a wall raises ``ValueError``.
    """

    #: corners are moved this far outwards so that paths may graze a wall without entering it.
    CORNER_OFFSET = 1e-6

    def __init__(self, layout) -> None:
        self.layout = load_layout(layout)
        self.walls = np.asarray(self.layout.walls, dtype=np.float64).reshape(-1, 4)
        o, s = self.CORNER_OFFSET, self.layout.size
        corners = []
        for x0, y0, x1, y1 in self.walls:
            corners += [(x0 - o, y0 - o), (x1 + o, y0 - o), (x0 - o, y1 + o), (x1 + o, y1 + o)]
        c = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
        keep = (np.abs(c) <= s).all(-1) & ~self._inside(c)
        self.corners = c[keep]
        k = len(self.corners)
        vis = ~segment_blocked(self.corners[:, None], self.corners[None], self.walls) if k else np.zeros((0, 0), bool)
        w = np.linalg.norm(self.corners[:, None] - self.corners[None], axis=-1) if k else np.zeros((0, 0))
        if k:
            from scipy.sparse.csgraph import floyd_warshall

            self.corner_dist = floyd_warshall(np.where(vis, w, 0.0), directed=False)
        else:
            self.corner_dist = np.zeros((0, 0))

    @classmethod
    def for_layout(cls, layout) -> "GeodesicOracle":
        layout = load_layout(layout)
        return _cached_oracle(layout.walls, layout.size, layout.name)

    def _inside(self, pts: np.ndarray) -> np.ndarray:
        if len(self.walls) == 0:
            return np.zeros(pts.shape[:-1], dtype=bool)
        x, y, w = pts[..., None, 0], pts[..., None, 1], self.walls
        return ((x > w[:, 0]) & (x < w[:, 2]) & (y > w[:, 1]) & (y < w[:, 3])).any(-1)

    def _check(self, pts: np.ndarray) -> None:
        bad = (np.abs(pts) > self.layout.size + 1e-9).any(-1) | self._inside(pts)
        if bad.any():
            raise ValueError(f"point {pts[bad][0].tolist()} is not in free space of layout {self.layout.name!r}")

    def distance(self, p, q, chunk: int = 65536):
        as_torch = isinstance(p, torch.Tensor) or isinstance(q, torch.Tensor)
        to_np = lambda x: np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x, dtype=np.float64)  # noqa
        pn, qn = np.broadcast_arrays(to_np(p), to_np(q))
        shape = pn.shape[:-1]
        pn, qn = pn.reshape(-1, 2), qn.reshape(-1, 2)
        self._check(pn)
        self._check(qn)
        out = np.empty(len(pn))
        for s in range(0, len(pn), chunk):
            out[s:s + chunk] = self._distance(pn[s:s + chunk], qn[s:s + chunk])
        out = out.reshape(shape)
        return torch.as_tensor(out, dtype=torch.float32) if as_torch else out

    def _distance(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        direct = np.linalg.norm(p - q, axis=-1)
        if len(self.corners) == 0:
            return direct
        blocked = segment_blocked(p, q, self.walls)
        c = self.corners
        dp = np.linalg.norm(p[:, None] - c[None], axis=-1)  # [P, C]
        dq = np.linalg.norm(q[:, None] - c[None], axis=-1)
        dp = np.where(segment_blocked(p[:, None], c[None], self.walls), np.inf, dp)
        dq = np.where(segment_blocked(q[:, None], c[None], self.walls), np.inf, dq)
        via = (dp[:, :, None] + self.corner_dist[None] + dq[:, None, :]).min(axis=(1, 2))
        return np.where(blocked, via, direct)


@lru_cache(maxsize=16)
def _cached_oracle(walls, size, name) -> GeodesicOracle:
    return GeodesicOracle(Layout(walls=walls, size=size, name=name))


def wall_crossing_share(graph, walls, chunk: int = 65536) -> tuple[float, int]:
    """``(share, count)`` of an episodic memory graph in a maze: ``count`` enabled (not soft-disabled) directed
    metric edges of ``graph``, and the share
    of them whose straight segment between the two vertices' stored ``"position"`` crosses the open interior of
    a wall of ``walls`` (``[W, 4]`` ``x0, y0, x1, y1``; numpy or torch), by
    :func:`segment_blocked` (touching a wall's boundary does not count). ``share`` is NaN
    when there is no such edge or the graph stores no ``"position"``. Trajectory / user edges are ignored."""
    if graph.num_vertices == 0:
        return float("nan"), 0
    src, dst, _, _ = graph.edge_list(include_disabled=False, kind="metric")
    count = int(src.numel())
    if count == 0 or not graph.has_vertex_key("position"):
        return float("nan"), count
    pos = graph.vertex_data("position").detach().cpu().to(torch.float64).numpy().reshape(-1, 2)
    w = walls.detach().cpu().double().numpy() if isinstance(walls, torch.Tensor) else np.asarray(walls, np.float64)
    w = w.reshape(-1, 4)
    s, d = src.numpy(), dst.numpy()
    crossing = 0
    for i in range(0, count, chunk):  # bounded [chunk, W] temporaries
        crossing += int(segment_blocked(pos[s[i:i + chunk]], pos[d[i:i + chunk]], w).sum())
    return crossing / count, count
