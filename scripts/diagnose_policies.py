"""Why the policies that act without search fail where they fail: a finished state-Maze run, measured per goal
distance against the exact geodesic.

    python scripts/diagnose_policies.py --run-dir outputs/train/<run> [--out results/diagnose.json]

On ``--pairs`` seeded (state, goal) pairs in free space, binned by the goal's geodesic distance in moves
(``BINS``), for each one-step chooser the share of states where its action is one of the oracle's good actions
(the next position's geodesic to the goal within ``--tolerance`` moves of the best of the 8 moves), and how much
geodesic its action loses on average against the best (``loss_<chooser>_<bin>``, moves):

* ``uvpn``: argmax of the advantage head A(. | o, g); ``gred``: the GRED policy; ``inverse``: the inverse model
  pointed at the goal;
* ``v_greedy``: argmin over the 8 simulated next positions of V(o'_a, g), with the env as model: what a perfect
  advantage head of this V would do (A*(a | o, g) = V(o, g) - V(o, o'_a) - V(o'_a, g) with V(o, o'_a) ~ 1);
* ``a_target``: argmax of UVPN's own advantage target A* over the 8 simulated moves (the labels the head fits);
* ``v_err_<bin>``: mean |s V(o, g) - d(o, g)| / d (s: least squares), V's relative error in the bin.

Along each head's own greedy episodes from the evaluation pairs: ``episode_success_<head>`` and, over its failed
episodes, the share of good moves, of steps that did not move, the geodesic left and how often V-greedy would have
moved well at the same states (``failed_*_<head>``). Also the inverse model's one-step accuracy on fresh moves
(``inverse_one_step_accuracy``), and the rollout success
of ``v_greedy`` on the run's evaluation pairs (``success_v_greedy``: the ceiling for a head that distils this V).
Writes one flat JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

BINS = ((0, 3), (3, 8), (8, 15), (15, 1e9))


def _bin_name(lo, hi) -> str:
    return f"{int(lo)}to{int(hi)}" if hi < 1e9 else f"{int(lo)}plus"


@torch.no_grad()
def diagnose(parts, num_pairs: int = 2000, tolerance: float = 0.25, seed: int = 0, rollouts: bool = True) -> dict:
    import dataclasses

    from uvpn_rl.envs import make_env
    from uvpn_rl.envs.geometry import sweep
    from uvpn_rl.trainers.evaluation import maze_eval_pairs, run_episodes

    c, nets = parts.cfg, parts.nets
    if c.env.kind != "maze" or c.env.obs_mode != "state":
        raise SystemExit(f"diagnose_policies: a state-Maze run is needed, got env.kind={c.env.kind!r}, "
                         f"env.obs_mode={c.env.obs_mode!r}")
    env = make_env(dataclasses.replace(c.env, num_envs=num_pairs), seed=seed)
    oracle, step = env.geodesic_oracle(), float(env.step_size)
    g = torch.Generator().manual_seed(seed)
    s, goal = env.sample_free(num_pairs, generator=g, clearance=0.02), env.sample_free(num_pairs, generator=g,
                                                                                          clearance=0.02)
    d0 = oracle.distance(s.double().numpy(), goal.double().numpy()) / step
    A = env.directions.shape[0]
    nxt = torch.stack([sweep(s, env.directions[a].expand_as(s), env.walls, env.size, slide=env.slide)
                       for a in range(A)], 1)  # [N, A, 2]
    gg = goal.unsqueeze(1).expand_as(nxt)
    d_next = oracle.distance(nxt.reshape(-1, 2).double().numpy(), gg.reshape(-1, 2).double().numpy()
                             ).reshape(num_pairs, A) / step
    best = d_next.min(1, keepdims=True)
    good = d_next <= best + tolerance
    V = nets.value.distance
    v_next = V(nxt.reshape(-1, 2), gg.reshape(-1, 2)).reshape(num_pairs, A)
    v_step = V(s.unsqueeze(1).expand_as(nxt).reshape(-1, 2), nxt.reshape(-1, 2)).reshape(num_pairs, A)
    v0 = V(s, goal)
    a_target = v0.unsqueeze(1) - v_step.clamp_min(c.algo.min_step_cost) - v_next
    choices = {"uvpn": nets.advantage.scores(s, goal).argmax(-1), "gred": nets.goal_policy.scores(s, goal).argmax(-1),
               "inverse": nets.inverse.scores(s, goal).argmax(-1), "v_greedy": v_next.argmin(-1),
               "a_target": a_target.argmax(-1)}
    finite = np.isfinite(d0) & np.isfinite(d_next).all(1)
    out: dict = {"pairs": int(finite.sum()), "tolerance_moves": tolerance}
    v, d = v0.double().numpy(), d0
    scale = float((v[finite] * d[finite]).sum() / (v[finite] ** 2).sum())
    for lo, hi in BINS:
        m = finite & (d0 >= lo) & (d0 < hi)
        name = _bin_name(lo, hi)
        out[f"pairs_{name}"] = int(m.sum())
        if not m.any():
            continue
        for k, a in choices.items():
            a = a.numpy()
            out[f"good_{k}_{name}"] = float(good[np.arange(num_pairs), a][m].mean())
            out[f"loss_{k}_{name}"] = float((d_next[np.arange(num_pairs), a] - best[:, 0])[m].mean())
        out[f"v_err_{name}"] = float((np.abs(scale * v[m] - d[m]) / np.maximum(d[m], 1.0)).mean())
    # inverse model's one-step accuracy on fresh moves (excluding moves a wall blocks)
    acts = torch.randint(0, A, (num_pairs,), generator=g)
    moved = nxt[torch.arange(num_pairs), acts]
    ok = (moved - s).norm(dim=-1) > 0.5 * step
    out["inverse_one_step_accuracy"] = float((nets.inverse.scores(s, moved).argmax(-1) == acts)[ok].float().mean())
    if rollouts:  # along the evaluation episodes of each head: where do failed episodes go wrong?
        out.update(_along_episodes(parts, choosers={"uvpn": nets.advantage.scores, "gred": nets.goal_policy.scores},
                                   v_distance=V, tolerance=tolerance))
    if rollouts:  # V-greedy with the env as model on the run's evaluation pairs
        n = c.eval.num_pairs
        ev = make_env(dataclasses.replace(c.env, num_envs=n, max_steps=max(c.env.max_steps, c.eval.max_steps)),
                      seed=c.eval.seed)
        starts, goals = maze_eval_pairs(ev, n, c.eval.pairs, c.eval.seed)

        class VGreedy(torch.nn.Module):
            def forward(self, td):
                p, q = td["observation"], td["goal"]
                nx = torch.stack([sweep(p, ev.directions[a].expand_as(p), ev.walls, ev.size, slide=ev.slide)
                                  for a in range(A)], 1)
                vals = V(nx.reshape(-1, 2), q.unsqueeze(1).expand_as(nx).reshape(-1, 2)).reshape(p.shape[0], A)
                td["action"] = vals.argmin(-1)
                return td

        from tensordict import TensorDict

        res = run_episodes(ev, VGreedy(), TensorDict(position=starts, goal_position=goals, batch_size=[n]),
                           c.eval.max_steps)
        out["success_v_greedy"] = float(res["success"])
    return out


@torch.no_grad()
def _along_episodes(parts, choosers: dict, v_distance, tolerance: float) -> dict:
    """Roll each head greedily (argmax) from the run's evaluation pairs, with the env's own collision (``sweep``),
    and score every visited state against the oracle: ``episode_success_<k>``, and over the failed episodes
    ``failed_good_<k>`` (share of their steps whose move is one of the oracle's good ones), ``failed_stuck_<k>``
    (share of steps that did not move), ``failed_final_moves_<k>`` (mean geodesic left, in moves) and
    ``failed_v_greedy_good_<k>`` (how often V-greedy's move would have been good at those same states)."""
    import dataclasses

    from uvpn_rl.envs import make_env
    from uvpn_rl.envs.geometry import sweep
    from uvpn_rl.trainers.evaluation import maze_eval_pairs

    c = parts.cfg
    n = c.eval.num_pairs
    env = make_env(dataclasses.replace(c.env, num_envs=n), seed=c.eval.seed)
    starts, goals = maze_eval_pairs(env, n, c.eval.pairs, c.eval.seed)
    oracle, step, dirs = env.geodesic_oracle(), float(env.step_size), env.directions
    A = dirs.shape[0]
    out = {}

    def next_positions(p):
        return torch.stack([sweep(p, dirs[a].expand_as(p), env.walls, env.size, slide=env.slide) for a in range(A)], 1)

    for name, scores in choosers.items():
        p, done = starts.clone(), torch.zeros(n, dtype=torch.bool)
        good_steps, stuck_steps, vg_good, steps = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        for _ in range(c.eval.max_steps):
            nx = next_positions(p)
            gg = goals.unsqueeze(1).expand_as(nx)
            d_next = oracle.distance(nx.reshape(-1, 2).double().numpy(), gg.reshape(-1, 2).double().numpy()
                                     ).reshape(n, A) / step
            good = d_next <= d_next.min(1, keepdims=True) + tolerance
            a = scores(p, goals).argmax(-1)
            va = v_distance(nx.reshape(-1, 2), gg.reshape(-1, 2)).reshape(n, A).argmin(-1)
            live = ~done.numpy()
            rows = np.arange(n)
            good_steps += live * good[rows, a.numpy()]
            vg_good += live * good[rows, va.numpy()]
            new = nx[torch.arange(n), a]
            stuck_steps += live * ((new - p).norm(dim=-1) < 0.1 * step).numpy()
            steps += live
            p = torch.where(done.unsqueeze(-1), p, new)
            done |= (p - goals).norm(dim=-1) <= env.success_radius
        failed = ~done.numpy()
        left = oracle.distance(p.double().numpy(), goals.double().numpy()) / step
        out[f"episode_success_{name}"] = float(done.float().mean())
        if failed.any():
            out[f"failed_good_{name}"] = float(good_steps[failed].sum() / steps[failed].sum())
            out[f"failed_stuck_{name}"] = float(stuck_steps[failed].sum() / steps[failed].sum())
            out[f"failed_final_moves_{name}"] = float(left[failed].mean())
            out[f"failed_v_greedy_good_{name}"] = float(vg_good[failed].sum() / steps[failed].sum())
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-dir", required=True, help="a finished uvpn-train run directory (state Maze)")
    ap.add_argument("--out", default=None, help="JSON file (default: <run-dir>/diagnose_policies.json)")
    ap.add_argument("--pairs", type=int, default=2000)
    ap.add_argument("--tolerance", type=float, default=0.25, help="moves within the best next distance that count")
    args = ap.parse_args(argv)
    from uvpn_rl.trainers import UVPNTrainer

    run_dir = Path(args.run_dir)
    cfg = json.loads((run_dir / "config.json").read_text())
    cfg.update(resume=str(run_dir), progress=False, run_dir=str(run_dir))
    trainer = UVPNTrainer(cfg)
    res = diagnose(trainer.parts, args.pairs, args.tolerance)
    out = Path(args.out) if args.out else run_dir / "diagnose_policies.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1, sort_keys=True))
    for k in sorted(res):
        print(f"{k:<32} {res[k]:.4f}" if isinstance(res[k], float) else f"{k:<32} {res[k]}")
    return res


if __name__ == "__main__":
    main()
