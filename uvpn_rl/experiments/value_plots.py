"""Figures of the value-learning comparison: the paper's Fig. 8 (predicted distance against shortest-path length,
one subplot per method) and Fig. 9 (each method's latent space, coloured by position)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

__all__ = ["plot_fig8", "plot_fig9", "position_colours"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def position_colours(points: torch.Tensor, size: float) -> np.ndarray:
    """RGB ``[N, 3]`` colour code of arena positions: x -> red, y -> green, blue fixed (paper Fig. 9b)."""
    p = np.asarray(points, np.float64)
    return np.stack([(p[:, 0] + size) / (2 * size), (p[:, 1] + size) / (2 * size), np.full(len(p), 0.5)], -1).clip(0, 1)


def plot_fig8(results: dict, geodesic: np.ndarray, path: Path, title: str = "") -> Path:
    """Scaled predicted distance against the geodesic (in steps) of the held-out pairs, one subplot per method."""
    plt = _pyplot()
    names = list(results)
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.3), squeeze=False)
    top = float(np.max(geodesic))
    for ax, name in zip(axes[0], names):
        r = results[name]
        s = r["score"]
        ax.scatter(geodesic, r["pred"], s=2, alpha=0.3, rasterized=True)
        ax.plot([0, top], [0, top], "k--", lw=0.8)
        ax.set(title=f"{name}\nr={s['pearson_r']:.3f} slope={s['slope']:.2f} under={s['underestimated']:.2f}",
               xlabel="shortest path (steps)", xlim=(0, top))
        ax.title.set_fontsize(9)
    axes[0][0].set_ylabel("predicted distance (x local scale)")
    fig.suptitle(f"Fig. 8: predicted distance vs shortest-path length ({title})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _draw_latent(fig, spec, emb: np.ndarray, col: np.ndarray, title: str):
    if emb.shape[1] == 3:
        ax = fig.add_subplot(spec, projection="3d")
        ax.scatter(emb[:, 0], emb[:, 1], emb[:, 2], c=col, s=5)
    else:
        if emb.shape[1] > 3:  # principal components of wide features
            e = emb - emb.mean(0)
            emb = e @ np.linalg.svd(e, full_matrices=False)[2][:2].T
        ax = fig.add_subplot(spec)
        ax.scatter(emb[:, 0], emb[:, 1] if emb.shape[1] > 1 else np.zeros(len(emb)), c=col, s=5)
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title, fontsize=9)
    return ax


def plot_fig9(results: dict, env, grid: torch.Tensor, path: Path, title: str = "") -> Path:
    """(a) a rendering of the maze, (b) the colour code of the grid positions, then each method's latent of the
    grid's observations (2-D drawn directly, 3-D in 3-D, wider features by their first two principal components)."""
    plt = _pyplot()
    names = list(results)
    ncol = 4
    nrow = int(np.ceil((len(names) + 2) / ncol))
    fig = plt.figure(figsize=(3.3 * ncol, 3.3 * nrow))
    gs = fig.add_gridspec(nrow, ncol)
    col = position_colours(grid, env.size)
    ax = fig.add_subplot(gs[0, 0])
    img = env.render_points(grid[len(grid) // 3: len(grid) // 3 + 1])[0].permute(1, 2, 0).numpy()
    ax.imshow(img, origin="lower" if _flipped(env) else "upper")
    ax.set_title("a) the maze (robot: blue)", fontsize=9)
    ax.axis("off")
    ax = fig.add_subplot(gs[0, 1])
    ax.scatter(grid[:, 0], grid[:, 1], c=col, s=6)
    ax.set_title("b) colour code of positions", fontsize=9)
    ax.set_aspect("equal")
    for k, name in enumerate(names):
        i = k + 2
        r = results[name]
        _draw_latent(fig, gs[i // ncol, i % ncol], r["embedding"], col, f"{name}: {r['latent']}")
    fig.suptitle(f"Fig. 9: latent spaces ({title})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _flipped(env) -> bool:
    """Whether image row 0 is the arena's bottom (y = -size): compare a render at the bottom with one at the top."""
    s = env.size * 0.9
    lo, hi = env.render_points(torch.tensor([[0.0, -s], [0.0, s]]))
    blue = lambda im: (im[2].float() - im[0].float()).mean(1).argmax().item()  # noqa: E731  (row of the robot)
    return blue(lo) < blue(hi)
