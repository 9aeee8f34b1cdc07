"""Run one trainer config over several seeds; write the mean and spread of every summary figure.

    python scripts/seeds.py --seeds 0 1 2 --out DIR -- env=maze_c iterations=4

Each seed is one ``uvpn-train seed=<s> <overrides>`` process (one after the other, or ``--jobs`` at once), its run
directory ``DIR/seed_<s>``. Writes ``DIR/seeds.json``: ``<key>_mean`` and ``<key>_std`` (population std over the
seeds) for every numeric key of the runs' ``summary.json``, the per-seed values under ``runs``, the command, and
``matmul_gflops`` (this machine's 2048^2 float32 GEMM rate before and after the runs, to read wall times by);
``DIR/seeds.md`` holds the same as a table. A seed whose run fails is reported and left out of the means.
It prints the figures whose spread over the seeds is large (std above 10 % of the mean's magnitude), which a
single run cannot settle. A finished seed (its ``summary.json`` exists) is not run again unless ``--rerun``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from uvpn_rl._timing import matmul_gflops  # noqa: E402


def _run(seed: int, out: Path, overrides: list[str], rerun: bool) -> tuple[int, dict | None, str]:
    run_dir = out / f"seed_{seed}"
    summary = run_dir / "summary.json"
    if summary.exists() and not rerun:
        return seed, json.loads(summary.read_text()), "kept"
    cmd = [sys.executable, "-m", "uvpn_rl.trainers.app", f"seed={seed}", f"hydra.run.dir={run_dir}", "progress=false",
           *overrides]
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env = {**os.environ, "PYTHONPATH": path, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / "stdout.log", "w") as log:
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT).returncode
    if rc != 0 or not summary.exists():
        return seed, None, f"failed (exit {rc}; see {run_dir / 'stdout.log'})"
    return seed, json.loads(summary.read_text()), "ran"


def aggregate(runs: dict[int, dict]) -> dict:
    """``<key>_mean`` / ``<key>_std`` over the runs for every key numeric in all of them (NaN entries ignored;
    a key that is NaN in every run gets NaN)."""
    keys = sorted({k for s in runs.values() for k, v in s.items() if isinstance(v, (int, float))
                   and not isinstance(v, bool)})
    out = {}
    for k in keys:
        vals = [float(s[k]) for s in runs.values() if isinstance(s.get(k), (int, float)) and math.isfinite(s[k])]
        mean = sum(vals) / len(vals) if vals else float("nan")
        std = math.sqrt(sum((v - mean) ** 2 for v in vals) / len(vals)) if vals else float("nan")
        out[f"{k}_mean"], out[f"{k}_std"] = mean, std
    return out


def main(argv=None) -> dict:
    argv = list(sys.argv[1:] if argv is None else argv)
    overrides = argv[argv.index("--") + 1:] if "--" in argv else []
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", required=True, help="output directory (one run directory per seed inside)")
    ap.add_argument("--jobs", type=int, default=1, help="seeds run at once (1: one after the other)")
    ap.add_argument("--rerun", action="store_true", help="run seeds again that have a summary.json")
    args = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if len(set(args.seeds)) != len(args.seeds):
        ap.error(f"--seeds must be distinct, got {args.seeds}")
    if args.jobs < 1:
        ap.error(f"--jobs must be >= 1, got {args.jobs}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    gflops_before, t0 = matmul_gflops(), time.perf_counter()
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda s: _run(s, out, overrides, args.rerun), args.seeds))
    runs = {s: summary for s, summary, _ in results if summary is not None}
    res = {"command": " ".join(["scripts/seeds.py", "--seeds", *map(str, args.seeds), "--", *overrides]),
           "seeds": args.seeds, "seeds_done": sorted(runs), "failed": {s: why for s, sm, why in results if sm is None},
           "matmul_gflops_before": round(gflops_before, 1), "matmul_gflops_after": round(matmul_gflops(), 1),
           "wall_time_s": time.perf_counter() - t0, **aggregate(runs), "runs": {str(s): runs[s] for s in sorted(runs)}}
    (out / "seeds.json").write_text(json.dumps(res, indent=1, sort_keys=True))
    means = sorted(k[:-5] for k in res if k.endswith("_mean"))
    lines = [f"`{res['command']}` (matmul {res['matmul_gflops_before']} / {res['matmul_gflops_after']} GFLOP/s "
             f"before / after)", "", "| key | mean | std | " + " | ".join(f"seed {s}" for s in sorted(runs)) + " |",
             "|---|---|---|" + "---|" * len(runs)]
    for k in means:
        per = " | ".join(f"{runs[s].get(k, float('nan')):.4g}" if isinstance(runs[s].get(k), (int, float))
                         else "" for s in sorted(runs))
        lines.append(f"| `{k}` | {res[k + '_mean']:.4g} | {res[k + '_std']:.3g} | {per} |")
    (out / "seeds.md").write_text("\n".join(lines) + "\n")
    for s, why in res["failed"].items():
        print(f"seed {s}: {why}")
    wide = [k for k in means if math.isfinite(res[k + "_std"]) and res[k + "_std"] > 0.1 * abs(res[k + "_mean"])
            and not k.startswith(("wall_time", "time"))]
    print(f"{len(runs)} of {len(args.seeds)} seeds; written {out / 'seeds.json'}, {out / 'seeds.md'}")
    for k in wide:
        print(f"  spread: {k} = {res[k + '_mean']:.4g} +- {res[k + '_std']:.3g}")
    return res


if __name__ == "__main__":
    main()
