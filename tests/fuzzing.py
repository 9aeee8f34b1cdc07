"""Byte-level mutations of files for the loaders' fuzz tests (hypothesis)."""

from __future__ import annotations

from hypothesis import strategies as st

#: The byte-level mutation kinds of :func:`mutate_bytes`.
BYTE_MUTATIONS = ("truncate", "flip", "splice")


def mutate_bytes(raw: bytes, data, kind: str, max_insert: int = 64) -> bytes:
    """``raw`` cut short (``"truncate"``), with 1-8 bytes overwritten (``"flip"``) or with 1-``max_insert`` random
    bytes inserted (``"splice"``), drawn from hypothesis's ``data``."""
    out = bytearray(raw)
    if kind == "truncate":
        return bytes(out[: data.draw(st.integers(0, max(len(out) - 1, 0)))])
    if kind == "flip" and out:
        for _ in range(data.draw(st.integers(1, 8))):
            out[data.draw(st.integers(0, len(out) - 1))] = data.draw(st.integers(0, 255))
        return bytes(out)
    at = data.draw(st.integers(0, len(out)))
    out[at:at] = data.draw(st.binary(min_size=1, max_size=max_insert))
    return bytes(out)
