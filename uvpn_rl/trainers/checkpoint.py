"""Versioned checkpoints with a manifest: a save never breaks the last good checkpoint.

Layout of a run directory::

    checkpoints/
        manifest.json          # {"format": 1, "checkpoints": [{"name", "iteration", "file", "bytes", "sha256"}]}
        000003/state.pt        # one directory per saved version, oldest first in the manifest
        000004/state.pt

:func:`save` writes the new version into ``<name>.tmp/`` (fsynced, hashed while written), renames it into place,
then rewrites the manifest atomically (``manifest.json.tmp`` -> ``manifest.json``) and only then deletes the
versions beyond ``keep``. A crash (even SIGKILL) or a failed write (no space left, ...) at any point leaves the
manifest naming complete versions only; a failed save removes its partial directory and raises
:class:`CheckpointSaveError` naming the file and the intact version.

:func:`load` takes the newest version whose size and SHA-256 match the manifest and that loads; a truncated or
corrupt one is skipped with a warning naming its file (and the version it falls back to).
Without a readable manifest the version directories are tried newest first. Runs of earlier releases
(``checkpoint.pt`` and ``checkpoint.pt.prev`` in the run directory) are found the same way.

A checkpoint is data, never code: ``state.pt`` holds only tensors, numbers, strings and plain containers (TensorDicts
and numpy arrays are written as marked dicts of tensors, choices as their names: :func:`encode` / :func:`decode`),
and it is read with ``torch.load(..., weights_only=True)``. A file that needs any other global (a pickled object,
as a crafted file or a checkpoint of an earlier release holds) is refused with :class:`UnsafeCheckpointError`
naming the file and the global, and nothing in it runs; :func:`convert` rewrites a trusted older run in place
(``python -m uvpn_rl.trainers.convert RUN_DIR``, on your own machine).

Memory-mapped replay buffers are not in ``state.pt``: the checkpoint refers to their files (see
:mod:`uvpn_rl.trainers.memory`), so a save writes megabytes, not the gigabytes of a pixel replay.
"""

from __future__ import annotations

import enum
import hashlib
import json
import os
import re
import shutil
import warnings
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

__all__ = ["save", "load", "convert", "encode", "decode", "CheckpointSaveError", "UnsafeCheckpointError",
           "CHECKPOINT_DIR", "MANIFEST", "STATE_FILE", "FORMAT"]

CHECKPOINT_DIR = "checkpoints"
MANIFEST = "manifest.json"
STATE_FILE = "state.pt"
FORMAT = 1
_LEGACY = ("checkpoint.pt", "checkpoint.pt.prev")  # before versioned directories


class CheckpointSaveError(OSError):
    """Writing a checkpoint failed; the previous good version is untouched (the message names both)."""


class UnsafeCheckpointError(RuntimeError):
    """A checkpoint file needs a global that plain data does not (a pickled object): refused, nothing ran."""


_TD, _ND = "__tensordict__", "__ndarray__"


def encode(obj):
    """``obj`` as plain data that ``torch.load(weights_only=True)`` reads: a TensorDict becomes
    ``{"__tensordict__": {key: value}, "batch_size": [...]}``, a numpy array ``{"__ndarray__": tensor, "dtype":
    name}``, a numpy scalar its Python number, an enum (a config choice) its value; dicts, lists and tuples are
    encoded entry by entry. :func:`decode` inverts it (choices stay their names)."""
    if isinstance(obj, TensorDictBase):
        return {_TD: {k: encode(obj.get(k)) for k in obj.keys()}, "batch_size": list(obj.batch_size)}
    if isinstance(obj, np.ndarray):
        if obj.dtype == object:
            raise TypeError("a checkpoint cannot hold a numpy array of Python objects")
        wide = obj.astype(np.int64) if obj.dtype in (np.uint16, np.uint32, np.uint64) else obj
        return {_ND: torch.from_numpy(np.ascontiguousarray(wide)).clone(), "dtype": obj.dtype.str}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, dict):  # an OrderedDict stays one, with a module state_dict's _metadata
        out = {k: encode(v) for k, v in obj.items()}
        if isinstance(obj, OrderedDict):
            out = OrderedDict(out)
            if hasattr(obj, "_metadata"):
                out._metadata = encode(obj._metadata)
        return out
    if isinstance(obj, torch.Size):
        return obj
    if isinstance(obj, (list, tuple)):
        return type(obj)(encode(v) for v in obj) if type(obj) in (list, tuple) else [encode(v) for v in obj]
    return obj


def decode(obj):
    """The inverse of :func:`encode`."""
    if isinstance(obj, dict):
        if _TD in obj and set(obj) == {_TD, "batch_size"}:
            return TensorDict({k: decode(v) for k, v in obj[_TD].items()}, batch_size=obj["batch_size"])
        if _ND in obj and set(obj) == {_ND, "dtype"}:
            return obj[_ND].numpy().astype(np.dtype(obj["dtype"]))
        out = {k: decode(v) for k, v in obj.items()}
        if isinstance(obj, OrderedDict):
            out = OrderedDict(out)
            if hasattr(obj, "_metadata"):
                out._metadata = obj._metadata
        return out
    if isinstance(obj, (list, tuple)):
        return type(obj)(decode(v) for v in obj)
    return obj


class _HashingWriter:
    """A binary file wrapper that hashes and counts what goes through ``write``."""

    def __init__(self, f) -> None:
        self.f, self.sha, self.bytes = f, hashlib.sha256(), 0

    def write(self, b) -> int:
        n = self.f.write(b)
        self.sha.update(memoryview(b)[:n] if n is not None else b)
        self.bytes += n if n is not None else len(b)
        return n

    def flush(self) -> None:
        self.f.flush()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _sha256(path: Path, chunk: int = 1 << 22) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def _read_manifest(root: Path) -> list[dict] | None:
    """The manifest's entries, oldest first; ``None`` when it is missing or unreadable (warned)."""
    path = root / MANIFEST
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
        entries = list(data["checkpoints"])
        for e in entries:
            e["name"], e["iteration"], e["file"] = str(e["name"]), int(e["iteration"]), str(e["file"])
        return entries
    except (OSError, ValueError, KeyError, TypeError) as e:
        warnings.warn(f"checkpoint manifest {path} is unreadable ({type(e).__name__}: {e}); trying the version "
                      f"directories in {root} newest first", RuntimeWarning, stacklevel=3)
        return None


def _write_manifest(root: Path, entries: list[dict]) -> None:
    tmp = root / (MANIFEST + ".tmp")
    with open(tmp, "w") as f:
        json.dump({"format": FORMAT, "checkpoints": entries}, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, root / MANIFEST)
    _fsync_dir(root)


def save(state: dict, run_dir: str | Path, iteration: int, keep: int = 2) -> Path:
    """Write ``state`` as version ``iteration`` of ``run_dir``'s checkpoints; keep the newest ``keep`` versions.

    Returns the path of the new ``state.pt``. Raises :class:`CheckpointSaveError` (the partial version removed,
    the manifest unchanged) when writing fails, e.g. for lack of space.
    """
    if keep < 1:
        raise ValueError(f"keep={keep!r}: at least one checkpoint version must be kept")
    root = Path(run_dir) / CHECKPOINT_DIR
    root.mkdir(parents=True, exist_ok=True)
    name = f"{int(iteration):06d}"
    final, tmp = root / name, root / (name + ".tmp")
    entries = [e for e in (_read_manifest(root) or []) if e["name"] != name]
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        with open(tmp / STATE_FILE, "wb") as f:
            w = _HashingWriter(f)
            torch.save(encode(state), w)
            f.flush()
            os.fsync(f.fileno())
        _fsync_dir(tmp)
        if final.exists():  # the same iteration saved again (a resumed run redoing it): replace it
            shutil.rmtree(final)
        os.replace(tmp, final)
        _fsync_dir(root)
        entry = {"name": name, "iteration": int(iteration), "file": f"{name}/{STATE_FILE}", "bytes": w.bytes,
                 "sha256": w.sha.hexdigest()}
        kept_entries = (entries + [entry])[-keep:]
        _write_manifest(root, kept_entries)
    except Exception as e:
        shutil.rmtree(tmp, ignore_errors=True)
        good = entries[-1]["file"] if entries else None
        kept = f"the last good checkpoint {root / good} is intact" if good else "no earlier checkpoint exists"
        raise CheckpointSaveError(f"saving checkpoint {final / STATE_FILE} failed ({type(e).__name__}: {e}); "
                                  f"{kept}") from e
    names = {e["name"] for e in kept_entries}
    for d in root.iterdir():  # deleted only now that the manifest no longer names them (and crashed saves' leftovers)
        if d.is_dir() and d.name not in names and (d.name.isdigit() or d.name.endswith(".tmp")):
            shutil.rmtree(d, ignore_errors=True)
    return final / STATE_FILE


def _candidates(run_dir: Path) -> list[tuple[Path, dict | None]]:
    """Checkpoint files newest first, with their manifest entry (``None``: unverified)."""
    root = run_dir / CHECKPOINT_DIR
    out: list[tuple[Path, dict | None]] = []
    if root.is_dir():
        entries = _read_manifest(root)
        if entries is not None:
            out += [(root / e["file"], e) for e in reversed(entries)]
        else:
            dirs = sorted((d for d in root.iterdir() if d.is_dir() and d.name.isdigit()), key=lambda d: int(d.name))
            out += [(d / STATE_FILE, None) for d in reversed(dirs)]
    out += [(run_dir / n, None) for n in _LEGACY if (run_dir / n).exists()]
    return out


def _read(path: Path, entry: dict | None) -> dict:
    if not path.exists():
        raise FileNotFoundError("the file is missing")
    if entry is not None:
        size = path.stat().st_size
        if size != entry.get("bytes", size):
            raise RuntimeError(f"it holds {size} bytes, the manifest says {entry['bytes']} (truncated?)")
        if "sha256" in entry and _sha256(path) != entry["sha256"]:
            raise RuntimeError("its SHA-256 does not match the manifest (corrupt)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - weights_only refusals come as UnpicklingError or RuntimeError
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(e))
        if found:
            raise UnsafeCheckpointError(
                f"checkpoint {path} is refused: it needs the Python global {found.group(1)}, and a checkpoint "
                f"holds plain data only (nothing in it was run). A run written by an earlier release of uvpn_rl: "
                f"convert it on your own trusted machine with `python -m uvpn_rl.trainers.convert "
                f"{path.parent.parent.parent if path.parent.parent.name == CHECKPOINT_DIR else path.parent}`") from None
        raise
    if not isinstance(state, dict) or "counters" not in state:
        raise RuntimeError("it is not a uvpn_rl trainer checkpoint")
    return decode(state)


def load(run_dir: str | Path) -> dict:
    """The newest good checkpoint of ``run_dir``.

    A version that is missing, truncated, corrupt or not a trainer checkpoint is skipped with a ``RuntimeWarning``
    naming its file. Raises ``FileNotFoundError`` when ``run_dir`` holds no checkpoint, ``RuntimeError`` naming
    every file tried when none is good.
    """
    run_dir = Path(run_dir)
    if run_dir.suffix == ".pt" or run_dir.is_file():  # a checkpoint file given directly
        try:
            return _read(run_dir, None)
        except UnsafeCheckpointError:
            raise
        except Exception as e:  # noqa: BLE001 - whatever the bytes are, one line naming the file
            first = str(e).strip().splitlines()[0] if str(e).strip() else ""
            raise RuntimeError(f"checkpoint {run_dir} is unusable ({type(e).__name__}: {first})") from None
    candidates = _candidates(run_dir)
    if not candidates:
        raise FileNotFoundError(f"no checkpoint to resume from in {run_dir} (no {CHECKPOINT_DIR}/{MANIFEST}; run "
                                f"without resume, or point resume= at a run directory that holds one)")
    failures = []
    for i, (path, entry) in enumerate(candidates):
        try:
            state = _read(path, entry)
        except UnsafeCheckpointError:
            raise  # not a damaged file: a file that would run code; nothing older is tried
        except Exception as e:  # noqa: BLE001 - any failure means this version is unusable
            failures.append(f"{path}: {type(e).__name__}: {e}")
            nxt = candidates[i + 1][0] if i + 1 < len(candidates) else None
            warnings.warn(f"checkpoint {path} is unusable ({type(e).__name__}: {e}); "
                          + (f"falling back to {nxt}" if nxt else "no earlier checkpoint to fall back to"),
                          RuntimeWarning, stacklevel=2)
            continue
        return state
    raise RuntimeError(f"no good checkpoint in {run_dir}; every one is corrupt or unreadable:\n  "
                       + "\n  ".join(failures))


def convert(run_dir: str | Path) -> list[Path]:
    """Rewrite every checkpoint version of a **trusted** run directory written by an earlier release (pickled
    objects inside) as plain data, in place, with a new manifest; returns the files rewritten. Unpickling runs
    whatever the file holds: call this only on your own runs."""
    root = Path(run_dir) / CHECKPOINT_DIR
    entries = _read_manifest(root) or []
    done = []
    for e in entries:
        path = root / e["file"]
        state = torch.load(path, map_location="cpu", weights_only=False)  # trusted by the caller
        with open(path.with_suffix(".tmp"), "wb") as f:
            w = _HashingWriter(f)
            torch.save(encode(state), w)
            f.flush()
            os.fsync(f.fileno())
        os.replace(path.with_suffix(".tmp"), path)
        e.update(bytes=w.bytes, sha256=w.sha.hexdigest())
        done.append(path)
    if entries:
        _write_manifest(root, entries)
    return done

