"""The run's figures (PNG): value vs geodesic (paper Fig. 8), embedding (Fig. 9), planning cost (Fig. 2-3) and its
curve over training (Fig. 3 left), success against the step budget (Fig. 7), and the graph over the maze with a plan
drawn (and with its pruned edges)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

__all__ = ["write_all", "plot_value", "plot_embedding", "plot_planning_cost", "plot_graph", "plot_success_vs_steps",
           "plot_planning_cost_curve", "pruned_positions"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_all(parts, run_dir: Path, maze_env, value: dict, cost: dict, start_obs, goal_obs,
              episode_steps: dict | None = None, max_steps: int | None = None,
              truth_label: str | None = None) -> list[Path]:
    """Every figure of an evaluation of ``parts`` into ``run_dir``; ``success_vs_steps.png`` needs
    ``episode_steps`` (policy -> per-episode first-arrival steps, ``None`` = never arrived) and ``max_steps``.
    ``truth_label`` names the value's ground truth (default: the Maze's geodesic, or graph hops without it)."""
    d = Path(run_dir)
    if truth_label is None:
        truth_label = "geodesic distance" if maze_env is not None else "hops on the graph"
    out = [plot_value(value["_v"] * value["value_scale"], value["_truth"], d / "value_vs_geodesic.png",
                      xlabel=truth_label, r=value["value_pearson_r"])]
    out.append(plot_planning_cost(cost, d / "planning_cost.png"))
    if episode_steps and max_steps:
        out.append(plot_success_vs_steps(episode_steps, max_steps, d / "success_vs_steps.png"))
    if maze_env is not None:
        out.append(plot_embedding(parts.nets.value, parts.spec.pixels, maze_env, d / "embedding.png"))
        out.append(plot_graph(parts.graph, parts.planner(), maze_env, start_obs[:1], goal_obs[:1],
                              d / "graph_plan.png"))
        if parts.graph.has_vertex_key("position"):
            pruned, label = pruned_positions(parts.graph)
            out.append(plot_graph(parts.graph, None, maze_env, None, None, d / "graph_pruned.png", pruned=pruned,
                                  pruned_label=label))
    return out


def pruned_positions(g) -> tuple[tuple[np.ndarray, np.ndarray], str]:
    """``((src_positions [E, 2], dst_positions [E, 2]), label)`` of the graph's pruned vertex pairs:
    ``g.blocked_pairs()`` where the graph has it (pairs disabled persistently by edge failures), else the pairs
    whose every stored edge is soft-disabled (hard-pruned edges are gone and cannot be drawn then)."""
    pos = g.vertex_data("position")
    if hasattr(g, "blocked_pairs"):
        src, dst = g.blocked_pairs()
        src, dst = torch.as_tensor(src, dtype=torch.long), torch.as_tensor(dst, dtype=torch.long)
        label = "blocked pairs"
    else:
        s_all, d_all, _, _ = g.edge_list(include_disabled=True)
        s_on, d_on, _, _ = g.edge_list(include_disabled=False)
        cap = int(pos.shape[0])
        code_all = s_all.numpy() * cap + d_all.numpy()
        off = np.setdiff1d(code_all, s_on.numpy() * cap + d_on.numpy())  # unique, sorted
        src, dst = torch.from_numpy(off // cap), torch.from_numpy(off % cap)
        label = "soft-disabled edges"
    p = pos.detach().cpu().double().numpy().reshape(-1, 2)
    return (p[src.numpy()].reshape(-1, 2), p[dst.numpy()].reshape(-1, 2)), label


def plot_success_vs_steps(episode_steps: dict, max_steps: int, path: Path) -> Path:
    """Share of episodes that reached the goal within ``k`` steps, ``k = 1..max_steps``, one curve per policy
    (paper Fig. 7); ``episode_steps``: policy -> per-episode first-arrival steps (``None`` = never arrived)."""
    from .._stats import success_curve

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    ks = np.arange(1, int(max_steps) + 1)
    for name, steps in episode_steps.items():
        if not steps:
            continue
        curve = success_curve(steps, max_steps)
        ax.step(ks, curve, where="post", label=f"{name} ({curve[-1]:.2f})")
    ax.set(xlabel="step budget k (steps to the goal)", ylabel="success rate within k steps", ylim=(-0.02, 1.02),
           xlim=(0, int(max_steps)), title="success vs step budget")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_planning_cost_curve(history: list, path: Path) -> Path:
    """Nodes expanded per planning step against env frames, one line per priority (log y when every finite
    value is positive; paper Fig. 3 left), and the final values as bars on the right (per priority, its last
    finite value). ``history``: one dict per evaluation, ``{"env_frames": int, "expanded_per_step_<p>": float,
    ...}`` (other keys are ignored; a missing or NaN value leaves a gap)."""
    plt = _plt()
    pre = "expanded_per_step_"
    prios: list[str] = []
    for h in history:
        for k in h:
            if k.startswith(pre) and k[len(pre):] not in prios:
                prios.append(k[len(pre):])
    rows = sorted(history, key=lambda h: h.get("env_frames", 0))
    frames = np.array([float(h.get("env_frames", np.nan)) for h in rows])
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [2, 1]})
    finals, finite_all = [], []
    for p in prios:
        y = np.array([float(h.get(pre + p, np.nan)) for h in rows], dtype=np.float64)
        ok = np.isfinite(y)
        finite_all.extend(y[ok].tolist())
        ax0.plot(frames, y, "-o", ms=3, label=p)
        finals.append(float(y[ok][-1]) if ok.any() else float("nan"))
    if finite_all and all(v > 0 for v in finite_all):
        ax0.set_yscale("log")
        ax1.set_yscale("log")
    ax0.set(xlabel="env frames", ylabel="nodes expanded per planning step", title="planning cost over training")
    ax0.grid(alpha=0.3)
    if prios:
        ax0.legend(fontsize=8)
    x = np.arange(len(prios))
    ax1.bar(x, [v if np.isfinite(v) else 0.0 for v in finals], color=[f"C{i % 10}" for i in range(len(prios))])
    for i, v in enumerate(finals):
        if np.isfinite(v):
            ax1.text(i, v, f"{v:.1f}", ha="center", va="bottom", fontsize=8)
    ax1.set_xticks(x, prios, rotation=30, ha="right")
    ax1.set(ylabel="nodes expanded per planning step", title="final")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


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
    """The value embedding phi of a grid of free positions, coloured by position (x -> red, y -> green); an
    embedding of more than three dimensions is drawn on its three principal components."""
    plt = _plt()
    s = env.size
    xs = torch.linspace(-s * 0.98, s * 0.98, n)
    grid = torch.stack(torch.meshgrid(xs, xs, indexing="xy"), -1).reshape(-1, 2)
    grid = grid[env.in_free_space(grid)]
    obs = env.render_points(grid) if pixels else grid
    phi = value.embed(obs).double().numpy()
    dim, title = phi.shape[1], f"value embedding phi ({phi.shape[1]}-D)"
    if dim > 3:  # the three principal directions
        centred = phi - phi.mean(0)
        phi = centred @ np.linalg.svd(centred, full_matrices=False)[2][:3].T
        title = f"value embedding phi ({dim}-D, 3 principal components)"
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
    ax1.set_title(title)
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
def plot_graph(g, planner, env, start_obs, goal_obs, path: Path, pruned=None, pruned_label: str = "pruned") -> Path:
    """Graph vertices and edges (by their ground-truth positions) over the maze, with one plan of ``planner``
    (none when ``planner`` is ``None``), and, with ``pruned = (src_positions [E, 2], dst_positions [E, 2])``,
    those segments in red over the grey edges."""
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
    title = f"episodic memory graph ({len(live)} vertices)"
    if pruned is not None:
        ps = np.asarray(torch.as_tensor(pruned[0]).detach().cpu(), np.float64).reshape(-1, 2)
        pd = np.asarray(torch.as_tensor(pruned[1]).detach().cpu(), np.float64).reshape(-1, 2)
        if len(ps):
            ax.add_collection(LineCollection(np.stack([ps, pd], 1), colors="red", linewidths=0.8, alpha=0.9,
                                             label=f"{pruned_label} ({len(ps)})"))
        title += f"\n{len(ps)} {pruned_label} in red"
    if planner is not None:
        sv, gv = planner.localize(start_obs), planner.localize(goal_obs)
        res = planner.plan_indices(sv, gv, goal_obs)
        if bool(res["reachable"][0]):
            p = res["path"][0, : int(res["path_hops"][0]) + 1].numpy()
            ax.plot(pos[p, 0], pos[p, 1], "-o", c="tab:red", ms=3, lw=2, label=f"{planner.priority} plan")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right")
    ax.set(xlim=(-s, s), ylim=(-s, s), aspect="equal", title=title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
