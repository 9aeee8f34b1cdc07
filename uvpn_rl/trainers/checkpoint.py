"""Atomic checkpoints: write to a temporary file, keep the previous good one, then rename."""

from __future__ import annotations

import os
from pathlib import Path

import torch

__all__ = ["save_atomic", "load", "CHECKPOINT_NAME"]

CHECKPOINT_NAME = "checkpoint.pt"


def save_atomic(state: dict, path: str | Path) -> Path:
    """``torch.save`` to ``path.tmp``, fsync, check it loads, then ``path -> path.prev`` and ``path.tmp -> path``.

    A crash (even SIGKILL) at any point leaves ``path`` or ``path.prev`` a complete checkpoint; a write that
    fails the check never replaces the last good one.
    """
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    torch.load(tmp, map_location="cpu", weights_only=False)  # a torn or corrupt write raises here
    if path.exists():
        os.replace(path, path.with_suffix(path.suffix + ".prev"))
    os.replace(tmp, path)
    return path


def load(path: str | Path) -> dict:
    """Load a checkpoint; a missing or unreadable file raises ``FileNotFoundError`` / ``RuntimeError`` naming it."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint to resume from at {path} (run without resume, or point resume= "
                                f"at a run directory that holds {CHECKPOINT_NAME})")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a corrupt file
        prev = path.with_suffix(path.suffix + ".prev")
        hint = f"; the previous checkpoint {prev} may be intact" if prev.exists() else ""
        raise RuntimeError(f"checkpoint {path} is corrupt or unreadable ({type(e).__name__}: {e}){hint}") from e
    if not isinstance(state, dict) or "counters" not in state:
        raise RuntimeError(f"checkpoint {path} is not a uvpn_rl trainer checkpoint")
    return state
