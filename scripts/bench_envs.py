"""Environment and collector throughput on this machine.

    python scripts/bench_envs.py [--quick] [--out results/bench_envs.json]

Prints a table and writes a flat JSON object. Env rates time ``env.step_and_maybe_reset`` with random actions
(auto-resets included: episodes end on success or after 100 steps), one torch thread. Collector rates are
steady-state frames/s after the first batch (worker start-up is reported separately as ``*_startup_s``).
Targets on 2 cores: Maze state at batch 1024 >= 3M steps/s; pixels at batch 1024 >= 200k frames/s.

The worker-count sweep runs a random policy on the state Maze (64 envs per worker env) through each collector
kind with 1 and 2 workers (``single``: 1): ``frames_per_s_<kind>_w<n>`` and ``startup_s_<kind>_w<n>``. Each
``ray`` entry starts its own local Ray instance (NaN without the [distributed] extra).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from functools import partial
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

from uvpn_rl.envs import MazeEnv  # noqa: E402
from uvpn_rl.collectors import KINDS, CollectorConfig, make_collector, shutdown  # noqa: E402
from uvpn_rl.envs.factory import EnvFactory  # noqa: E402


def env_rate(batch: int, obs_mode: str, steps: int, repeats: int = 3) -> float:
    env = MazeEnv("c_maze", batch_size=[batch], obs_mode=obs_mode, max_steps=100, seed=0)
    td = env.reset()
    for _ in range(10):  # warm-up
        td.set("action", env.action_spec.rand())
        _, td = env.step_and_maybe_reset(td)
    best = 0.0
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(steps):
            td.set("action", env.action_spec.rand())
            _, td = env.step_and_maybe_reset(td)
        best = max(best, batch * steps / (time.perf_counter() - t))
    return best


def collector_rate(env_fn, kind: str, workers: int, frames_per_batch: int, batches: int) -> tuple[float, float]:
    cfg = CollectorConfig(kind=kind, num_workers=workers, frames_per_batch=frames_per_batch,
                          total_frames=frames_per_batch * (batches + 1), seed=0)
    t0 = time.perf_counter()
    collector = make_collector(cfg, env_fn)
    it = iter(collector)
    try:
        next(it)
        t1 = time.perf_counter()
        frames = sum(b.numel() for b in it)
        t2 = time.perf_counter()
    finally:
        shutdown(collector)
    return frames / (t2 - t1), t1 - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer steps (under a minute), same keys")
    ap.add_argument("--out", default="results/bench_envs.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    q = args.quick
    res: dict[str, float] = {}
    for b in (1, 64, 1024):
        res[f"maze_state_b{b}_steps_per_s"] = env_rate(b, "state", 100 if q else 400)
    res["maze_pixels_b1024_frames_per_s"] = env_rate(1024, "pixels", 20 if q else 100)

    maze = EnvFactory({"kind": "maze", "layout": "c_maze", "num_envs": 64})
    nb = 3 if q else 10
    for kind in KINDS:  # the worker-count sweep
        for w in (1,) if kind == "single" else (1, 2):
            try:
                r, st = collector_rate(maze, kind, w, 6400, nb)
            except ImportError as e:  # ray is the optional [distributed] extra
                print(f"{kind} unavailable: {e}")
                r, st = float("nan"), float("nan")
            res[f"frames_per_s_{kind}_w{w}"], res[f"startup_s_{kind}_w{w}"] = r, st
    from uvpn_rl.envs.dmc import make_dmc_env

    for mode in ("state", "pixels"):
        fn = partial(make_dmc_env, "point_mass", "easy", from_pixels=mode == "pixels", seed=0)
        fpb = (400 if mode == "state" else 100) * (1 if q else 4)
        r, s = collector_rate(fn, "multi_sync", 2, fpb, nb)
        res[f"collector_dmc_point_mass_{mode}_w2_frames_per_s"] = r
        res[f"collector_dmc_point_mass_{mode}_w2_startup_s"] = s
    width = max(map(len, res))
    print(f"{'metric':<{width}}  value")
    for k, v in res.items():
        print(f"{k:<{width}}  {v:,.1f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
