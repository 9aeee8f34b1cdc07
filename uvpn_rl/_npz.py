"""Reading ``.npz`` files from elsewhere as data (datasets, graph snapshots): :func:`read_npz`."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np

__all__ = ["read_npz"]


def read_npz(path: str | Path, what: str = "file") -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` file, read as data: no pickled object is ever loaded, and an array whose header
    claims more bytes than the file holds for it is refused before anything is allocated. Any fault raises one
    ``ValueError`` naming ``what``, the file (and the array)."""
    p = Path(path)
    fmt = np.lib.format
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(p) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    continue
                key = info.filename[:-4]
                with zf.open(info) as f:
                    version = fmt.read_magic(f)
                    read_header = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
                    shape, fortran, dtype = read_header(f)
                    if dtype.hasobject:
                        raise ValueError(f"{what} {str(p)!r}: {key!r} holds Python objects (only numeric arrays are "
                                         f"read)")
                    need = math.prod(shape) * dtype.itemsize
                    if need > info.file_size:
                        raise ValueError(f"{what} {str(p)!r}: {key!r} claims shape {list(shape)} ({need} bytes) but "
                                         f"the file holds {info.file_size} bytes for it")
                    data = f.read(need)
                    if len(data) != need:
                        raise ValueError(f"{what} {str(p)!r}: {key!r} is truncated ({len(data)} of {need} bytes)")
                    arr = np.frombuffer(data, dtype=dtype)
                    out[key] = (arr.reshape(shape[::-1]).T if fortran else arr.reshape(shape)).copy()
    except ValueError as e:
        if str(p) in str(e):
            raise
        raise ValueError(f"{what} {str(p)!r}: not a readable npz file ({e})") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, KeyError, NotImplementedError,
            RuntimeError) as e:
        raise ValueError(f"{what} {str(p)!r}: not a readable npz file ({type(e).__name__}: {e})") from None
    return out
