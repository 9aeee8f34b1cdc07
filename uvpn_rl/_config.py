"""Config slices as dataclasses, one way: OmegaConf's structured configs.

Every config of the package is a dataclass whose fields hold the only defaults. The same machinery checks it
whether it comes from Hydra (the schemas are registered in Hydra's ConfigStore, so a bad key or type fails at
composition) or from plain Python (:func:`as_config` merges a mapping into the dataclass's structured config):

* keys and types: OmegaConf (a choice is a :class:`Choice` enum, so a bad option name is a type error);
* what types cannot say (ranges, relations between keys): the dataclass's ``__post_init__``, raising
  ``ValueError`` that names the key and the value.

Library factories take one slice (``make_env(cfg.env)``) and call :func:`as_config`.
"""

from __future__ import annotations

import dataclasses
import enum
import typing
from typing import Any, Mapping

__all__ = ["Choice", "as_config", "to_container", "check"]


class Choice(str, enum.Enum):
    """Base of every named choice (priority, algorithm, encoder, writer, ...): a ``str`` enum, so OmegaConf
    checks the names and members compare equal to their names (``Priority.astar == "astar"``)."""

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)

    def __repr__(self) -> str:
        return repr(str(self.value))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(m.value for m in cls)

    @classmethod
    def parse(cls, value: Any, key: str | None = None):
        """The member named ``value`` (a member or its name); an unknown name raises ``ValueError`` naming it."""
        if isinstance(value, cls):
            return value
        try:
            return cls(value)
        except ValueError:
            what = key or cls.__name__
            raise ValueError(f"unknown {what} {value!r}; expected one of {list(cls.names())}") from None


def check(ok: bool, msg: str) -> None:
    """``raise ValueError(msg)`` unless ``ok``: the one style of range check in ``__post_init__``."""
    if not ok:
        raise ValueError(msg)


def to_container(cfg: Any) -> Any:
    """Plain Python containers from an OmegaConf node (resolved), a dataclass, or anything else (unchanged)."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(cfg, (DictConfig, ListConfig)):
        return OmegaConf.to_container(cfg, resolve=True)
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return dataclasses.asdict(cfg)
    return cfg


def _field_type(cls: type, path: str) -> Any:
    tp: Any = cls
    for part in path.split("."):
        if not (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
            return None
        tp = typing.get_type_hints(tp).get(part)
    return tp


def _type_name(tp: Any) -> str:
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return f"one of {[m.value for m in tp]}"
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) is typing.Union and len(args) == 1:
        return f"{_type_name(args[0])} or None"
    return getattr(tp, "__name__", str(tp))


def as_config(cfg: Any, cls: type):
    """A ``cls`` instance from ``cfg`` (an instance, a mapping, an OmegaConf node or None for the defaults).

    Unknown keys raise ``ValueError`` naming them; a value of the wrong type (or an unknown choice) raises
    ``TypeError`` naming ``cls.key``; ``__post_init__`` checks raise ``ValueError``. Nested dataclass fields are
    built recursively; ints are accepted for floats, names for choices.
    """
    from omegaconf import OmegaConf
    from omegaconf.errors import ConfigKeyError, ValidationError

    if isinstance(cfg, cls):
        return cfg
    if cfg is None:
        return cls()
    data = to_container(cfg)
    if not isinstance(data, Mapping):
        raise TypeError(f"expected a {cls.__name__}, a mapping or a DictConfig, got {type(cfg).__name__}: {cfg!r}")
    data = {k: v for k, v in data.items() if k != "_target_"}
    try:
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(cls), data))
    except ConfigKeyError as e:
        key = str(e.full_key)
        parent = key.rsplit(".", 1)[0] if "." in key else ""
        owner = _field_type(cls, parent) if parent else cls
        valid = sorted(f.name for f in dataclasses.fields(owner)) if dataclasses.is_dataclass(owner) else []
        raise ValueError(f"unknown {cls.__name__} key {key!r}; valid keys there: {valid}") from None
    except ValidationError as e:
        key = str(e.full_key)
        value = data
        for part in key.split("."):
            value = value.get(part) if isinstance(value, Mapping) else None
        tp = _field_type(cls, key)
        where = f"{cls.__name__}.{key}"
        if isinstance(tp, type) and issubclass(tp, enum.Enum):
            raise ValueError(f"unknown {where} {value!r}; expected one of {[m.value for m in tp]}") from None
        raise TypeError(f"{where} must be {_type_name(tp)}, got {value!r}" if tp is not None
                        else f"{where}: {e.msg}") from None
