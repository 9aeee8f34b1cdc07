"""Maze layouts as data: a square arena ``[-size, size]^2`` and axis-aligned rectangular walls.

A layout comes from a shipped name (``open``, ``c_maze``, ``four_rooms``), a YAML file, a mapping
``{"size": 1.0, "walls": [[x0, y0, x1, y1], ...]}`` or a :class:`Layout`. Walls are validated when the
layout is built, so a bad wall fails before any environment state is touched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
import yaml

LAYOUT_DIR = Path(__file__).with_name("layouts")

__all__ = ["Layout", "load_layout", "available_layouts", "LAYOUT_DIR"]


def available_layouts() -> list[str]:
    """Names of the layouts shipped with the package."""
    return sorted(p.stem for p in LAYOUT_DIR.glob("*.yaml"))


@dataclass(frozen=True)
class Layout:
    """An arena ``[-size, size]^2`` with walls ``(x0, y0, x1, y1)``, ``x0 < x1``, ``y0 < y1``."""

    walls: tuple[tuple[float, float, float, float], ...] = ()
    size: float = 1.0
    name: str = "custom"

    def __post_init__(self) -> None:
        if not (isinstance(self.size, (int, float)) and math.isfinite(self.size) and self.size > 0):
            raise ValueError(f"layout {self.name!r}: arena size must be a positive finite number, got {self.size!r}")
        walls = []
        for w in self.walls:
            w = tuple(float(v) for v in w)
            if len(w) != 4 or not all(math.isfinite(v) for v in w):
                raise ValueError(f"layout {self.name!r}: a wall must be 4 finite numbers [x0, y0, x1, y1], got {w!r}")
            x0, y0, x1, y1 = w
            if not (x0 < x1 and y0 < y1):
                raise ValueError(f"layout {self.name!r}: wall {list(w)} needs x0 < x1 and y0 < y1")
            s = self.size
            if min(x0, y0) < -s - 1e-9 or max(x1, y1) > s + 1e-9:
                raise ValueError(f"layout {self.name!r}: wall {list(w)} lies outside the arena [-{s}, {s}]^2")
            walls.append(w)
        object.__setattr__(self, "walls", tuple(walls))

    def walls_tensor(self, device: torch.device | str | None = None) -> torch.Tensor:
        """Walls as a float32 tensor ``[W, 4]``."""
        return torch.tensor(self.walls, dtype=torch.float32, device=device).reshape(-1, 4)

    def with_walls(self, extra: Sequence[Sequence[float]], name: str | None = None) -> "Layout":
        """This layout plus ``extra`` walls."""
        return Layout(walls=self.walls + tuple(tuple(w) for w in extra), size=self.size, name=name or self.name + "+")

    def to_dict(self) -> dict:
        return {"name": self.name, "size": self.size, "walls": [list(w) for w in self.walls]}


def _from_mapping(data: Mapping, default_name: str) -> Layout:
    """A :class:`Layout` from ``{"walls", "size", "name"}``; anything else raises ``ValueError`` naming the key."""
    unknown = set(data) - {"walls", "size", "name"}
    if unknown:
        raise ValueError(f"unknown layout keys {sorted(map(str, unknown))}; expected walls, size, name")
    walls, size, name = data.get("walls") or (), data.get("size", 1.0), data.get("name", default_name)
    if not isinstance(walls, (list, tuple)) or not all(isinstance(w, (list, tuple)) for w in walls):
        raise ValueError(f"layout walls must be a list of [x0, y0, x1, y1] lists, got {str(walls)[:80]!r}")
    for w in walls:
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in w):
            raise ValueError(f"layout walls: a wall must be 4 numbers [x0, y0, x1, y1], got {str(w)[:80]!r}")
    if isinstance(size, bool) or not isinstance(size, (int, float)):
        raise ValueError(f"layout size must be a number, got {str(size)[:80]!r}")
    if not isinstance(name, str):
        raise ValueError(f"layout name must be a string, got {str(name)[:80]!r}")
    try:
        return Layout(walls=tuple(tuple(w) for w in walls), size=float(size), name=name)
    except OverflowError:
        raise ValueError(f"layout {name!r}: a number is too large for a float") from None


def load_layout(spec: Any) -> Layout:
    """Build a :class:`Layout` from a name, a YAML path, a mapping, a list of walls, or a Layout."""
    if isinstance(spec, Layout):
        return spec
    if isinstance(spec, (str, Path)):
        path = Path(spec)
        if not path.suffix:
            path = LAYOUT_DIR / f"{spec}.yaml"
            if not path.exists():
                raise ValueError(f"unknown maze layout {str(spec)!r}; available: {available_layouts()}")
        elif not path.exists():
            raise ValueError(f"maze layout file {str(spec)!r} does not exist")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise ValueError(f"maze layout file {str(path)!r} is not readable YAML ({first})") from None
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ValueError(f"maze layout file {str(path)!r} must hold a mapping with walls, size and name, got a "
                             f"{type(data).__name__}")
        try:
            return _from_mapping(data, path.stem)
        except ValueError as e:
            raise ValueError(f"maze layout file {str(path)!r}: {e}") from None
    if isinstance(spec, Mapping) or hasattr(spec, "keys"):
        return _from_mapping(dict(spec), "custom")
    if isinstance(spec, Sequence):
        return Layout(walls=tuple(tuple(w) for w in spec))
    raise TypeError(f"cannot build a maze layout from {type(spec).__name__}: {spec!r}")
