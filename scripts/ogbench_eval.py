"""OGBench's point mazes under the benchmark's protocol, beside its published table.

    python scripts/ogbench_eval.py --datasets pointmaze-medium-navigate-v0 --seeds 0 1 2 --out results/ogbench
    python scripts/ogbench_eval.py --online --datasets pointmaze-medium-navigate-v0 --out results/ogbench_online \\
        -- iterations=50

Per dataset: the file (``--data-dir``, written by ``scripts/ogbench_data.py``'s recipe if absent), then one trainer
run per seed learning from it alone (``env=ogbench env.name=<dataset> data.path=<file> data.collect=false``; with
``--online`` no dataset: the same maze learned from the trainer's own collection), each evaluated by the
benchmark's protocol: its five tasks x 50 episodes (``eval.num_pairs=250``, the tasks in turn), the env's own
success and 1000-step episodes, numpy seeded. Overrides after ``--`` go to every run.

Writes ``OUT/ogbench.json``: ``success_<agent>_<dataset>`` (percent, mean over the seeds) and ``..._std`` for the
agent that plans at every step (``planner``) and each amortised policy (no search at test time:
``uvpn_policy``, ``gred_policy``, ``inverse_only``), per task ``success_<agent>_<dataset>_task<k>``, the planning
cost per step (``expanded_per_call_<dataset>``, nodes the planner expanded per call), the run's wall time
(``wall_time_s_<dataset>``, dataset generation excluded), ``env_frames_<dataset>`` and this machine's matmul
GFLOP/s; ``OUT/ogbench.md`` the table beside the published one (OGBench Table 2, 8 seeds).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing
sys.path.insert(0, str(ROOT / "scripts"))

from seeds import _run, aggregate  # noqa: E402

from uvpn_rl._timing import matmul_gflops  # noqa: E402

AGENTS = ("planner", "uvpn_policy", "gred_policy", "inverse_only")

#: OGBench Table 2 (success %, 8 seeds): GCBC, GCIVL, GCIQL, QRL, CRL, HIQL.
PUBLISHED_METHODS = ("GCBC", "GCIVL", "GCIQL", "QRL", "CRL", "HIQL")
PUBLISHED = {
    "pointmaze-medium-navigate-v0": ("9 ± 6", "63 ± 6", "53 ± 8", "82 ± 5", "29 ± 7", "79 ± 5"),
    "pointmaze-large-navigate-v0": ("29 ± 6", "45 ± 5", "34 ± 3", "86 ± 9", "39 ± 7", "58 ± 5"),
    "pointmaze-giant-navigate-v0": ("1 ± 2", "0 ± 0", "0 ± 0", "68 ± 7", "27 ± 10", "46 ± 9"),
    "pointmaze-medium-stitch-v0": ("23 ± 18", "70 ± 14", "21 ± 9", "80 ± 12", "0 ± 1", "74 ± 6"),
    "pointmaze-large-stitch-v0": ("7 ± 5", "12 ± 6", "31 ± 2", "84 ± 15", "0 ± 0", "13 ± 6"),
    "pointmaze-giant-stitch-v0": ("0 ± 0", "0 ± 0", "0 ± 0", "50 ± 8", "0 ± 0", "0 ± 0"),
}


def _fmt(mean: float, std: float) -> str:
    return "—" if mean is None or not math.isfinite(mean) else f"{mean:.1f} ± {std:.1f}"


def run_dataset(name: str, args, overrides: list[str]) -> dict:
    out = args.out / name
    runs_over = ["env=ogbench", f"env.name={name}", f"eval.num_pairs={5 * args.episodes}", "plots=false", *overrides]
    if not args.online:
        path = args.data_dir / f"{name}.npz"
        if not path.exists():
            from ogbench_data import main as write_data

            write_data(["--datasets", name, "--out", str(args.data_dir)])
        runs_over = [f"data.path={path.resolve()}", "data.collect=false", *runs_over]
    runs, failed = {}, []
    for seed in args.seeds:
        s, summary, status = _run(seed, out, runs_over, args.rerun)
        print(f"{name} seed {s}: {status}", flush=True)
        if summary is None:
            failed.append(seed)
        else:
            runs[s] = summary
    agg = aggregate(runs) if runs else {}
    res: dict = {}
    keys = [k[: -len("_mean")] for k in agg if k.endswith("_mean")]
    for k in keys:
        base = k[len("success_"):] if k.startswith("success_") else None
        if base is not None and (base in AGENTS or base.split("_task")[0] in AGENTS):
            agent, _, task = base.partition("_task")
            key = f"success_{agent}_{name}" + (f"_task{task}" if task else "")
            res[key], res[key + "_std"] = 100 * agg[k + "_mean"], 100 * agg[k + "_std"]
    for k, key in (("planner_expanded_per_call", "expanded_per_call"), ("wall_time_s", "wall_time_s"),
                   ("env_frames", "env_frames"), ("value_pearson_r", "value_pearson_r")):
        if k + "_mean" in agg:
            res[f"{key}_{name}"], res[f"{key}_{name}_std"] = agg[k + "_mean"], agg[k + "_std"]
    res[f"seeds_{name}"] = sorted(runs)
    if failed:
        res[f"failed_seeds_{name}"] = failed
    return res


def table(results: dict, datasets: list[str], online: bool) -> str:
    head = "| dataset | " + " | ".join(PUBLISHED_METHODS) + " | uvpn_rl planner | best amortised (which) |"
    lines = [head, "|" + "---|" * (len(PUBLISHED_METHODS) + 3)]
    for d in datasets:
        pub = PUBLISHED.get(d, ("",) * len(PUBLISHED_METHODS))
        plan = _fmt(results.get(f"success_planner_{d}"), results.get(f"success_planner_{d}_std"))
        amort = [(results.get(f"success_{a}_{d}", float("nan")), a) for a in AGENTS[1:]]
        amort = [x for x in amort if math.isfinite(x[0])]
        best = max(amort) if amort else None
        best_s = "—" if best is None else f"{_fmt(best[0], results[f'success_{best[1]}_{d}_std'])} ({best[1]})"
        lines.append(f"| {d} | " + " | ".join(pub) + f" | {plan} | {best_s} |")
    note = ("uvpn_rl: learned from the trainer's own collection, no dataset" if online else
            "uvpn_rl: learned from a dataset written by OGBench's recipe (scripts/ogbench_data.py)")
    return ("Success (%) on the five evaluation tasks x 50 episodes; published: OGBench Table 2 (8 seeds); "
            f"{note}; mean ± std over the seeds.\n\n" + "\n".join(lines) + "\n")


def main(argv=None) -> dict:
    argv = list(sys.argv[1:] if argv is None else argv)
    overrides = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--datasets", nargs="+", default=list(PUBLISHED))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "ogbench")
    ap.add_argument("--data-dir", type=Path, default=ROOT / "data")
    ap.add_argument("--episodes", type=int, default=50, help="episodes per task (the benchmark: 50)")
    ap.add_argument("--online", action="store_true", help="no dataset: learn from the trainer's own collection")
    ap.add_argument("--rerun", action="store_true", help="run seeds again even if their summary.json exists")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict = {"matmul_gflops_before": matmul_gflops(), "command": " ".join(["python", *sys.argv]),
                     "online": args.online}
    t0 = time.perf_counter()
    for name in args.datasets:
        results.update(run_dataset(name, args, overrides))
    results["total_wall_s"] = time.perf_counter() - t0
    results["matmul_gflops_after"] = matmul_gflops()
    (args.out / "ogbench.json").write_text(json.dumps(results, indent=2, sort_keys=True))
    (args.out / "ogbench.md").write_text(table(results, args.datasets, args.online))
    print(table(results, args.datasets, args.online))
    return results


if __name__ == "__main__":
    main()
