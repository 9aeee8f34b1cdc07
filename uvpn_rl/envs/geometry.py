"""Batched geometry of the point-mass Maze, in torch: swept collision, free-space tests, rendering.

All functions work on a batch of points ``[B, 2]`` and walls ``[W, 4]`` (``x0, y0, x1, y1``).
"""

from __future__ import annotations

import torch

__all__ = ["inside_walls", "sweep", "render_positions", "render_background"]

# How far (in arena units) a blocked move stops short of the wall it would hit.
CONTACT_MARGIN = 1e-4


def inside_walls(points: torch.Tensor, walls: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """Bool ``[B]``: the point lies inside (or within ``margin`` of) some wall. Boundaries count as outside."""
    if walls.numel() == 0:
        return torch.zeros(points.shape[:-1], dtype=torch.bool, device=points.device)
    x, y = points[..., 0:1], points[..., 1:2]
    return ((x > walls[:, 0] - margin) & (x < walls[:, 2] + margin)
            & (y > walls[:, 1] - margin) & (y < walls[:, 3] + margin)).any(-1)


def sweep(pos: torch.Tensor, delta: torch.Tensor, walls: torch.Tensor, size: float) -> torch.Tensor:
    """Move ``pos`` by ``delta``, stopping just before the first wall or arena edge on the segment.

    Swept (continuous) collision with the slab method: for each wall the entry time ``t`` in ``[0, 1]``
    of the segment ``pos + t * delta`` is computed and the move stops ``CONTACT_MARGIN`` before the earliest
    one, so no step size can tunnel through a wall. A wall that already contains ``pos`` (it was inserted on
    top of the robot) does not block, so the robot can leave it.
    """
    eps = 1e-12
    t_stop = torch.ones(pos.shape[:-1], dtype=pos.dtype, device=pos.device)
    # Arena: the largest t keeping the point inside [-size, size]^2 (shrunk by the margin).
    lim = size - CONTACT_MARGIN
    for k in range(2):
        d, p = delta[..., k], pos[..., k]
        t_hi = torch.where(d > eps, (lim - p) / d.clamp_min(eps), torch.ones_like(p))
        t_lo = torch.where(d < -eps, (-lim - p) / d.clamp_max(-eps), torch.ones_like(p))
        t_stop = torch.minimum(t_stop, torch.minimum(t_hi, t_lo).clamp(0.0, 1.0))
    if walls.numel():
        p = pos.unsqueeze(-2)  # [B, 1, 2]
        d = delta.unsqueeze(-2)
        lo, hi = walls[:, :2], walls[:, 2:]  # [W, 2]
        inv = 1.0 / torch.where(d.abs() > eps, d, torch.full_like(d, eps))
        t1, t2 = (lo - p) * inv, (hi - p) * inv
        tmin, tmax = torch.minimum(t1, t2), torch.maximum(t1, t2)
        # Axis with no motion: the slab is either always (inside) or never (outside) crossed.
        still = d.abs() <= eps
        in_slab = (p > lo) & (p < hi)
        big = torch.full_like(tmin, float("inf"))
        tmin = torch.where(still, torch.where(in_slab, -big, big), tmin)
        tmax = torch.where(still, torch.where(in_slab, big, -big), tmax)
        t_enter = tmin.max(-1).values  # [B, W]
        t_exit = tmax.min(-1).values
        hit = (t_enter <= t_exit) & (t_enter >= 0.0) & (t_enter <= 1.0)
        t_hit = torch.where(hit, t_enter, torch.full_like(t_enter, float("inf"))).min(-1).values
        step_len = delta.norm(dim=-1).clamp_min(eps)
        t_wall = (t_hit - CONTACT_MARGIN / step_len).clamp_min(0.0)
        t_stop = torch.minimum(t_stop, t_wall)
    return pos + delta * t_stop.unsqueeze(-1)


def render_background(walls: torch.Tensor, size: float, height: int, width: int,
                      wall_color=(96, 96, 96), floor_color=(255, 255, 255)) -> torch.Tensor:
    """The static part of a frame: uint8 ``[3, H, W]`` with walls drawn over the floor (y axis up)."""
    xs = -size + (torch.arange(width, dtype=torch.float32, device=walls.device) + 0.5) * (2 * size / width)
    ys = size - (torch.arange(height, dtype=torch.float32, device=walls.device) + 0.5) * (2 * size / height)
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1)  # [H, W, 2]
    wall = inside_walls(grid.reshape(-1, 2), walls).reshape(height, width)
    floor = torch.tensor(floor_color, dtype=torch.uint8, device=walls.device).view(3, 1, 1)
    wc = torch.tensor(wall_color, dtype=torch.uint8, device=walls.device).view(3, 1, 1)
    return torch.where(wall.unsqueeze(0), wc, floor)


def render_positions(background: torch.Tensor, pos: torch.Tensor, size: float, half_extent: float,
                     color=(0, 0, 255)) -> torch.Tensor:
    """Draw the robot (a square of half-width ``half_extent``) at ``pos [*B, 2]`` on ``background``.

    Returns uint8 ``[*B, 3, H, W]``; one broadcasted ``where`` for the whole batch.
    """
    _, H, W = background.shape
    batch = pos.shape[:-1]
    pos = pos.reshape(-1, 2)
    xs = -size + (torch.arange(W, dtype=pos.dtype, device=pos.device) + 0.5) * (2 * size / W)
    ys = size - (torch.arange(H, dtype=pos.dtype, device=pos.device) + 0.5) * (2 * size / H)
    # At least one pixel is drawn: the extent is never below half a pixel.
    ext = max(half_extent, size / min(H, W))
    mx = (xs - pos[:, 0:1]).abs() <= ext  # [B, W]
    my = (ys - pos[:, 1:2]).abs() <= ext  # [B, H]
    mask = (my.unsqueeze(-1) & mx.unsqueeze(-2)).unsqueeze(1)  # [B, 1, H, W]
    col = torch.tensor(color, dtype=torch.uint8, device=pos.device).view(1, 3, 1, 1)
    out = torch.where(mask, col, background.unsqueeze(0))
    return out.reshape(*batch, 3, H, W)
