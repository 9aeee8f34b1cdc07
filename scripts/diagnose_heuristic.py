"""What UVPN*'s heuristic costs on a finished state-Maze run, and why: the search between the run's evaluation pairs
with V, with the exact graph distance, with the true geodesic and with the exact distance made noisy.

    python scripts/diagnose_heuristic.py --run-dir RUN --out heuristic.json
    python scripts/diagnose_heuristic.py --run-dir RUN --weights 1 1.1 1.25 --embedding-fit 16:1 16:2

Every row searches ``D + w H`` (``uvpn_star``) from the evaluation's start vertices to its goal vertices on the run's
final graph and reports, over the pairs Dijkstra connects, nodes expanded and generated per plan step and the plan
length over Dijkstra's (``expanded_per_step_<row>``, ``generated_per_step_<row>``, ``plan_length_ratio_<row>``);
``--vertex-pairs N`` searches between N random pairs of the graph's vertices instead. Rows: ``exact`` (H = the
graph's own shortest-path length to the goal vertex: the floor that ties leave),
``value_vertex`` / ``value_observation`` (the run's V toward the goal vertex / the goal observation, at each
``--weights`` w, e.g. ``value_vertex_w1.25``), ``geodesic`` (the maze's true geodesic, least-squares scaled to the
graph's lengths: the best any V of the position alone could do if it learned the world rather than the graph),
``exact_rel<s>`` / ``exact_abs<s>`` (the exact distance times ``1 + N(0, s)`` / plus ``N(0, s)``: how much noise the
search tolerates). V's error against the exact distance per band of that distance: ``value_error_mean_<band>``,
``value_error_std_<band>``. ``--embedding-fit D:P``: a free embedding of every vertex (no network) fitted to the
graph's all-pairs lengths under the p-norm in D dimensions (``embedding_d<D>_p<P>``): what a V of the form
``||phi(o) - phi(g)||_p`` can reach on this graph at best. The run directory is not written to.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

BANDS = ((0, 2), (2, 5), (5, 10), (10, 20), (20, None))


def _band(lo, hi) -> str:
    return f"{lo}_{hi}" if hi is not None else f"{lo}_up"


class _Search:
    """UVPN* between fixed start / goal vertices, scored against Dijkstra's plans."""

    def __init__(self, graph, s, g, ref):
        self.graph, self.s, self.g = graph, s, g
        self.ok = (ref["reachable"] & (ref["path_hops"] > 0)).numpy()
        self.ref_length = ref["path_length"].numpy()
        if not self.ok.any():
            raise SystemExit("diagnose_heuristic: Dijkstra connects none of the pairs on the run's graph "
                             "(--vertex-pairs N draws pairs of its vertices instead)")

    def cost(self, h: np.ndarray, w: float = 1.0) -> dict:
        res = self.graph.plan(self.s, self.g, priority="uvpn_star", heuristic=torch.from_numpy(np.ascontiguousarray(h)),
                              heuristic_weight=w)
        ok = self.ok & res["reachable"].numpy()
        hops = res["path_hops"].numpy().clip(1)[ok]
        return {"expanded_per_step": float((res["nodes_expanded"].numpy()[ok] / hops).mean()),
                "generated_per_step": float((res["nodes_generated"].numpy()[ok] / hops).mean()),
                "plan_length_ratio": float((res["path_length"].numpy()[ok] / self.ref_length[ok]).mean())}


def _fit_embedding(lengths: torch.Tensor, dim: int, p: float, steps: int, seed: int) -> torch.Tensor:
    """Free per-vertex coordinates [n, dim] whose p-norm distances fit ``lengths`` [n, n] (L1 loss, Adam, cosine)."""
    gen = torch.Generator().manual_seed(seed)
    n = lengths.shape[0]
    z = torch.nn.Parameter(0.1 * torch.randn(n, dim, generator=gen))
    opt = torch.optim.Adam([z], lr=3e-2)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(steps):
        i, j = torch.randint(n, (4096,), generator=gen), torch.randint(n, (4096,), generator=gen)
        t = lengths[i, j]
        keep = torch.isfinite(t)
        loss = (torch.linalg.vector_norm(z[i] - z[j], ord=p, dim=-1) - t).abs()[keep].mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    return z.detach()


def diagnose(run_dir: str | Path, weights=(1.0,), noise_rel=(0.02, 0.05), noise_abs=(0.25, 0.5),
             embedding_fits=(), fit_steps: int = 3000, seed: int = 0, vertex_pairs: int = 0) -> dict:
    from uvpn_rl.envs import make_env
    from uvpn_rl.graph.search import shortest_lengths_from
    from uvpn_rl.trainers import UVPNTrainer
    from uvpn_rl.trainers.evaluation import _obs_at, maze_eval_pairs

    run_dir = Path(run_dir)
    cfg = json.loads((run_dir / "config.json").read_text())
    if cfg["env"].get("kind", "maze") != "maze" or cfg["env"].get("obs_mode", "state") != "state":
        raise SystemExit(f"diagnose_heuristic: a state-Maze run is needed, got env.kind={cfg['env'].get('kind')!r}, "
                         f"env.obs_mode={cfg['env'].get('obs_mode')!r}")
    cfg.update(resume=str(run_dir), progress=False, run_dir=str(run_dir))
    parts = UVPNTrainer(cfg).parts
    c, graph = parts.cfg, parts.graph
    env = make_env(dataclasses.replace(c.env, num_envs=1), seed=c.eval.seed)
    base = parts.planner("dijkstra")
    live = np.flatnonzero(graph.live_mask().numpy())
    if vertex_pairs:  # random pairs of live vertices, the goal observation the goal vertex's
        gen = torch.Generator().manual_seed(seed)
        pick = torch.from_numpy(live)[torch.randint(len(live), (2, vertex_pairs), generator=gen)]
        s, g = pick[0], pick[1]
        g_obs = graph.vertex_data(parts.spec.obs_key, g)
    else:  # the evaluation's pairs of positions, each localised on its nearest vertex
        starts, goals = maze_eval_pairs(env, c.eval.num_pairs, c.eval.pairs, c.eval.seed)
        s_obs, g_obs = _obs_at(parts, env, starts), _obs_at(parts, env, goals)
        s, g = base.localize(s_obs), base.localize(g_obs)
    search = _Search(graph, s, g, base.plan_indices(s, g, g_obs))
    N = graph.capacity
    dist, _, _ = shortest_lengths_from(graph, torch.from_numpy(live))  # [L, N] from each live vertex
    exact = np.full((len(g), N), 1e9)  # path length from every live vertex to each goal vertex (dead slots: far)
    col = {int(v): k for k, v in enumerate(live)}
    exact[:, live] = dist[:, g.numpy()].T
    exact[~np.isfinite(exact)] = 1e9
    out: dict = {"run_dir": str(run_dir), "pairs": int(search.ok.sum()), "vertices": int(len(live))}

    def row(name: str, h: np.ndarray, w: float = 1.0) -> None:
        for k, v in search.cost(h, w).items():
            out[f"{k}_{name}"] = v

    row("exact", exact)
    row("dijkstra", np.zeros_like(exact))
    planner = parts.planner("uvpn_star")
    values = {}
    for mode in ("vertex", "observation"):
        planner.heuristic_goal = type(planner.heuristic_goal)(mode)
        values[mode] = planner.heuristic(g, g_obs).double().numpy()
        for w in weights:
            row(f"value_{mode}_w{w:g}", values[mode], w)
    err = (values["vertex"] - exact)[:, live]
    ex = exact[:, live]
    for lo, hi in BANDS:
        m = (ex >= lo) & ((ex < hi) if hi is not None else (ex < 1e8))
        out[f"value_error_mean_{_band(lo, hi)}"] = float(err[m].mean()) if m.any() else float("nan")
        out[f"value_error_std_{_band(lo, hi)}"] = float(err[m].std()) if m.any() else float("nan")
    rng = np.random.default_rng(seed)
    for sd in noise_rel:
        row(f"exact_rel{sd:g}", exact * (1 + sd * rng.standard_normal(exact.shape)))
    for sd in noise_abs:
        row(f"exact_abs{sd:g}", np.maximum(exact + sd * rng.standard_normal(exact.shape), 0))
    # the true geodesic from each vertex's position to the goal's, scaled to the graph's units
    pos = graph.vertex_data(parts.spec.obs_key, torch.from_numpy(live)).double().numpy()
    oracle = env.geodesic_oracle()
    goal_pos = g_obs.double().numpy()
    geo = np.stack([np.asarray(oracle.distance(pos, np.repeat(goal_pos[q:q + 1], len(pos), 0)))
                    for q in range(len(goal_pos))]) / parts.spec.step_size
    keep = ex < 1e8
    scale = float((geo[keep] * ex[keep]).sum() / (geo[keep] ** 2).sum())
    h_geo = np.full_like(exact, 1e9)
    h_geo[:, live] = scale * geo
    out["geodesic_scale"] = scale
    out["geodesic_residual_std"] = float((scale * geo[keep] - ex[keep]).std())
    row("geodesic", h_geo)
    if embedding_fits:
        lengths = torch.from_numpy(dist[:, live]).float()
        for spec in embedding_fits:
            dim, p = spec
            t0 = time.time()
            z = _fit_embedding(lengths, dim, p, fit_steps, seed)
            zg = z[[col[int(v)] for v in g]]
            h = np.full_like(exact, 1e9)
            h[:, live] = torch.linalg.vector_norm(z[None] - zg[:, None], ord=p, dim=-1).double().numpy()
            name = f"embedding_d{dim}_p{p:g}"
            row(name, h)
            out[f"error_std_{name}"] = float((h[:, live] - ex)[keep].std())
            out[f"fit_s_{name}"] = round(time.time() - t0, 1)
    env.close()
    return out


def _embedding_spec(text: str) -> tuple[int, float]:
    dim, sep, p = text.partition(":")
    try:
        out = int(dim), float(p) if sep else 2.0
    except ValueError:
        raise argparse.ArgumentTypeError(f"--embedding-fit takes DIM:P (e.g. 16:1), got {text!r}") from None
    if out[0] < 1 or not out[1] > 0:
        raise argparse.ArgumentTypeError(f"--embedding-fit needs DIM >= 1 and P > 0, got {text!r}")
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run-dir", required=True, help="a finished uvpn-train run directory (state Maze)")
    ap.add_argument("--weights", nargs="*", type=float, default=[1.0, 1.1, 1.25], help="heuristic weights w of V")
    ap.add_argument("--embedding-fit", nargs="*", type=_embedding_spec, default=[], metavar="DIM:P",
                    help="free embeddings fitted to the graph's lengths (e.g. 16:1 16:2)")
    ap.add_argument("--fit-steps", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--vertex-pairs", type=int, default=0,
                    help="N > 0: N random pairs of the graph's vertices instead of the evaluation's pairs")
    ap.add_argument("--out", default=None, help="a JSON file to write")
    a = ap.parse_args(argv)
    out = diagnose(a.run_dir, a.weights, embedding_fits=a.embedding_fit, fit_steps=a.fit_steps, seed=a.seed,
                   vertex_pairs=a.vertex_pairs)
    text = json.dumps(out, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
    return out


if __name__ == "__main__":
    main()
