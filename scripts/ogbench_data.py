"""Write OGBench point-maze datasets by the benchmark's published recipe, in its npz layout.

    python scripts/ogbench_data.py --datasets pointmaze-medium-navigate-v0 pointmaze-large-stitch-v0 --out data

Each dataset goes to ``OUT/<name>.npz`` with its ``-val`` twin (see :mod:`uvpn_rl.data.pointmaze`); a file that
exists is kept unless ``--force``. ``OUT/<name>.json`` records how it was made and its statistics (transitions,
episodes, mean move length, share of free cells visited, generation time and this machine's matmul GFLOP/s).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from uvpn_rl._timing import matmul_gflops  # noqa: E402
from uvpn_rl.data import recipe_for, write_pointmaze  # noqa: E402

DATASETS = [f"pointmaze-{m}-{k}-v0" for k in ("navigate", "stitch") for m in ("medium", "large", "giant")]


def statistics(path: Path, dataset: str) -> dict:
    """What a dataset holds: transitions, episodes, the mean move, the share of free cells it visits."""
    from uvpn_rl.envs.gym_goal import GoalGymEnv

    with np.load(path) as f:
        obs, term = f["observations"], f["terminals"]
    env = GoalGymEnv(dataset)
    u = env._env.unwrapped
    free = {tuple(c) for c in env.free_cells().tolist()}
    seen = {u.xy_to_ij(xy) for xy in obs[:: max(1, len(obs) // 200_000)].astype(np.float64)}
    env.close()
    same = term[:-1] == 0
    moves = np.linalg.norm(np.diff(obs, axis=0), axis=-1)[same]
    return {"transitions": int(same.sum()), "episodes": int(term.sum()), "mean_move": float(moves.mean()),
            "cells_visited_share": len(seen & free) / len(free)}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--datasets", nargs="+", default=DATASETS)
    ap.add_argument("--out", type=Path, default=ROOT / "data")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=None, help="override the recipe's episode count (tests)")
    ap.add_argument("--length", type=int, default=None, help="override the recipe's episode length (tests)")
    ap.add_argument("--force", action="store_true", help="write a dataset again even if its file exists")
    args = ap.parse_args(argv)
    out: dict = {}
    for name in args.datasets:
        recipe_for(name)  # a bad name fails before any work
        path = args.out / f"{name}.npz"
        if path.exists() and not args.force:
            print(f"{path}: kept")
            continue
        gf0 = matmul_gflops()
        t0 = time.perf_counter()
        write_pointmaze(name, args.out, seed=args.seed, num_episodes=args.episodes, episode_length=args.length,
                        progress=True)
        wall = time.perf_counter() - t0
        info = {"dataset": name, "seed": args.seed, "episodes_override": args.episodes,
                "length_override": args.length, "generate_s": wall, "matmul_gflops": gf0,
                **statistics(path, name)}
        (args.out / f"{name}.json").write_text(json.dumps(info, indent=2))
        print(json.dumps(info))
        out[name] = info
    return out


if __name__ == "__main__":
    main()
