"""The run's figures (PNG): value vs geodesic (paper Fig. 8), embedding (Fig. 9), planning cost (Fig. 2-3), and the
graph over the maze with a plan drawn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

__all__ = ["write_all", "plot_value", "plot_embedding", "plot_planning_cost", "plot_graph"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_all(parts, run_dir: Path, maze_env, value: dict, cost: dict, start_obs, goal_obs) -> list[Path]:
    """Every figure of an evaluation of ``parts`` into ``run_dir``."""
    d = Path(run_dir)
    out = [plot_value(value["_v"] * value["value_scale"], value["_truth"], d / "value_vs_geodesic.png",
                      xlabel="geodesic distance" if maze_env is not None else "hops on the graph",
                      r=value["value_pearson_r"])]
    out.append(plot_planning_cost(cost, d / "planning_cost.png"))
    if maze_env is not None:
        out.append(plot_embedding(parts.nets.value, parts.spec.pixels, maze_env, d / "embedding.png"))
        out.append(plot_graph(parts.graph, parts.planner(), maze_env, start_obs[:1], goal_obs[:1],
                              d / "graph_plan.png"))
    return out


def plot_value(v: np.ndarray, truth: np.ndarray, path: Path, xlabel: str = "geodesic distance",
               r: float | None = None) -> Path:
    """Predicted distance against the truth (paper Fig. 8); ``r`` (Pearson) goes into the title."""
    from .._stats import pearson

    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.scatter(truth, v, s=3, alpha=0.4)
    m = float(np.nanmax(truth)) if len(truth) else 1.0
    ax.plot([0, m], [0, m], "k--", lw=1)
    r = pearson(v, truth) if r is None else r
    ax.set(xlabel=xlabel, ylabel="predicted distance (scaled V)", title=f"value vs truth (r = {r:.3f})")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


@torch.no_grad()
def plot_embedding(value, pixels: bool, env, path: Path, n: int = 40) -> Path:
    """The value embedding phi of a grid of free positions, coloured by position (x -> red, y -> green)."""
    plt = _plt()
    s = env.size
    xs = torch.linspace(-s * 0.98, s * 0.98, n)
    grid = torch.stack(torch.meshgrid(xs, xs, indexing="xy"), -1).reshape(-1, 2)
    grid = grid[env.in_free_space(grid)]
    obs = env.render_points(grid) if pixels else grid
    phi = value.embed(obs).numpy()
    col = np.stack([(grid[:, 0] + s) / (2 * s), (grid[:, 1] + s) / (2 * s), 0.5 * np.ones(len(grid))], -1)
    fig = plt.figure(figsize=(9, 4.5))
    ax0 = fig.add_subplot(1, 2, 1)
    ax0.scatter(grid[:, 0], grid[:, 1], c=col, s=8)
    ax0.set(title="positions (colour code)", aspect="equal")
    if phi.shape[1] >= 3:
        ax1 = fig.add_subplot(1, 2, 2, projection="3d")
        ax1.scatter(phi[:, 0], phi[:, 1], phi[:, 2], c=col, s=6)
    else:
        ax1 = fig.add_subplot(1, 2, 2)
        ax1.scatter(phi[:, 0], phi[:, 1] if phi.shape[1] > 1 else np.zeros(len(phi)), c=col, s=8)
    ax1.set_title(f"value embedding phi ({phi.shape[1]}-D)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_planning_cost(cost: dict, path: Path) -> Path:
    plt = _plt()
    prios = [k[len("expanded_per_step_"):] for k in cost if k.startswith("expanded_per_step_")]
    exp = [cost[f"expanded_per_step_{p}"] for p in prios]
    gen = [cost[f"generated_per_step_{p}"] for p in prios]
    fig, ax = plt.subplots(figsize=(6, 4))
    x = np.arange(len(prios))
    ax.bar(x - 0.2, exp, 0.4, label="expanded")
    ax.bar(x + 0.2, gen, 0.4, label="generated")
    for i, v in enumerate(exp):
        ax.text(i - 0.2, v, f"{v:.1f}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, prios)
    finite = [v for v in exp + gen if np.isfinite(v)]
    if finite and all(v > 0 for v in finite):
        ax.set_yscale("log")
    ax.set(ylabel="nodes per planning step", title="planning cost per priority")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


@torch.no_grad()
def plot_graph(g, planner, env, start_obs, goal_obs, path: Path) -> Path:
    """Graph vertices and edges (by their ground-truth positions) over the maze, with one plan of ``planner``."""
    plt = _plt()
    pos = g.vertex_data("position").numpy()
    live = g.live_indices().numpy()
    src, dst, _, _ = g.edge_list()
    s = env.size
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.imshow(env.background.permute(1, 2, 0).numpy(), extent=(-s, s, -s, s), origin="upper")
    seg = np.stack([pos[src.numpy()], pos[dst.numpy()]], 1)
    from matplotlib.collections import LineCollection

    ax.add_collection(LineCollection(seg, colors="tab:gray", linewidths=0.3, alpha=0.4))
    ax.scatter(pos[live, 0], pos[live, 1], s=2, c="tab:blue")
    sv, gv = planner.localize(start_obs), planner.localize(goal_obs)
    res = planner.plan_indices(sv, gv, goal_obs)
    if bool(res["reachable"][0]):
        p = res["path"][0, : int(res["path_hops"][0]) + 1].numpy()
        ax.plot(pos[p, 0], pos[p, 1], "-o", c="tab:red", ms=3, lw=2, label=f"{planner.priority} plan")
        ax.legend(loc="upper right")
    ax.set(xlim=(-s, s), ylim=(-s, s), aspect="equal", title=f"episodic memory graph ({len(live)} vertices)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
