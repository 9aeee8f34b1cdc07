"""The ablation the paper argues from (section 2.3): think-act-learn with and without the tight loop.

"With the loop" is the default config (plan-driven collection on a share of the episodes, failed edges
remembered across metric rebuilds, failures as negatives of the local metric); "without" is ``loop=off``. Each
is trained on each layout with the same seed; the table shows the summary figures side by side.

    python scripts/tight_loop.py --out results/tight_loop                   # c_maze and four_rooms, full runs
    python scripts/tight_loop.py --quick --out /tmp/tight_loop              # 4 iterations each
    python scripts/tight_loop.py --layouts my_layout.yaml --out /tmp/custom # any layout file

Writes ``tight_loop.json`` (flat: ``<figure>_<layout>_<loop|no_loop>``) and prints the table.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

FIGURES = ("value_pearson_r", "success_planner", "success_uvpn_policy", "success_gred_policy",
           "success_inverse_only", "wall_crossing_edges_first", "wall_crossing_edges_last", "blocked_pairs",
           "expanded_per_step_dijkstra", "expanded_per_step_uvpn_star", "wall_time_s")
LOOP_OFF = {"algo": {"planner_collect_fraction": 0.0, "failure_coef": 0.0}, "graph": {"persistent_pruning": False}}


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out.get(k, {}), v) if isinstance(v, dict) else v
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="results/tight_loop")
    ap.add_argument("--layouts", nargs="+", default=["c_maze", "four_rooms"], help="layout names or YAML files")
    ap.add_argument("--quick", action="store_true", help="4 iterations per run")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from uvpn_rl.trainers import UVPNTrainer

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res: dict = {}
    for layout in args.layouts:
        name = Path(layout).stem
        for tag, over in (("loop", {}), ("no_loop", LOOP_OFF)):
            cfg = _merge({"run_dir": str(out / f"{name}_{tag}"), "seed": args.seed, "progress": False,
                          "env": {"layout": layout}}, over)
            if args.quick:
                cfg["iterations"] = 4
            s = UVPNTrainer(cfg).train()
            for f in FIGURES:
                res[f"{f}_{name}_{tag}"] = s.get(f, float("nan"))
    res["wall_time_s"] = time.perf_counter() - t0
    (out / "tight_loop.json").write_text(json.dumps(res, indent=2, sort_keys=True))
    print(f"\n{'figure':<30}" + "".join(f"{Path(lay).stem + ' ' + t:>22}" for lay in args.layouts
                                       for t in ("loop", "no_loop")))
    for f in FIGURES:
        row = "".join(f"{res[f'{f}_{Path(lay).stem}_{t}']:>22.4f}" for lay in args.layouts for t in ("loop", "no_loop"))
        print(f"{f:<30}{row}")
    print(f"written: {out / 'tight_loop.json'}")


if __name__ == "__main__":
    main()
