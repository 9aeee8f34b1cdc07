"""Checkpoint save / load time and size of the default runs (state and pixel Maze), with a full graph.

    python scripts/bench_checkpoint.py [--frames 16000] [--out results/bench_checkpoint.json]

For each env option (``maze_c``, ``maze_c_pixels``), the trainer is built from the shipped defaults (Hydra
composition of ``uvpn_rl/conf/config.yaml``); ``--frames`` transitions of random-policy rollouts are stored in its
replay and graph (the default run collects 16,000: 10 iterations of 1,600), nothing is trained, then the
checkpoint is saved ``--repeats`` times (the best time is reported) and loaded once. Flat JSON keys, per
``<obs>`` in ``state, pixels``: ``save_s_<obs>``, ``load_s_<obs>``, ``checkpoint_mb_<obs>`` (the newest
``state.pt``), ``replay_mb_<obs>`` (memory-mapped replay files on disk, referred to, not copied; 0 in RAM),
``graph_vertices_<obs>``, ``frames_<obs>``.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def dir_mb(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 2**20 if path.exists() else 0.0


def measure(env_option: str, frames: int, repeats: int, root: Path) -> dict:
    from uvpn_rl.envs.factory import make_env
    from uvpn_rl.trainers import UVPNTrainer
    from uvpn_rl.trainers import checkpoint as ckpt
    from uvpn_rl.trainers.app import compose_config

    run_dir = root / env_option
    cfg = compose_config([f"env={env_option}"])
    cfg.update(run_dir=str(run_dir), progress=False, plots=False)
    trainer = UVPNTrainer(cfg)
    memory, embed = trainer.parts.memory, trainer.parts.nets.metric.embed
    env = make_env(trainer.cfg.env, seed=0)
    steps = max(1, trainer.cfg.env.max_steps)
    stored = 0
    while stored < frames:
        batch = env.rollout(steps, break_when_any_done=False)
        memory.store(batch, embed)
        stored += batch.numel()
    trainer.counters.env_frames = stored
    best = float("inf")
    for i in range(repeats):
        trainer.counters.iteration = i + 1
        t = time.perf_counter()
        path = trainer.save(run_dir)
        best = min(best, time.perf_counter() - t)
    t = time.perf_counter()
    ckpt.load(run_dir)
    load_s = time.perf_counter() - t
    return {"save_s": best, "load_s": load_s, "checkpoint_mb": path.stat().st_size / 2**20,
            "replay_mb": dir_mb(run_dir / "replay") if memory.replay_by_reference else 0.0,
            "graph_vertices": memory.graph.num_vertices, "frames": stored}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=16_000, help="transitions stored before saving")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="results/bench_checkpoint.json")
    args = ap.parse_args()
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for obs, option in (("state", "maze_c"), ("pixels", "maze_c_pixels")):
            for k, v in measure(option, args.frames, args.repeats, Path(tmp)).items():
                out[f"{k}_{obs}"] = v
    for k in sorted(out):
        print(f"{k:<24} {out[k]:>12.3f}" if isinstance(out[k], float) else f"{k:<24} {out[k]:>12}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, sort_keys=True))


if __name__ == "__main__":
    main()
