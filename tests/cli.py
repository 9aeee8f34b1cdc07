"""The command-line side of the tests: tiny ``uvpn-train`` overrides and a runner that reports failures."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: A run of a few seconds: one in-process batch of 200 frames, a 150-vertex graph, a handful of optimiser steps.
TINY = ["iterations=1", "collector=single", "collector.frames_per_batch=200", "env.num_envs=4",
        "graph.capacity=150", "algo.metric_steps=5", "algo.value_steps=5", "algo.uvpn_steps=2",
        "algo.inverse_steps=2", "algo.gred_steps=2", "algo.hidden=32", "eval.num_pairs=2", "eval.value_pairs=20",
        "eval.max_steps=5", "eval.priorities=[dijkstra,uvpn_star]", "plots=false", "progress=false", "threads=1"]


def run(cmd: list[str], *, cwd: str | Path | None = None, env: dict | None = None, timeout: float = 300):
    """Runs ``cmd`` (the repository importable unless ``env`` says otherwise); a failure shows its stderr."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    proc = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"{cmd} exited {proc.returncode}:\n{proc.stderr[-4000:]}"
    return proc


def train(overrides: list[str], **kw):
    """``uvpn-train <overrides>`` through the interpreter running the tests."""
    return run([sys.executable, "-m", "uvpn_rl.trainers.app", *overrides], **kw)
