"""Config slices as dataclasses: build one from a dataclass, mapping or OmegaConf node, checking keys and types.

Hydra stays at the edge: library factories take one slice (``make_env(cfg.env)``) and call :func:`as_config`, so
a typo or a wrong type fails at start with the key's name, whether the config came from YAML or from Python.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Mapping

__all__ = ["as_config", "to_container"]


def to_container(cfg: Any) -> Any:
    """Plain Python containers from an OmegaConf node (resolved), a dataclass, or anything else (unchanged)."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(cfg, (DictConfig, ListConfig)):
            return OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return dataclasses.asdict(cfg)
    return cfg


def _type_ok(value: Any, tp: Any) -> bool:
    if tp is Any or tp is object:
        return True
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, a) for a in typing.get_args(tp))
    if tp is type(None):
        return value is None
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if origin in (list, tuple, typing.Sequence):
        return isinstance(value, (list, tuple))
    if origin in (dict, typing.Mapping):
        return isinstance(value, Mapping)
    if dataclasses.is_dataclass(tp):
        return isinstance(value, (tp, Mapping))
    return True


def as_config(cfg: Any, cls: type):
    """A ``cls`` instance from ``cfg`` (an instance, a mapping, an OmegaConf node or None for the defaults).

    Unknown keys raise ``ValueError`` naming them; a value of the wrong type raises ``TypeError`` naming
    ``cls.key``. Nested dataclass fields are built recursively. Ints are accepted for floats.
    """
    if isinstance(cfg, cls):
        return cfg
    if cfg is None:
        return cls()
    cfg = to_container(cfg)
    if not isinstance(cfg, Mapping):
        raise TypeError(f"expected a {cls.__name__}, a mapping or a DictConfig, got {type(cfg).__name__}: {cfg!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(str(k) for k in cfg if k not in fields and k != "_target_")
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys {unknown}; valid keys: {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in cfg.items():
        if name == "_target_":
            continue
        tp = hints.get(name, Any)
        if dataclasses.is_dataclass(tp) and isinstance(value, Mapping):
            value = as_config(value, tp)
        elif not _type_ok(value, tp):
            raise TypeError(f"{cls.__name__}.{name} must be {getattr(tp, '__name__', tp)}, got {value!r}")
        elif tp is float and isinstance(value, int):
            value = float(value)
        kwargs[name] = value
    return cls(**kwargs)
