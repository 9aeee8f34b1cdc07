"""The value-learning comparison (paper 6.7, Fig. 8/9): UVPN (2-D and 3-D latents) against VAE, SPTM's local metric,
an NCE embedding and plan2vec, all trained on the same small data set, on state and pixel observations, scored on
held-out pairs against the maze's exact geodesic.

    python scripts/value_comparison.py --out results/value_comparison            # the full run (400 pairs)
    python scripts/value_comparison.py --quick --out /tmp/value                    # fewer gradient steps
    python scripts/value_comparison.py --data random_walk --out results/value_rw   # random-walk (online) data
    python scripts/value_comparison.py --encoder resnet18 --obs pixels --out ...   # the paper's ResNet-18 trunk
    python scripts/value_comparison.py --layout four_rooms --out ...               # another layout

Writes ``value_comparison.json`` (flat: ``pearson_r_<method>_<obs>``, ``spearman_<method>_<obs>``,
``slope_<method>_<obs>``, ``underestimated_<method>_<obs>``, ``scale_<method>_<obs>``, ``time_<method>_<obs>_s``, the
graph's figures ``graph_*_<obs>``, ``wall_time_s``), ``fig8_<obs>.png`` and ``fig9_<obs>.png``, and prints the table.
See :mod:`uvpn_rl.experiments.value_comparison` for the protocol and the calibration behind ``slope`` and
``underestimated``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from uvpn_rl.experiments.value_comparison import (OBS_KINDS, PIXEL_ENCODERS, VALUE_METHODS, config_from_args,
                                                  run_value_comparison)

COLUMNS = ("pearson_r", "spearman", "slope", "underestimated")


def table(summary: dict, methods, obs_kinds) -> str:
    lines = [f"{'method':10}{'obs':8}" + "".join(f"{c:>16}" for c in COLUMNS + ('time s',))]
    for obs in obs_kinds:
        for m in methods:
            cells = [summary.get(f"{c}_{m}_{obs}", float("nan")) for c in COLUMNS]
            cells.append(summary.get(f"time_{m}_{obs}_s", float("nan")))
            lines.append(f"{m:10}{obs:8}" + "".join(f"{v:>16.3f}" for v in cells))
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="results/value_comparison", help="folder for the JSON and the figures")
    ap.add_argument("--quick", action="store_true", help="fewer gradient steps (within 5 minutes on 2 CPUs)")
    ap.add_argument("--layout", default=None, help="maze layout (default c_maze)")
    ap.add_argument("--data", default=None, choices=["uniform", "random_walk"],
                    help="uniform transitions (paper 6.7, default) or random-walk episodes through a collector")
    ap.add_argument("--obs", nargs="+", default=None, choices=list(OBS_KINDS), help="observation kinds")
    ap.add_argument("--methods", nargs="+", default=None, choices=list(VALUE_METHODS), help="methods to run")
    ap.add_argument("--encoder", default=None, choices=list(PIXEL_ENCODERS),
                    help="pixel encoder (default keypoints)")
    ap.add_argument("--metric-objective", default=None, choices=["regression", "contrastive"],
                    help="UVPN / plan2vec local metric: plan2vec's noise-contrastive regression (default) or InfoNCE")
    ap.add_argument("--num-pairs", type=int, default=None, help="training transitions (default 400)")
    ap.add_argument("--metric-restarts", type=int, default=None,
                    help="local metrics from fresh initialisations; the graph with the longest mean path is kept "
                         "(default 5; --quick: 1)")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default 1; 0: torch default)")
    args = ap.parse_args(argv)
    cfg = config_from_args(quick=args.quick, layout=args.layout, data=args.data,
                           obs_kinds=tuple(args.obs) if args.obs else None,
                           methods=tuple(args.methods) if args.methods else None, encoder=args.encoder,
                           metric_objective=args.metric_objective, num_pairs=args.num_pairs, seed=args.seed,
                           metric_restarts=args.metric_restarts,
                           threads=args.threads)
    out = Path(args.out)
    summary = run_value_comparison(cfg, out_dir=out)
    print()
    print(table(summary, cfg.methods, cfg.obs_kinds))
    graph = {k: v for k, v in summary.items() if k.startswith("graph_")}
    print(f"graph (UVPN / plan2vec teacher): {json.dumps(graph)}")
    print(f"wall time {summary['wall_time_s']:.0f} s; {out / 'value_comparison.json'}, "
          f"{', '.join(f'fig8_{o}.png, fig9_{o}.png' for o in cfg.obs_kinds)}")
    return summary


if __name__ == "__main__":
    main()
