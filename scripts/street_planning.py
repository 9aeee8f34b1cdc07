"""The paper's StreetLearn figure (Fig. 2) from a trained street run: planning cost between opposite corners of
the map (Dijkstra, A* with the L1 heuristic in metres and with the true street distance, the learned priorities;
both goal tests), the expanded nodes on the map, and the learned embedding against the true map.

    python scripts/street_planning.py --run-dir outputs/train/<a street run> --out results/street_planning

The run's own evaluation already writes the same figures (``corner_*`` keys in ``summary.json``,
``street_planning.json`` and the PNGs); this script recomputes them from the checkpoint, e.g. with more pairs
(``--pairs``) or another corner share (``--corner-share``). Prints a table, writes ``street_planning.json``
(flat keys, see :mod:`uvpn_rl.experiments.street_planning`) and the PNGs into ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-dir", required=True, help="a finished `uvpn-train env=street_*` run directory")
    ap.add_argument("--out", default="results/street_planning", help="output directory")
    ap.add_argument("--pairs", type=int, default=None, help="corner pairs (default: the run's eval.num_pairs)")
    ap.add_argument("--corner-share", type=float, default=0.05, help="share of the views nearest each corner")
    args = ap.parse_args(argv)
    from uvpn_rl.envs import make_env
    from uvpn_rl.trainers.street_study import ASTAR_GEODESIC, ASTAR_L1, street_study
    from uvpn_rl.trainers import UVPNTrainer

    run_dir = Path(args.run_dir)
    cfg_file = run_dir / "config.json"
    if not cfg_file.exists():
        raise SystemExit(f"--run-dir {run_dir}: no config.json there (not a finished trainer run)")
    cfg = json.loads(cfg_file.read_text())
    if cfg.get("env", {}).get("kind") != "street":
        raise SystemExit(f"--run-dir {run_dir}: env.kind is {cfg.get('env', {}).get('kind')!r}, not 'street'")
    cfg.update(resume=False, progress=False, run_dir=str(run_dir))
    t0 = time.perf_counter()
    trainer = UVPNTrainer(cfg)
    trainer.load(run_dir)
    parts = trainer.parts
    env = make_env(dataclasses.replace(parts.cfg.env, num_envs=1))
    out = Path(args.out)
    figures = street_study(parts, env, out, num_pairs=args.pairs, corner_share=args.corner_share)
    figures["wall_time_s"] = time.perf_counter() - t0
    (out / "street_planning.json").write_text(json.dumps(figures, indent=2, sort_keys=True))
    names = [str(p) for p in parts.cfg.eval.priorities] + [ASTAR_L1, ASTAR_GEODESIC]
    print(f"{env.city}: {env.num_views} views, graph {figures['corner_graph_vertices']} vertices")
    print(f"{'priority':<14} {'exp/step':>9} {'gen/step':>9} {'ratio':>7} | paper goal test: {'exp/step':>9} "
          f"{'gen/step':>9} {'ratio':>7}")
    for n in names:
        row = [figures.get(f"corner_{k}_{n}{sfx}", float("nan")) for sfx in ("", "_generate")
               for k in ("expanded_per_step", "generated_per_step", "plan_length_ratio")]
        print(f"{n:<14} {row[0]:9.2f} {row[1]:9.2f} {row[2]:7.3f} | {'':16} {row[3]:9.2f} {row[4]:9.2f} {row[5]:7.3f}")
    print(f"embedding: Procrustes error {figures['embedding_procrustes_error_m']:.1f} m; written to {out}")
    return figures


if __name__ == "__main__":
    main()
