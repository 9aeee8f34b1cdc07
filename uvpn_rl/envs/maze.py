"""The paper's point-mass Maze as a batched, goal-conditioned TorchRL environment.

A point robot (drawn as a blue square) moves in the arena ``[-size, size]^2`` among axis-aligned walls.
Everything is vectorised in torch over ``batch_size=[B]`` independent episodes that share one layout.

Keys (see ``MazeEnv`` for the specs):

* ``"position"``, ``"goal_position"``: float32 ``[B, 2]`` ground truth, always present.
* ``"observation"``, ``"goal"``: float32 ``[B, 2]`` (state / both modes): the position and the goal.
* ``"pixels"``, ``"goal_pixels"``: uint8 ``[B, 3, H, W]`` (pixels / both modes): a top-down render of the
  robot at its position and at the goal.
* ``"success"``: bool ``[B, 1]``, the robot is within ``success_radius`` of the goal.
* ``"step_count"``: int64 ``[B, 1]``; ``"done"`` on success or after ``max_steps`` (``"truncated"``).
* ``"reward"``: float32 ``[B, 1]``, ``success - 1`` (``-1`` per step, ``0`` on arrival).
* ``"action"``: int64 ``[B]`` index into ``num_directions`` compass moves of length ``step_size``
  (discrete, default), or float32 ``[B, 2]`` displacement clipped to ``[-step_size, step_size]`` (continuous).

The environment is non-stationary on purpose: :meth:`MazeEnv.set_layout` / :meth:`MazeEnv.add_walls` change
the walls while episodes run; the change takes effect at the next step for every batch element.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite
from torchrl.envs import EnvBase

from ._common import GoalTaskMixin, batch_size_1d
from .geometry import inside_walls, render_background, render_positions, sweep
from .layout import Layout, load_layout

__all__ = ["MazeEnv", "OBS_MODES", "ACTION_MODES"]

OBS_MODES = ("state", "pixels", "both")
ACTION_MODES = ("discrete", "continuous")


class MazeEnv(GoalTaskMixin, EnvBase):
    """Batched goal-conditioned point-mass maze.

    Args:
        layout: a layout name (``open``, ``c_maze``, ``four_rooms``), YAML path, mapping, wall list or ``Layout``.
        batch_size: number of independent episodes, e.g. ``[64]``.
        obs_mode: ``"state"``, ``"pixels"`` or ``"both"``.
        action_mode: ``"discrete"`` (``num_directions`` compass moves) or ``"continuous"``.
        num_directions: size of the discrete action set (8: E, NE, N, NW, W, SW, S, SE).
        step_size: length of one move, in arena units.
        success_radius: distance to the goal that counts as arrival (default: ``step_size``).
        max_steps: episode length before truncation.
        image_size: side of the rendered frames in pixels (>= 16).
        robot_half_extent: half-width of the drawn robot square, in arena units.
        slide: a move blocked by a wall continues along the wall (its normal part dropped); else it stops.
        seed: seed of the env's own generator (start and goal sampling).

    The caller can choose starts and goals: pass ``"position"`` and/or ``"goal_position"`` ``[B, 2]`` in the
    tensordict given to :meth:`reset`. A point outside the arena or inside a wall raises ``ValueError``.
    """

    batch_locked = True

    def __init__(self, layout: Any = "c_maze", *, batch_size: Sequence[int] | int = (1,), obs_mode: str = "state",
                 action_mode: str = "discrete", num_directions: int = 8, step_size: float = 0.1,
                 success_radius: float | None = None, max_steps: int = 100, image_size: int = 64,
                 robot_half_extent: float = 0.06, slide: bool = True, seed: int | None = None,
                 device: Any = "cpu") -> None:
        batch_size = batch_size_1d(batch_size)
        if obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs_mode {obs_mode!r}; expected one of {OBS_MODES}")
        if action_mode not in ACTION_MODES:
            raise ValueError(f"unknown action_mode {action_mode!r}; expected one of {ACTION_MODES}")
        if not (isinstance(num_directions, int) and num_directions >= 2):
            raise ValueError(f"num_directions must be an int >= 2, got {num_directions!r}")
        if not (math.isfinite(step_size) and step_size > 0):
            raise ValueError(f"step_size must be positive, got {step_size!r}")
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"max_steps must be an int >= 1, got {max_steps!r}")
        if not (isinstance(image_size, int) and image_size >= 16):
            raise ValueError(f"image_size must be an int >= 16 (pixels), got {image_size!r}")
        super().__init__(device=device, batch_size=batch_size)
        self.layout = load_layout(layout)
        self.size = float(self.layout.size)
        self.obs_mode, self.action_mode = obs_mode, action_mode
        self.num_directions, self.step_size = num_directions, float(step_size)
        self.success_radius = float(step_size if success_radius is None else success_radius)
        if not self.success_radius > 0:
            raise ValueError(f"success_radius must be positive, got {success_radius!r}")
        self.max_steps, self.image_size = max_steps, image_size
        self.robot_half_extent = float(robot_half_extent)
        self.slide = bool(slide)
        angles = torch.arange(num_directions, dtype=torch.float32) * (2 * math.pi / num_directions)
        self.directions = (torch.stack([angles.cos(), angles.sin()], -1) * self.step_size).to(self.device)
        self._install_layout(self.layout)
        self._make_specs()
        self.set_seed(0 if seed is None else seed)

    # ------------------------------------------------------------------ layout
    @property
    def state_mode(self) -> bool:
        return self.obs_mode in ("state", "both")

    @property
    def pixel_mode(self) -> bool:
        return self.obs_mode in ("pixels", "both")

    def _install_layout(self, layout: Layout) -> None:
        if abs(layout.size - self.size) > 1e-9:
            raise ValueError(f"layout {layout.name!r} has arena size {layout.size}, the env was built for {self.size}")
        self.layout = layout
        self.walls = layout.walls_tensor(self.device)
        self.background = render_background(self.walls, self.size, self.image_size, self.image_size)

    def set_layout(self, layout: Any) -> None:
        """Replace all walls (e.g. ``c_maze`` -> ``four_rooms``); effective at the next step."""
        self._install_layout(load_layout(layout))

    def add_walls(self, walls: Sequence[Sequence[float]]) -> None:
        """Insert walls ``[[x0, y0, x1, y1], ...]`` while episodes run; effective at the next step."""
        self._install_layout(self.layout.with_walls(walls))

    def in_free_space(self, points: torch.Tensor) -> torch.Tensor:
        """Bool ``[...]``: inside the arena and outside every wall."""
        inside_arena = (points.abs() <= self.size).all(-1)
        return inside_arena & ~inside_walls(points, self.walls)

    def sample_free(self, n: int, generator: torch.Generator | None = None, clearance: float = 0.0) -> torch.Tensor:
        """``n`` points drawn uniformly from free space (rejection sampling, vectorised)."""
        generator = self.rng if generator is None else generator
        out = torch.empty(0, 2, device=self.device)
        for _ in range(100):
            cand = (torch.rand(max(2 * n, 64), 2, generator=generator, device=self.device) * 2 - 1) * (
                self.size - clearance)
            ok = ~inside_walls(cand, self.walls, margin=clearance)
            out = torch.cat([out, cand[ok]])
            if len(out) >= n:
                return out[:n]
        raise RuntimeError(f"layout {self.layout.name!r} has (almost) no free space to sample from")

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, s, dev = self.batch_size, self.size, self.device
        box = lambda: Bounded(-s, s, shape=(*B, 2), dtype=torch.float32, device=dev)  # noqa: E731
        img = lambda: Bounded(0, 255, shape=(*B, 3, self.image_size, self.image_size), dtype=torch.uint8,  # noqa
                              device=dev)
        obs = {"position": box(), "goal_position": box(),
               "success": Binary(n=1, shape=(*B, 1), dtype=torch.bool, device=dev),
               "step_count": Bounded(0, self.max_steps, shape=(*B, 1), dtype=torch.int64, device=dev)}
        if self.state_mode:
            obs.update(observation=box(), goal=box())
        if self.pixel_mode:
            obs.update(pixels=img(), goal_pixels=img())
        self.observation_spec = Composite(obs, shape=B, device=dev)
        if self.action_mode == "discrete":
            self.action_spec = Categorical(self.num_directions, shape=B, dtype=torch.int64, device=dev)
        else:
            self.action_spec = Bounded(-self.step_size, self.step_size, shape=(*B, 2), dtype=torch.float32,
                                       device=dev)
        self._set_task_specs()

    # ------------------------------------------------------------------ dynamics
    def _check_points(self, points: torch.Tensor, what: str) -> torch.Tensor:
        points = torch.as_tensor(points, dtype=torch.float32, device=self.device)
        if points.shape != (*self.batch_size, 2):
            raise ValueError(f"{what} must have shape {[*self.batch_size, 2]}, got {list(points.shape)}")
        bad = ~self.in_free_space(points)
        if bad.any():
            i = int(bad.nonzero()[0, 0])
            p = points[i].tolist()
            where = "outside the arena" if (points[i].abs() > self.size).any() else "inside a wall"
            raise ValueError(f"{what} {p} (batch element {i}) is {where} of layout {self.layout.name!r}")
        return points

    def _render(self, points: torch.Tensor, rows: torch.Tensor | None) -> torch.Tensor:
        """Frames of the robot at ``points``; with ``rows``, only those rows are drawn (the rest is unset)."""
        if rows is None:
            return render_positions(self.background, points, self.size, self.robot_half_extent)
        out = torch.empty(*self.batch_size, 3, self.image_size, self.image_size, dtype=torch.uint8,
                          device=self.device)
        out[rows] = render_positions(self.background, points[rows], self.size, self.robot_half_extent)
        return out

    def _observe(self, pos: torch.Tensor, goal: torch.Tensor, steps: torch.Tensor,
                 goal_pixels: torch.Tensor | None = None, rows: torch.Tensor | None = None) -> TensorDict:
        success = ((pos - goal).norm(dim=-1, keepdim=True) <= self.success_radius)
        out = {"position": pos, "goal_position": goal, "success": success, "step_count": steps}
        if self.state_mode:
            out["observation"] = pos
            out["goal"] = goal
        if self.pixel_mode:
            out["pixels"] = self._render(pos, rows)
            out["goal_pixels"] = goal_pixels if goal_pixels is not None else self._render(goal, rows)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        # On partial resets `tensordict` holds only "_reset": values are returned for the whole batch and
        # EnvBase keeps the old ones where "_reset" is False.
        given = tensordict if tensordict is not None else {}
        reset = given.get("_reset", None) if tensordict is not None else None
        rows = None if reset is None or reset.all() else reset.reshape(self.batch_size).nonzero().squeeze(-1)
        pos = (self._check_points(given["position"], "start position") if "position" in given.keys()
               else self._sample_rows(rows))
        goal = (self._check_points(given["goal_position"], "goal position") if "goal_position" in given.keys()
                else self._sample_rows(rows))
        steps = torch.zeros(*self.batch_size, 1, dtype=torch.int64, device=self.device)
        td = self._observe(pos, goal, steps, rows=rows)
        false = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        td.update({"done": false, "terminated": false.clone(), "truncated": false.clone()})
        return td

    def _reset_proc_data(self, tensordict, tensordict_reset):
        # Partial (auto-)resets: EnvBase merges old and new values with a masked `where` over every key, which
        # for uint8 frames costs ~10x a copy. Only the reset rows are copied here instead; the rows that were
        # not reset keep their values, and the merged tensors are new (the trajectory already written keeps
        # the old ones).
        reset = tensordict.get("_reset", None) if tensordict is not None else None
        if reset is None or reset.all():
            return super()._reset_proc_data(tensordict, tensordict_reset)
        self._complete_done(self.full_done_spec, tensordict_reset)
        rows = tensordict.pop("_reset").reshape(self.batch_size).nonzero().squeeze(-1)
        for key, new in tensordict_reset.items():
            old = tensordict.get(key, None)
            if old is None:
                merged = torch.zeros_like(new)
            else:
                merged = old.clone()
            merged[rows] = new[rows]
            tensordict.set(key, merged)
        return tensordict

    def _sample_rows(self, rows: torch.Tensor | None) -> torch.Tensor:
        """Free points for the whole batch; on a partial reset only the reset rows are drawn (others unset)."""
        if rows is None:
            return self.sample_free(self.batch_size[0])
        out = torch.zeros(*self.batch_size, 2, device=self.device)
        out[rows] = self.sample_free(rows.numel())
        return out

    def _delta(self, action: torch.Tensor) -> torch.Tensor:
        if self.action_mode == "discrete":
            if action.shape != self.batch_size:
                raise ValueError(f"discrete action must have shape {list(self.batch_size)}, got {list(action.shape)}")
            if action.is_floating_point():
                raise ValueError(f"discrete action must be an integer index, got dtype {action.dtype}")
            bad = (action < 0) | (action >= self.num_directions)
            if bad.any():
                raise ValueError(f"action {action[bad][0].item()} is outside the action set "
                                 f"[0, {self.num_directions})")
            return self.directions[action]
        if action.shape != (*self.batch_size, 2):
            raise ValueError(f"continuous action must have shape {[*self.batch_size, 2]}, got {list(action.shape)}")
        if not torch.isfinite(action).all():
            raise ValueError("continuous action has non-finite entries")
        return action.to(torch.float32).clamp(-self.step_size, self.step_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        delta = self._delta(tensordict["action"])
        pos = sweep(tensordict["position"], delta, self.walls, self.size, slide=self.slide)
        goal = tensordict["goal_position"]
        steps = tensordict["step_count"] + 1
        td = self._observe(pos, goal, steps, tensordict.get("goal_pixels", None))
        success = td["success"]
        truncated = (steps >= self.max_steps) & ~success
        td.update({"reward": success.to(torch.float32) - 1.0, "done": success | truncated,
                   "terminated": success.clone(), "truncated": truncated})
        return td

    # ------------------------------------------------------------------ helpers
    def render_points(self, points: torch.Tensor) -> torch.Tensor:
        """Render the robot at arbitrary points ``[N, 2]`` (e.g. graph vertices) on the current layout."""
        return render_positions(self.background, points.to(self.device, torch.float32), self.size,
                                self.robot_half_extent)

    def geodesic_oracle(self):
        """The exact free-space distance oracle of the current layout (cached per layout)."""
        from .geodesic import GeodesicOracle

        return GeodesicOracle.for_layout(self.layout)
