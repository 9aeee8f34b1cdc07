"""Rewrite a trusted run directory of an earlier release as plain-data checkpoints (see
:func:`uvpn_rl.trainers.checkpoint.convert`)::

    python -m uvpn_rl.trainers.convert RUN_DIR    # a run of your own: its checkpoints are unpickled
"""

from __future__ import annotations

import sys

from .checkpoint import convert


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        raise SystemExit("usage: python -m uvpn_rl.trainers.convert RUN_DIR  (a run of your own: it is unpickled)")
    for path in convert(args[0]):
        print(f"converted {path}")


if __name__ == "__main__":
    main()
