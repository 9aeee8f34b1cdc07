"""Thin entry point over the Hydra app: ``python scripts/train.py [overrides]`` (same as ``uvpn-train``)."""

from uvpn_rl.trainers.app import main

if __name__ == "__main__":
    main()
