"""The adaptation experiment (paper section 4, Fig. 4/6): train on c_maze, insert the four_rooms separation
mid-episode, run on with pruning + re-planning; pruning on vs off.

    python scripts/adaptation.py --out results/adaptation              # trains the default config first
    python scripts/adaptation.py --run-dir outputs/run --out results/adaptation
    python scripts/adaptation.py --quick --out /tmp/adapt               # smaller training and protocol

Writes ``adaptation.json`` (flat summary), ``adaptation_log.json`` (raw per-step logs of every run) and
``adaptation.png`` (plans before/after, pruned edges, success vs step). A control run on the same pairs without the
switch (pruning on) shows what the agent reaches when nothing changes.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

QUICK_TRAIN = {"iterations": 4, "collector": {"kind": "single", "frames_per_batch": 1600, "total_frames": -1},
               "eval": {"num_pairs": 20, "value_pairs": 300}, "plots": False}


def _trainer(args, out: Path):
    from uvpn_rl.trainers import UVPNTrainer

    if args.run_dir:
        run_dir = Path(args.run_dir)
        cfg_file = run_dir / "config.json"
        if not cfg_file.exists():
            raise SystemExit(f"--run-dir {run_dir}: no config.json there (not a finished trainer run)")
        cfg = json.loads(cfg_file.read_text())
        cfg.update(resume=False, progress=False, run_dir=str(run_dir))
        trainer = UVPNTrainer(cfg)
        trainer.load(run_dir)  # raises with the path if the checkpoint is missing or corrupt
        return trainer, None
    cfg = {"run_dir": str(out / "train")}
    if args.quick:
        cfg.update(QUICK_TRAIN)
    trainer = UVPNTrainer(cfg)
    t0 = time.perf_counter()
    summary = trainer.train()
    summary["train_wall_s"] = time.perf_counter() - t0
    return trainer, summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", help="a finished trainer run (config.json + checkpoint.pt); default: train one")
    ap.add_argument("--out", default="results/adaptation", help="output folder (default results/adaptation)")
    ap.add_argument("--quick", action="store_true", help="smaller training and fewer episodes")
    ap.add_argument("--episodes", type=int, default=None, help="episodes per run (default 20, quick 8)")
    ap.add_argument("--switch-step", type=int, default=5, help="step at which four_rooms replaces c_maze")
    ap.add_argument("--max-steps", type=int, default=150, help="steps per episode")
    ap.add_argument("--fail-steps", type=int, default=2,
                    help="a waypoint not reached in this many steps is a failed edge (default 2; the trainer's "
                         "planner.fail_steps is 4, which spends 4 steps against the new wall per pruned edge)")
    ap.add_argument("--prune-radius", type=float, default=0.0,
                    help="a failed edge u->w also prunes u's other out-edges ending this close to w (default 0)")
    ap.add_argument("--reach-radius", type=float, default=None, help="override planner.reach_radius")
    ap.add_argument("--seed", type=int, default=0, help="seed of the start/goal pairs")
    args = ap.parse_args()

    from uvpn_rl.experiments.adaptation import adaptation_pairs, plot_adaptation, run_adaptation

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trainer, train_summary = _trainer(args, out)
    n = args.episodes or (8 if args.quick else 20)
    planner = {**vars(trainer.cfg.planner), "fail_steps": args.fail_steps, "prune_radius": args.prune_radius}
    if args.reach_radius is not None:
        planner["reach_radius"] = args.reach_radius
    common = dict(num_episodes=n, switch_step=args.switch_step, max_steps=args.max_steps, seed=args.seed,
                  planner=planner)
    starts, goals, _ = adaptation_pairs(n, args.seed, keep_away=(args.switch_step + 1) * trainer.step_size + 0.01)
    runs = {}
    for name, kw in (("with_pruning", dict(prune=True)), ("without_pruning", dict(prune=False)),
                     ("control_no_switch", dict(prune=True, after="c_maze"))):
        t0 = time.perf_counter()
        runs[name] = run_adaptation(trainer.parts, starts=starts, goals=goals, **common, **kw)
        runs[name]["wall_s"] = time.perf_counter() - t0

    scalar = lambda r: {k: v for k, v in r.items() if isinstance(v, (int, float, bool, str)) or v is None}  # noqa
    summary = {}
    for name, r in runs.items():
        for k in ("success", "success_after_switch", "steps_mean", "steps_after_switch_mean", "edges_pruned_total",
                  "vertices_evicted", "plans_cross_new_walls", "nodes_expanded_per_step", "wall_s"):
            key = {"edges_pruned_total": "edges_pruned", "steps_mean": "steps"}.get(k, k)
            summary[f"{key}_{name}"] = r[k]
    w = runs["with_pruning"]
    summary.update(num_episodes=n, switch_step=args.switch_step, max_steps=args.max_steps, fail_steps=args.fail_steps,
                   prune_radius=args.prune_radius,
                   reach_radius=w["reach_radius"], priority=trainer.cfg.planner.priority, seed=args.seed,
                   geodesic_before_mean=w["geodesic_before_mean"], geodesic_after_mean=w["geodesic_after_mean"],
                   graph_size=trainer.parts.graph.num_vertices, run_dir=str(args.run_dir or out / "train"))
    if train_summary is not None:
        summary.update({f"train_{k}": train_summary[k] for k in ("success_planner", "value_pearson_r",
                                                                 "train_wall_s") if k in train_summary})
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in summary.items()}
    (out / "adaptation.json").write_text(json.dumps(clean, indent=2))
    logs = {name: {**scalar(r), "log": r["log"], "plans": r["plans"], "trajectory": r["trajectory"],
                   "pruned_edges": r["pruned_edges"], "starts": r["starts"], "goals": r["goals"],
                   "walls_before": r["walls_before"], "walls_after": r["walls_after"],
                   "success_steps": r["success_steps"]} for name, r in runs.items()}
    (out / "adaptation_log.json").write_text(json.dumps(logs, default=lambda v: None))
    plot_adaptation(runs["with_pruning"], runs["without_pruning"], out / "adaptation.png")

    rows = [("success within the episode", "success"), ("success after the switch", "success_after_switch"),
            ("steps to success (mean)", "steps_mean"), ("edges pruned", "edges_pruned_total"),
            ("vertices evicted", "vertices_evicted"),
            ("plans crossing the new walls", "plans_cross_new_walls"),
            ("nodes expanded / step", "nodes_expanded_per_step"), ("wall time (s)", "wall_s")]
    names = list(runs)
    print(f"\nadaptation: {n} episodes, c_maze -> four_rooms at step {args.switch_step}, {args.max_steps} steps, "
          f"priority {trainer.cfg.planner.priority}, fail_steps {args.fail_steps}")
    print(f"{'':32}" + "".join(f"{nm:>20}" for nm in names))
    for label, key in rows:
        cells = []
        for nm in names:
            v = runs[nm][key]
            cells.append(f"{v:>20.3f}" if isinstance(v, float) else f"{v!s:>20}")
        print(f"{label:32}" + "".join(cells))
    print(f"\nwrote {out / 'adaptation.json'}, {out / 'adaptation_log.json'}, {out / 'adaptation.png'}")


if __name__ == "__main__":
    main()
