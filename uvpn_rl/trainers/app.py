"""The Hydra app of the trainer: ``uvpn-train`` (console script) and ``scripts/train.py``.

Hydra stays here: the composed config is turned into plain containers and handed to :class:`UVPNTrainer`,
which validates it against the structured configs (:mod:`uvpn_rl.trainers.config`). Examples::

    uvpn-train                                   # the default c_maze state run
    uvpn-train env=dmc_point_mass iterations=4   # dm-control point mass
    uvpn-train -m algo.lr=1e-4,3e-4 seed=0,1     # a multirun: one directory per job
    uvpn-train resume=true hydra.run.dir=outputs/train/<run>   # continue a run
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

CONFIG_DIR = str(Path(__file__).resolve().parents[2] / "conf")

__all__ = ["main", "CONFIG_DIR"]


def run(cfg) -> dict:
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from .trainer import UVPNTrainer

    container = OmegaConf.to_container(cfg, resolve=True)
    container.pop("hydra", None)
    if container.get("run_dir") is None:
        container["run_dir"] = HydraConfig.get().runtime.output_dir
    return UVPNTrainer(container).train()


def main() -> None:
    import hydra

    @hydra.main(config_path=CONFIG_DIR, config_name="config", version_base="1.3")
    def _main(cfg) -> None:
        run(cfg)

    _main()


if __name__ == "__main__":
    main()
