"""Fit one network of a finished state-Maze run again, on the run's final replay, graph and V, and score it: a
policy head's options compared without collecting again.

    python scripts/refit_head.py --run-dir RUN --head uvpn --steps 1500 --keep --decay cosine --set stay_cost=5
    python scripts/refit_head.py --run-dir RUN --head gred --steps 2000 --set relabel=all goal_stride=4
    python scripts/refit_head.py --run-dir RUN --head value --steps 4000 --keep --weights 1 1.25 1.5

``--head`` names a loss entry of the run's method (``uvpn``: the advantage head, ``gred``: the GRED policy,
``value``: V). Its network starts again from a fresh initialisation (``--keep``: from the run's weights, a closing
fit) and takes ``--steps`` optimiser steps of that loss, the learning rate constant or falling along a half cosine
(``--decay``). ``--set KEY=JSON`` sets attributes of the loss module (``stay_cost``, ``goals_per_transition``,
``relabel``, ``goal_stride``, ...) and ``--cfg KEY=JSON`` keys of the run's ``algo`` config that the loss entry reads
as it goes (``gred_paths``), both after the run is loaded. Policy heads are scored by their greedy success on the
run's evaluation pairs (``success``); V by UVPN*'s nodes expanded per step and plan length ratio against Dijkstra at
each heuristic weight of ``--weights`` (``expanded_per_step_w<w>``, ``plan_length_ratio_w<w>``) and its accuracy
against the exact geodesic (``value_pearson_r``, ``value_rel_error``). Seeded (``--seed``); the run directory is
not written to. Prints one JSON object, and appends it to ``--out`` when given.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing


def _assignments(items: list[str], flag: str) -> dict:
    out = {}
    for kv in items:
        key, sep, value = kv.partition("=")
        if not sep or not key:
            raise SystemExit(f"refit_head: {flag} takes KEY=JSON, got {kv!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value  # a bare word: relabel=all
    return out


def refit(run_dir: str | Path, head: str, steps: int, *, keep: bool = False, decay: str = "constant",
          loss_attrs: dict | None = None, algo_keys: dict | None = None, weights=(1.0,), seed: int = 0) -> dict:
    from uvpn_rl.envs import make_env
    from uvpn_rl.planners import make_baseline_policy
    from uvpn_rl.trainers import UVPNTrainer
    from uvpn_rl.trainers.evaluation import (_obs_at, _value_accuracy, maze_eval_pairs, planning_cost,
                                             run_episodes)

    run_dir = Path(run_dir)
    cfg = json.loads((run_dir / "config.json").read_text())
    if cfg["env"].get("kind", "maze") != "maze" or cfg["env"].get("obs_mode", "state") != "state":
        raise SystemExit(f"refit_head: a state-Maze run is needed, got env.kind={cfg['env'].get('kind')!r}, "
                         f"env.obs_mode={cfg['env'].get('obs_mode')!r}")
    cfg.update(resume=str(run_dir), progress=False, run_dir=str(run_dir))
    trainer = UVPNTrainer(cfg)
    parts = trainer.parts
    entry = parts.losses.get(head)
    if entry is None:
        raise SystemExit(f"refit_head: the run's method has no loss {head!r}; it has {sorted(parts.losses)}")
    for k, v in (loss_attrs or {}).items():
        if not hasattr(entry.loss, k):
            raise SystemExit(f"refit_head: {type(entry.loss).__name__} has no attribute {k!r}")
        setattr(entry.loss, k, v)
    for k, v in (algo_keys or {}).items():
        if not hasattr(parts.cfg.algo, k):
            raise SystemExit(f"refit_head: algo has no key {k!r}")
        setattr(parts.cfg.algo, k, v)
    torch.manual_seed(seed)
    if not keep:
        net = {"uvpn": parts.nets.advantage, "gred": parts.nets.goal_policy, "value": parts.nets.value,
               "inverse": parts.nets.inverse}.get(head)
        if net is None:
            raise SystemExit(f"refit_head: --head {head!r} without --keep: only uvpn, gred, value, inverse start again")
        for m in net.modules():
            if hasattr(m, "reset_parameters"):
                m.reset_parameters()
        entry.optimizer.state.clear()
    t0 = time.time()
    metrics = trainer.fit(head, extra_steps=steps - entry.steps, decay=decay)
    out = {"run_dir": str(run_dir), "head": head, "steps": steps, "keep": keep, "decay": decay,
           "set": {**(loss_attrs or {}), **(algo_keys or {})}, "fit_s": round(time.time() - t0, 1),
           **{k: float(v) for k, v in metrics.items()}}
    c = parts.cfg
    n = c.eval.num_pairs
    if head == "value":
        env = make_env(dataclasses.replace(c.env, num_envs=1), seed=c.eval.seed)
        starts, goals = maze_eval_pairs(env, n, c.eval.pairs, c.eval.seed)
        s_obs, g_obs = _obs_at(parts, env, starts), _obs_at(parts, env, goals)
        acc = _value_accuracy(parts, env)
        out.update(value_pearson_r=float(acc["value_pearson_r"]), value_rel_error=float(acc["value_rel_error"]))
        base = parts.planner("dijkstra")
        s, g = base.localize(s_obs), base.localize(g_obs)
        ref = base.plan_indices(s, g, g_obs)
        for w in weights:
            planner = parts.planner("uvpn_star")
            planner.heuristic_weight = float(w)
            res = planner.plan_indices(s, g, g_obs)
            ok = res["reachable"] & ref["reachable"] & (ref["path_hops"] > 0)
            hops = res["path_hops"].clamp_min(1).double()
            out[f"expanded_per_step_w{w:g}"] = float((res["nodes_expanded"][ok] / hops[ok]).mean())
            out[f"plan_length_ratio_w{w:g}"] = float((res["path_length"][ok] / ref["path_length"][ok]).mean())
        out.update(planning_cost(parts, s_obs, g_obs, ["uvpn"]))
        return out
    env = make_env(dataclasses.replace(c.env, num_envs=n, max_steps=max(c.env.max_steps, c.eval.max_steps)),
                   seed=c.eval.seed)
    starts, goals = maze_eval_pairs(env, n, c.eval.pairs, c.eval.seed)
    policy = make_baseline_policy(head, advantage=parts.nets.advantage, goal_policy=parts.nets.goal_policy,
                                  inverse=parts.nets.inverse, num_actions=parts.spec.num_actions,
                                  observation_key=parts.spec.obs_key, goal_key=parts.spec.goal_key)
    from tensordict import TensorDict

    res = run_episodes(env, policy, TensorDict(position=starts, goal_position=goals, batch_size=[n]), c.eval.max_steps)
    out["success"] = float(res["success"])
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-dir", required=True, help="a finished uvpn-train run directory (state Maze)")
    ap.add_argument("--head", default="uvpn", help="the loss entry to fit: uvpn | gred | value | inverse")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--keep", action="store_true", help="start from the run's weights (a closing fit)")
    ap.add_argument("--decay", default="constant", choices=["constant", "cosine"])
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=JSON", help="attributes of the loss module")
    ap.add_argument("--cfg", nargs="*", default=[], metavar="KEY=JSON", help="keys of the run's algo config")
    ap.add_argument("--weights", nargs="*", type=float, default=[1.0], help="UVPN* heuristic weights (--head value)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="a JSON-lines file to append the result to")
    args = ap.parse_args(argv)
    if args.steps < 1:
        raise SystemExit(f"refit_head: --steps must be >= 1, got {args.steps}")
    res = refit(args.run_dir, args.head, args.steps, keep=args.keep, decay=args.decay,
                loss_attrs=_assignments(args.set, "--set"), algo_keys=_assignments(args.cfg, "--cfg"),
                weights=args.weights, seed=args.seed)
    line = json.dumps(res, sort_keys=True)
    print(line)
    if args.out:
        with open(args.out, "a") as f:
            f.write(line + "\n")
    return res


if __name__ == "__main__":
    main()
