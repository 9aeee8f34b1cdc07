"""Navigation between street views of a real city, as a batched goal-conditioned TorchRL environment.

The paper's StreetLearn experiment (section 3.1, Fig. 2) on street networks that well-kept packages ship (see
:mod:`uvpn_rl.envs.streets`): views about ``spacing`` metres apart along every street; the agent moves to the
adjacent view toward one of ``num_directions`` headings (east first, counter-clockwise), and stays where no
street goes that way.

Keys:

* ``"position"``, ``"goal_position"``: float32 ``[B, 2]`` ground truth in metres (for evaluation and figures;
  never an observation).
* ``"observation"``, ``"goal"`` (``obs_mode="state"``): float32 ``[B, D]``, what the agent sees around it and
  nothing else: a polar histogram of the streets within ``view_radius`` metres (``num_bearings`` bearings x
  ``num_rings`` distance rings, soft kernels so it changes smoothly as the agent moves), each street weighted by
  its seeded appearance colour (3 channels), plus the colour of the street the agent stands on. It holds no
  coordinate and no view id.
* ``"pixels"``, ``"goal_pixels"`` (``obs_mode="pixels"``): uint8 ``[B, 3, H, W]``, a north-up top-down render of
  the street layout within ``view_radius`` metres around the agent, streets drawn in their seeded colours among
  seeded landmarks (so that places are not all alike).
* ``"success"`` bool ``[B, 1]`` (within ``success_radius`` metres of the goal; default: at the goal's view),
  ``"step_count"``, ``"reward"`` (``success - 1``), ``"done"`` / ``"terminated"`` / ``"truncated"``.

Starts and goals are drawn uniformly among the views, or given in :meth:`reset` as ``"position"`` /
``"goal_position"`` (snapped to the nearest view; a point farther than ``spacing`` from every street raises
``ValueError``). The geodesic oracle (:meth:`geodesic_oracle`) is the shortest path along the streets, in metres.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ._common import GoalTaskMixin, batch_size_1d

from .streets import StreetMap, load_street_map

__all__ = ["StreetEnv", "StreetOracle", "street_state_features", "render_street_views"]


def _colours(num: int, seed: int) -> np.ndarray:
    """Seeded, saturated appearance colours in [0.25, 1]^3, one per street."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(0.25, 1.0, (num, 3))
    c[np.arange(num), rng.integers(0, 3, num)] *= 0.3  # one dim channel: hues, not greys
    return c


def _street_points(smap: StreetMap, step: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step`` metres along every street segment, and the street of each."""
    i, k = np.nonzero(smap.neighbours >= 0)
    j = smap.neighbours[i, k]
    keep = i < j
    i, j = i[keep], j[keep]
    a, b = smap.positions[i], smap.positions[j]
    n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(np.int64))
    seg = np.repeat(np.arange(i.size), n + 1)
    t = np.concatenate([np.linspace(0, 1, m + 1) for m in n])
    pts = a[seg] + (b - a)[seg] * t[:, None]
    # a segment's street: that of its endpoint that is not a junction (interior views have one street)
    street = np.where(smap.street[i] == smap.street[j], smap.street[i], smap.street[j])
    return pts, street[seg]


def _landmarks(smap: StreetMap, seed: int, every: float = 25.0, margin: float = 0.0):
    """Seeded landmarks (buildings, trees) over the map: positions ``[L, 2]``, colours ``[L, 3]``, radii ``[L]``
    (metres), about one per ``every`` x ``every`` metres, none on a street."""
    from scipy.spatial import cKDTree

    lo, hi = smap.positions.min(0) - margin, smap.positions.max(0) + margin
    rng = np.random.default_rng(seed + 7919)
    n = int(np.prod(hi - lo) / every ** 2)
    pos = np.stack([rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n)], 1)
    col = rng.uniform(0.15, 0.6, (n, 3))
    rad = rng.uniform(2.0, 6.0, n)
    pts, _ = _street_points(smap, step=2.0)
    d, _ = cKDTree(pts).query(pos)
    off = d > rad + 4.0
    return pos[off], col[off], rad[off]


def _polar(rel: np.ndarray, feat: np.ndarray, view_radius: float, num_bearings: int, num_rings: int) -> np.ndarray:
    """``[num_bearings, num_rings, C]``: soft polar histogram of points ``rel`` (relative metres) carrying ``feat``."""
    centres = (np.arange(num_rings) + 0.5) * (view_radius / num_rings)
    sigma = view_radius / num_rings / 2
    bearings = np.arange(num_bearings) * (2 * math.pi / num_bearings)
    r = np.linalg.norm(rel, axis=1)
    theta = np.arctan2(rel[:, 1], rel[:, 0])
    ring = np.exp(-0.5 * ((r[:, None] - centres) / sigma) ** 2)  # [P, R]
    bear = np.clip(np.cos(theta[:, None] - bearings), 0, None) ** 4  # [P, B]
    bear[r < 1e-6] = 1.0 / num_bearings
    return np.einsum("pb,pr,pc->brc", bear, ring, feat) * (2.0 / (view_radius / num_rings))


def street_state_features(smap: StreetMap, colours: np.ndarray, view_radius: float = 80.0, num_bearings: int = 8,
                          num_rings: int = 3, seed: int = 0) -> np.ndarray:
    """float32 ``[V, 2 * num_bearings * num_rings * 3 + 3]``: the state observation of every view (module doc):
    the streets and the landmarks around the agent as soft polar histograms of their colours, and the colour of
    the street it stands on."""
    from scipy.spatial import cKDTree

    pts, street = _street_points(smap, step=2.0)
    tree = cKDTree(pts)
    land, land_col, land_rad = _landmarks(smap, seed, margin=view_radius)
    land_tree = cKDTree(land)
    reach = view_radius * (1 + 1 / num_rings)
    V = smap.num_views
    out = []
    for v in range(V):
        p = smap.positions[v]
        idx = np.asarray(tree.query_ball_point(p, reach), np.int64)
        rel = pts[idx] - p
        col = colours[street[idx]]
        streets = _polar(rel, col, view_radius, num_bearings, num_rings)
        li = np.asarray(land_tree.query_ball_point(p, reach), np.int64)
        marks = _polar(land[li] - p, land_col[li] * land_rad[li, None] / 4.0, view_radius, num_bearings, num_rings)
        r = np.linalg.norm(rel, axis=1)
        near = r < 0.5 * smap.spacing
        own = col[near].mean(0) if near.any() else col[np.argmin(r)]
        out.append(np.concatenate([streets.reshape(-1), 4.0 * marks.reshape(-1), own]))
    return np.asarray(out, np.float32)


def render_street_views(smap: StreetMap, colours: np.ndarray, view_radius: float = 80.0, image_size: int = 64,
                        seed: int = 0, street_width: float = 6.0, landmark_every: float = 25.0) -> np.ndarray:
    """uint8 ``[V, 3, S, S]``: the pixel observation of every view (module doc)."""
    S = int(image_size)
    mpp = 2 * view_radius / S  # metres per pixel
    pad = S // 2 + 2
    lo = smap.positions.min(0)
    hi = smap.positions.max(0)
    W = int(math.ceil((hi[0] - lo[0]) / mpp)) + 2 * pad
    H = int(math.ceil((hi[1] - lo[1]) / mpp)) + 2 * pad
    # pixel centres in metres (row 0 = north)
    xs = lo[0] + (np.arange(W) - pad + 0.5) * mpp
    ys = hi[1] - (np.arange(H) - pad + 0.5) * mpp
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx.reshape(-1), gy.reshape(-1)], 1)
    from scipy.spatial import cKDTree

    pts, street = _street_points(smap, step=min(1.0, mpp / 2))
    d, i = cKDTree(pts).query(grid, distance_upper_bound=3 * street_width)
    img = np.full((H * W, 3), 0.08)
    # seeded landmarks (buildings, trees): coloured blobs off the streets (the same as the state's)
    land, land_col, land_rad = _landmarks(smap, seed, landmark_every, margin=view_radius)
    if len(land):
        dl, il = cKDTree(land).query(grid)
        hit = dl < land_rad[il]
        img[hit] = land_col[il[hit]]
    on = d < street_width / 2
    img[on] = colours[street[i[on]]]
    edge = (d >= street_width / 2) & (d < street_width / 2 + mpp)  # kerb: a thin light border
    img[edge] = 0.5 * img[edge] + 0.35
    raster = (np.clip(img, 0, 1) * 255).astype(np.uint8).reshape(H, W, 3).transpose(2, 0, 1)
    col = np.floor((smap.positions[:, 0] - lo[0]) / mpp).astype(np.int64) + pad - S // 2
    row = np.floor((hi[1] - smap.positions[:, 1]) / mpp).astype(np.int64) + pad - S // 2
    out = np.empty((smap.num_views, 3, S, S), np.uint8)
    for v in range(smap.num_views):
        out[v] = raster[:, row[v]:row[v] + S, col[v]:col[v] + S]
    # the agent at the centre (a small white cross), as the maze draws its robot
    c = S // 2
    out[:, :, c - 1:c + 1, c - 2:c + 2] = 255
    out[:, :, c - 2:c + 2, c - 1:c + 1] = 255
    return out


class StreetOracle:
    """Street distance (metres) between arbitrary points, each snapped to its nearest view; evaluation only."""

    def __init__(self, smap: StreetMap) -> None:
        self.map = smap

    def distance(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        a, _ = self.map.nearest(np.asarray(p).reshape(-1, 2))
        b, _ = self.map.nearest(np.asarray(q).reshape(-1, 2))
        return self.map.geodesic(a, b)


class StreetEnv(GoalTaskMixin, EnvBase):
    """Batched goal-conditioned navigation between the street views of a real city (module doc).

    Args:
        city: ``"manhattan"``, ``"helsinki"`` or the path of a ``.graphml`` / ``.osm.pbf`` street map.
        batch_size: ``[B]`` independent episodes on the same map.
        obs_mode: ``"state"`` (coordinate-free local descriptor) or ``"pixels"`` (local top-down render).
        num_directions: heading bins of the action set.
        spacing: metres between consecutive views.
        max_views: the size of the square sub-area around the map's centre, in views (``None``: whole map).
        view_radius: how far the agent sees, metres.
        success_radius: arrival radius in metres (``None``: the goal's own view only).
        max_steps: episode length before truncation.
        image_size: side of pixel observations.
        appearance_seed: seed of the streets' colours and of the landmarks (the same map looks the same
            in every worker).
        seed: seed of the env's own generator (start and goal draws).
    """

    batch_locked = True
    action_mode = "discrete"

    def __init__(self, city: str = "manhattan", *, batch_size: Sequence[int] | int = (1,), obs_mode: str = "state",
                 num_directions: int = 8, spacing: float = 10.0, max_views: int | None = None,
                 view_radius: float = 80.0, success_radius: float | None = None, max_steps: int = 300,
                 image_size: int = 64, appearance_seed: int = 0, seed: int | None = None,
                 device: Any = "cpu") -> None:
        batch_size = batch_size_1d(batch_size)
        if obs_mode not in ("state", "pixels"):
            raise ValueError(f"street obs_mode must be 'state' or 'pixels', got {obs_mode!r}")
        if not (isinstance(num_directions, int) and num_directions >= 3):
            raise ValueError(f"num_directions must be an int >= 3, got {num_directions!r}")
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"max_steps must be an int >= 1, got {max_steps!r}")
        if not (math.isfinite(view_radius) and view_radius > 0):
            raise ValueError(f"view_radius must be a positive number of metres, got {view_radius!r}")
        if success_radius is not None and not (math.isfinite(success_radius) and success_radius >= 0):
            raise ValueError(f"success_radius must be >= 0 metres or None, got {success_radius!r}")
        super().__init__(device=device, batch_size=batch_size)
        self.map = load_street_map(city, float(spacing), max_views)
        self.city, self.obs_mode, self.num_directions = str(city), obs_mode, num_directions
        self.step_size = float(spacing)  # one move: about one view spacing (the unit of the value's steps)
        self.success_radius = 1e-6 if success_radius is None else float(success_radius)
        self.max_steps, self.image_size, self.view_radius = max_steps, image_size, float(view_radius)
        colours = _colours(int(self.map.street.max()) + 1, appearance_seed)
        self._pos = torch.as_tensor(self.map.positions, dtype=torch.float32, device=self.device)
        self._next = torch.as_tensor(self.map.transitions(num_directions), device=self.device)
        if obs_mode == "state":
            table = street_state_features(self.map, colours, self.view_radius, seed=appearance_seed)
        else:
            table = render_street_views(self.map, colours, self.view_radius, image_size, seed=appearance_seed)
        self._obs_table = torch.as_tensor(table, device=self.device)
        self._make_specs()
        self.set_seed(0 if seed is None else seed)

    @property
    def obs_key(self) -> str:
        return "observation" if self.obs_mode == "state" else "pixels"

    @property
    def goal_key(self) -> str:
        return "goal" if self.obs_mode == "state" else "goal_pixels"

    @property
    def num_views(self) -> int:
        return self.map.num_views

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, dev = self.batch_size, self.device
        ext = float(self.map.extent.max())
        box = lambda: Bounded(0.0, ext, shape=(*B, 2), dtype=torch.float32, device=dev)  # noqa: E731
        obs = {"position": box(), "goal_position": box(),
               "success": Binary(n=1, shape=(*B, 1), dtype=torch.bool, device=dev),
               "step_count": Bounded(0, self.max_steps, shape=(*B, 1), dtype=torch.int64, device=dev)}
        shape = tuple(self._obs_table.shape[1:])
        if self.obs_mode == "state":
            obs.update(observation=Unbounded(shape=(*B, *shape), dtype=torch.float32, device=dev),
                       goal=Unbounded(shape=(*B, *shape), dtype=torch.float32, device=dev))
        else:
            img = lambda: Bounded(0, 255, shape=(*B, *shape), dtype=torch.uint8, device=dev)  # noqa: E731
            obs.update(pixels=img(), goal_pixels=img())
        self.observation_spec = Composite(obs, shape=B, device=dev)
        self.action_spec = Categorical(self.num_directions, shape=B, dtype=torch.int64, device=dev)
        self._set_task_specs()

    # ------------------------------------------------------------------ views
    def views_at(self, points, what: str = "point") -> torch.Tensor:
        """int64 view index nearest each point ``[..., 2]`` (metres); farther than ``spacing`` raises."""
        p = torch.as_tensor(points, dtype=torch.float64).reshape(-1, 2).cpu().numpy()
        if not np.isfinite(p).all():
            raise ValueError(f"{what} has non-finite coordinates")
        idx, dist = self.map.nearest(p)
        bad = dist > self.map.spacing
        if bad.any():
            i = int(np.nonzero(bad)[0][0])
            raise ValueError(f"{what} {p[i].tolist()} (row {i}) is {dist[i]:.1f} m from the nearest street view of "
                             f"{self.city!r} (at most {self.map.spacing:g} m allowed)")
        return torch.as_tensor(idx, device=self.device)

    def sample_free(self, n: int, generator: torch.Generator | None = None, clearance: float = 0.0) -> torch.Tensor:
        """Positions ``[n, 2]`` of ``n`` views drawn uniformly (``clearance`` is accepted for the Maze's API)."""
        generator = self.rng if generator is None else generator
        idx = torch.randint(self.num_views, (int(n),), generator=generator, device=self.device)
        return self._pos[idx].clone()

    def observation_at(self, points: torch.Tensor, key: str | None = None) -> torch.Tensor:
        """The observation (``obs_key``) at each position ``[N, 2]`` (e.g. graph vertices, evaluation pairs)."""
        key = self.obs_key if key is None else key
        if key not in ("observation", "goal", "pixels", "goal_pixels"):
            raise ValueError(f"unknown observation key {key!r}")
        return self._obs_table[self.views_at(points)]

    def render_points(self, points: torch.Tensor) -> torch.Tensor:
        """uint8 ``[N, 3, S, S]`` frames at ``points`` (pixel mode), as :meth:`MazeEnv.render_points`."""
        if self.obs_mode != "pixels":
            raise ValueError("render_points needs obs_mode='pixels'")
        return self.observation_at(points)

    def geodesic_oracle(self) -> StreetOracle:
        return StreetOracle(self.map)

    # ------------------------------------------------------------------ dynamics
    def _observe(self, view: torch.Tensor, goal_view: torch.Tensor, steps: torch.Tensor) -> TensorDict:
        pos, goal = self._pos[view], self._pos[goal_view]
        success = (pos - goal).norm(dim=-1, keepdim=True) <= self.success_radius
        out = {"position": pos, "goal_position": goal, "success": success, "step_count": steps,
               self.obs_key: self._obs_table[view], self.goal_key: self._obs_table[goal_view]}
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        given = tensordict if tensordict is not None else {}
        B = self.batch_size[0]

        def draw(key, what):
            if key in given.keys():
                pts = given[key]
                if tuple(pts.shape) != (B, 2):
                    raise ValueError(f"{what} must have shape {[B, 2]}, got {list(pts.shape)}")
                return self.views_at(pts, what)
            return torch.randint(self.num_views, (B,), generator=self.rng, device=self.device)

        view, goal = draw("position", "start position"), draw("goal_position", "goal position")
        td = self._observe(view, goal, torch.zeros(B, 1, dtype=torch.int64, device=self.device))
        false = torch.zeros(B, 1, dtype=torch.bool, device=self.device)
        td.update({"done": false, "terminated": false.clone(), "truncated": false.clone()})
        return td

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict["action"]
        if action.shape != self.batch_size or action.is_floating_point():
            raise ValueError(f"action must be int64 of shape {list(self.batch_size)}, got {action.dtype} "
                             f"{list(action.shape)}")
        bad = (action < 0) | (action >= self.num_directions)
        if bad.any():
            raise ValueError(f"action {action[bad][0].item()} is outside the action set [0, {self.num_directions})")
        view = self.views_at(tensordict["position"], "position")
        goal = self.views_at(tensordict["goal_position"], "goal position")
        view = self._next[view, action]
        steps = tensordict["step_count"] + 1
        td = self._observe(view, goal, steps)
        success = td["success"]
        truncated = (steps >= self.max_steps) & ~success
        td.update({"reward": success.to(torch.float32) - 1.0, "done": success | truncated,
                   "terminated": success.clone(), "truncated": truncated})
        return td
