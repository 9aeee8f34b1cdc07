"""The adaptation experiment (paper section 4, Fig. 4/6): train on c_maze, insert the four_rooms separation
mid-episode, run on with re-planning and one of three repair mechanisms, on the same seeded pairs.

    python scripts/adaptation.py --out results/adaptation              # trains the default config first
    python scripts/adaptation.py --run-dir outputs/run --out results/adaptation
    python scripts/adaptation.py --quick --out /tmp/adapt               # smaller training and protocol

Mechanisms (``mode``): ``prune_evict`` (prune failed edges and evict vertices failed from several places),
``prune`` (edges only: the paper's mechanism), ``none`` (neither). Protocols: ``single`` (the headline, the paper's
single-agent protocol: each episode alone on its own copy of the memory) and ``shared`` (all episodes side by side on
one shared copy, so what one prunes helps the others). A control on the same pairs without the switch (layout
never changes, prune_evict, both protocols) shows what the agent prunes when nothing changed: ``false_prunes``
counts the prunes whose edge (the straight segment between its vertices' true positions) crosses no wall.

Writes ``adaptation.json`` (flat summary: ``success_<mode>_<single|shared>``, ``edges_pruned_<mode>_<protocol>``,
``false_prunes_<mode>_<protocol>``, ..., ``control_success``, ``control_edges_pruned``, ``control_false_prunes``
(single-agent control; ``control_*_shared`` beside it), ``wall_time_s``), ``adaptation_log.json`` (raw per-step
logs of every run, keyed ``<mode>_<protocol>`` and ``control_<protocol>``) and ``adaptation.png`` (Fig. 4 panels of
the single-agent prune run; success vs step of every mode and protocol).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

QUICK_TRAIN = {"iterations": 4, "collector": {"kind": "single", "frames_per_batch": 1600},
               "eval": {"num_pairs": 20, "value_pairs": 300}, "plots": False}

PROTOCOLS = {"single": False, "shared": True}  # name -> shared_memory
HEADLINE = ("prune", "single")  # the paper's mechanism and protocol: the run drawn in Fig. 4
#: summary key in the JSON -> result key of run_adaptation
FIELDS = {"success": "success", "success_after_switch": "success_after_switch", "steps": "steps_mean",
          "steps_after_switch_mean": "steps_after_switch_mean", "edges_pruned": "edges_pruned_total",
          "false_prunes": "false_prunes", "false_prune_rate": "false_prune_rate",
          "edges_pruned_after_arrival": "edges_pruned_after_arrival", "vertices_evicted": "vertices_evicted",
          "plans_cross_new_walls": "plans_cross_new_walls", "nodes_expanded_per_step": "nodes_expanded_per_step",
          "wall_s": "wall_s"}
#: the printed table: column header -> result key
COLUMNS = {"success": "success", "after switch": "success_after_switch", "steps after": "steps_after_switch_mean",
           "pruned": "edges_pruned_total", "false prunes": "false_prunes", "evicted": "vertices_evicted",
           "wall s": "wall_s"}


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


def _table(runs: dict, names: list[tuple[str, str]]) -> str:
    w = 14
    lines = [f"{'mode':14}{'protocol':10}" + "".join(f"{c:>{w}}" for c in COLUMNS)]
    for label, proto in names:
        r = runs[label]
        cells = []
        for key in COLUMNS.values():
            v = r[key]
            cells.append(f"{v:>{w}.3f}" if isinstance(v, float) else f"{v!s:>{w}}")
        lines.append(f"{r['mode'] if not label.startswith('control') else 'control':14}{proto:10}" + "".join(cells))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", help="a finished trainer run (config.json + checkpoints/); default: train one")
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
    ap.add_argument("--evict-after", type=int, default=None,
                    help="prune_evict: evict a vertex failed from this many vertices (default planner.evict_after)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the start/goal pairs")
    args = ap.parse_args()

    from uvpn_rl.experiments.adaptation import MODES, adaptation_pairs, plot_adaptation, run_adaptation

    t_all = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trainer, train_summary = _trainer(args, out)
    n = args.episodes or (8 if args.quick else 20)
    planner = {**vars(trainer.cfg.planner), "fail_steps": args.fail_steps, "prune_radius": args.prune_radius}
    if args.reach_radius is not None:
        planner["reach_radius"] = args.reach_radius
    if args.evict_after is not None:
        planner["evict_after"] = args.evict_after
    common = dict(num_episodes=n, switch_step=args.switch_step, max_steps=args.max_steps, seed=args.seed,
                  planner=planner)
    starts, goals, _ = adaptation_pairs(n, args.seed,
                                        keep_away=(args.switch_step + 1) * trainer.cfg.env.step_size + 0.01)
    t_protocol = time.perf_counter()
    jobs = [(f"{mode}_{proto}", proto, dict(mode=mode, shared_memory=shared))
            for mode in MODES for proto, shared in PROTOCOLS.items()]
    jobs += [(f"control_{proto}", proto, dict(mode="prune_evict", shared_memory=shared, after="c_maze"))
             for proto, shared in PROTOCOLS.items()]
    runs = {}
    for name, _, kw in jobs:
        t0 = time.perf_counter()
        runs[name] = run_adaptation(trainer.parts, starts=starts, goals=goals, **common, **kw)
        runs[name]["wall_s"] = time.perf_counter() - t0

    summary = {}
    for name, r in runs.items():
        if name.startswith("control_"):
            suffix = "" if name == "control_single" else "_shared"
            for key in ("success", "edges_pruned", "false_prunes", "false_prune_rate", "edges_pruned_after_arrival",
                        "vertices_evicted", "wall_s"):
                summary[f"control_{key}{suffix}"] = r[FIELDS[key]]
        else:
            for key, rk in FIELDS.items():
                summary[f"{key}_{name}"] = r[rk]
    h = runs["_".join(HEADLINE)]
    summary.update(headline="_".join(HEADLINE), num_episodes=n, switch_step=args.switch_step,
                   max_steps=args.max_steps, fail_steps=args.fail_steps, prune_radius=args.prune_radius,
                   evict_after=runs["prune_evict_single"]["evict_after"], reach_radius=h["reach_radius"],
                   priority=str(trainer.cfg.planner.priority), seed=args.seed,
                   geodesic_before_mean=h["geodesic_before_mean"], geodesic_after_mean=h["geodesic_after_mean"],
                   graph_size=trainer.parts.graph.num_vertices, run_dir=str(args.run_dir or out / "train"),
                   protocol_wall_s=time.perf_counter() - t_protocol)
    if train_summary is not None:
        summary.update({k if k.startswith("train_") else f"train_{k}": train_summary[k]
                        for k in ("success_planner", "value_pearson_r", "train_wall_s") if k in train_summary})
    scalar = lambda r: {k: v for k, v in r.items() if isinstance(v, (int, float, bool, str)) or v is None}  # noqa
    logs = {name: {**scalar(r), "log": r["log"], "plans": r["plans"], "trajectory": r["trajectory"],
                   "pruned_edges": r["pruned_edges"], "starts": r["starts"], "goals": r["goals"],
                   "walls_before": r["walls_before"], "walls_after": r["walls_after"],
                   "success_steps": r["success_steps"], "edges_pruned_per_episode": r["edges_pruned_per_episode"]}
            for name, r in runs.items()}
    (out / "adaptation_log.json").write_text(json.dumps(logs, default=lambda v: None))
    curves = {f"{r['mode']} ({proto})": r for name, proto, _ in jobs if not name.startswith("control")
              for r in [runs[name]]}
    curves["control, no switch (prune_evict, single)"] = runs["control_single"]
    plot_adaptation(h, curves, out / "adaptation.png")
    summary["wall_time_s"] = time.perf_counter() - t_all
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in summary.items()}
    (out / "adaptation.json").write_text(json.dumps(clean, indent=2))

    print(f"\nadaptation: {n} episodes, c_maze -> four_rooms at step {args.switch_step}, {args.max_steps} steps, "
          f"priority {trainer.cfg.planner.priority}, fail_steps {args.fail_steps}, "
          f"evict_after {summary['evict_after']} (prune_evict), memory of {summary['graph_size']} vertices")
    print("single: the paper's single-agent protocol (an episode per copy of the memory; headline); "
          "shared: all episodes on one shared copy")
    print(_table(runs, [(name, proto) for name, proto, _ in jobs]))
    print(f"control = no switch (layout stays c_maze), prune_evict; false prunes = pruned edges crossing no wall; "
          f"shared-memory prunes after arrival: control {runs['control_shared']['edges_pruned_after_arrival']}")
    print(f"\nwrote {out / 'adaptation.json'}, {out / 'adaptation_log.json'}, {out / 'adaptation.png'} "
          f"({summary['wall_time_s']:.0f} s)")


if __name__ == "__main__":
    main()
