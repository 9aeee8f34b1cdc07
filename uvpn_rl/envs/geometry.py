"""Batched geometry of the point-mass Maze, in torch: swept collision, free-space tests, rendering.

All functions work on a batch of points ``[B, 2]`` and walls ``[W, 4]`` (``x0, y0, x1, y1``).
"""

from __future__ import annotations

import math

import numba
import torch

__all__ = ["inside_walls", "sweep", "render_positions", "render_background"]

# How far (in arena units) a blocked move stops short of the wall it would hit.
CONTACT_MARGIN = 1e-4


@numba.njit(cache=True, nogil=True)
def _inside_kernel(pts, walls, margin, out):  # pragma: no cover - compiled
    for i in range(pts.shape[0]):
        x, y = pts[i, 0], pts[i, 1]
        hit = False
        for w in range(walls.shape[0]):
            if (x > walls[w, 0] - margin and x < walls[w, 2] + margin and y > walls[w, 1] - margin
                    and y < walls[w, 3] + margin):
                hit = True
                break
        out[i] = hit


def inside_walls(points: torch.Tensor, walls: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """Bool ``[B]``: the point lies inside (or within ``margin`` of) some wall. Boundaries count as outside."""
    if walls.numel() == 0:
        return torch.zeros(points.shape[:-1], dtype=torch.bool, device=points.device)
    if points.device.type == "cpu" and points.ndim == 2 and not points.requires_grad:
        out = torch.empty(points.shape[0], dtype=torch.bool)
        _inside_kernel(points.detach().numpy(), walls.to(points.dtype).numpy(), float(margin), out.numpy())
        return out
    x, y = points[..., 0:1], points[..., 1:2]
    return ((x > walls[:, 0] - margin) & (x < walls[:, 2] + margin)
            & (y > walls[:, 1] - margin) & (y < walls[:, 3] + margin)).any(-1)


def _sweep_once(pos: torch.Tensor, delta: torch.Tensor, boxes: torch.Tensor):
    """One swept move; returns the end point, the stop time ``t`` and the normal axis of what stopped it."""
    p = pos.unsqueeze(-2)  # [B, 1, 2]
    eps = 1e-12
    # A still axis gets a tiny velocity: its slab is then crossed at +-1e12, i.e. always or never.
    d = torch.where(delta.abs() < eps, torch.full_like(delta, eps), delta).unsqueeze(-2)
    inv = d.reciprocal()
    t1, t2 = (boxes[:, :2] - p) * inv, (boxes[:, 2:] - p) * inv  # [B, 1 + W, 2]
    tmin, tmax = torch.minimum(t1, t2), torch.maximum(t1, t2)
    t_exit_arena, axis_arena = tmax[..., 0, :].min(-1)  # leaving the arena (box 0), through which axis
    t_stop = t_exit_arena.clamp(0.0, 1.0)
    axis = axis_arena
    if boxes.shape[0] > 1:
        te_axes = tmin[..., 1:, :]  # [B, W, 2]
        te, axis_wall = te_axes.max(-1)  # entry time of each wall, and the axis entered last (the face normal)
        tx = tmax[..., 1:, :].min(-1).values
        hit = (te <= tx) & (te >= 0.0) & (te <= 1.0)
        t_hit, w = torch.where(hit, te, torch.full_like(te, 2.0)).min(-1)
        t_wall = (t_hit - CONTACT_MARGIN / delta.norm(dim=-1).clamp_min(eps)).clamp_min(0.0)
        by_wall = t_wall < t_stop
        t_stop = torch.where(by_wall, t_wall, t_stop)
        axis = torch.where(by_wall, axis_wall.gather(-1, w.unsqueeze(-1)).squeeze(-1), axis)
    return torch.addcmul(pos, delta, t_stop.unsqueeze(-1)), t_stop, axis


@numba.njit(cache=True, nogil=True)
def _sweep_kernel(pos, delta, boxes, margin, slide, out):  # pragma: no cover - compiled
    """CPU kernel of :func:`sweep` (same slab arithmetic, float64 inside): one fused pass per point."""
    eps = 1e-12
    n_boxes = boxes.shape[0]
    for i in range(pos.shape[0]):
        px, py = float(pos[i, 0]), float(pos[i, 1])
        dx, dy = float(delta[i, 0]), float(delta[i, 1])
        for leg in range(2 if slide else 1):
            ddx = dx if abs(dx) >= eps else eps
            ddy = dy if abs(dy) >= eps else eps
            ix, iy = 1.0 / ddx, 1.0 / ddy
            # box 0 is the arena: exit time and axis
            ax1, ax2 = (boxes[0, 0] - px) * ix, (boxes[0, 2] - px) * ix
            ay1, ay2 = (boxes[0, 1] - py) * iy, (boxes[0, 3] - py) * iy
            tx_exit, ty_exit = max(ax1, ax2), max(ay1, ay2)
            if tx_exit <= ty_exit:
                t_stop, axis = tx_exit, 0
            else:
                t_stop, axis = ty_exit, 1
            t_stop = min(max(t_stop, 0.0), 1.0)
            t_hit, hit_axis = 2.0, 0
            for w in range(1, n_boxes):
                x1, x2 = (boxes[w, 0] - px) * ix, (boxes[w, 2] - px) * ix
                y1, y2 = (boxes[w, 1] - py) * iy, (boxes[w, 3] - py) * iy
                tminx, tmaxx = min(x1, x2), max(x1, x2)
                tminy, tmaxy = min(y1, y2), max(y1, y2)
                if tminx >= tminy:
                    te, ea = tminx, 0
                else:
                    te, ea = tminy, 1
                tx = min(tmaxx, tmaxy)
                if te <= tx and te >= 0.0 and te <= 1.0 and te < t_hit:
                    t_hit, hit_axis = te, ea
            length = max((dx * dx + dy * dy) ** 0.5, eps)
            t_wall = max(t_hit - margin / length, 0.0)
            if t_wall < t_stop:
                t_stop, axis = t_wall, hit_axis
            px += dx * t_stop
            py += dy * t_stop
            if t_stop >= 1.0:
                break
            # slide: the rest of the move, without its component along the blocking face's normal
            dx, dy = dx * (1.0 - t_stop), dy * (1.0 - t_stop)
            if axis == 0:
                dx = 0.0
            else:
                dy = 0.0
        out[i, 0] = px
        out[i, 1] = py


def sweep(pos: torch.Tensor, delta: torch.Tensor, walls: torch.Tensor, size: float, slide: bool = True
          ) -> torch.Tensor:
    """Move ``pos`` by ``delta``, stopping just before the first wall or arena edge on the segment.

    Swept (continuous) collision with the slab method: for each wall the entry time ``t`` in ``[0, 1]`` of
    the segment ``pos + t * delta`` is computed and the move stops ``CONTACT_MARGIN`` before the earliest one,
    so no step size can tunnel through a wall. The arena is one more box, whose exit time bounds ``t``. With
    ``slide``, the rest of a blocked move continues along the face it hit (its normal component dropped), with
    a second swept test, like a point mass sliding along a wall. A wall that already contains ``pos`` (it was
    inserted on top of the robot) does not block, so the robot can leave it.
    """
    lim = size - CONTACT_MARGIN
    arena = torch.tensor([[-lim, -lim, lim, lim]], dtype=pos.dtype, device=pos.device)
    boxes = torch.cat([arena, walls.to(pos.dtype)]) if walls.numel() else arena  # [1 + W, 4]
    if pos.device.type == "cpu" and pos.ndim == 2 and not (pos.requires_grad or delta.requires_grad):
        # CPU: one compiled pass (float64 inside) instead of ~40 small torch ops; the torch path below is the
        # reference and serves other devices (the two can pick different faces at exact corner hits).
        out = torch.empty_like(pos)
        _sweep_kernel(pos.detach().numpy(), delta.detach().to(pos.dtype).numpy(), boxes.double().numpy(),
                      CONTACT_MARGIN, bool(slide), out.numpy())
        return out
    new, t, axis = _sweep_once(pos, delta, boxes)
    if not slide:
        return new
    rest = delta * (1.0 - t).unsqueeze(-1)
    rest = rest * (torch.arange(2, device=pos.device) != axis.unsqueeze(-1))  # keep the tangential part
    blocked = t < 1.0
    if not blocked.any():
        return new
    slid, _, _ = _sweep_once(new, rest, boxes)
    return torch.where(blocked.unsqueeze(-1), slid, new)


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

    Returns uint8 ``[*B, 3, H, W]``: a copy of the background per frame, then one scatter of the robot's
    pixels for the whole batch (a pixel is drawn when its centre lies within the square; at least one is).
    """
    _, H, W = background.shape
    batch = pos.shape[:-1]
    pos = pos.reshape(-1, 2).to(torch.float32)
    n = pos.shape[0]
    out = background.unsqueeze(0).expand(n, 3, H, W).clone()
    if n == 0:
        return out.reshape(*batch, 3, H, W)
    ext = max(half_extent, size / min(H, W))
    px, py = 2 * size / W, 2 * size / H
    # Pixel c has centre x = -size + (c + 0.5) px; drawn when |x - pos_x| <= ext.
    c0 = torch.ceil((pos[:, 0] - ext + size) / px - 0.5).clamp(0, W - 1).long()
    c1 = torch.floor((pos[:, 0] + ext + size) / px - 0.5).clamp(0, W - 1).long()
    r0 = torch.ceil((size - pos[:, 1] - ext) / py - 0.5).clamp(0, H - 1).long()
    r1 = torch.floor((size - pos[:, 1] + ext) / py - 0.5).clamp(0, H - 1).long()
    k = int(math.floor(2 * ext / min(px, py))) + 2
    off = torch.arange(k, device=pos.device)
    cols, rows = c0[:, None] + off, r0[:, None] + off  # [n, k]
    valid = (cols <= c1[:, None]).unsqueeze(1) & (rows <= r1[:, None]).unsqueeze(2)  # [n, k(rows), k(cols)]
    flat = (torch.arange(n, device=pos.device)[:, None, None] * (3 * H * W) + rows.clamp_max(H - 1)[:, :, None] * W
            + cols.clamp_max(W - 1)[:, None, :])[valid]
    view = out.view(-1)
    for ch in range(3):
        view[flat + ch * H * W] = color[ch]
    return out.reshape(*batch, 3, H, W)
