"""The Hydra app of the trainer: ``uvpn-train`` (console script) and ``scripts/train.py``.

Hydra stays here. The config is the package's ``conf/config.yaml`` composed over the structured configs
registered in Hydra's ConfigStore (:func:`uvpn_rl.trainers.config.register_configs`), so a bad key or type stops
the app at composition; the composed config is validated once more (ranges) and handed to :class:`UVPNTrainer`.
Examples::

    uvpn-train                                   # the default c_maze state run
    uvpn-train env=dmc_point_mass iterations=4   # dm-control point mass
    uvpn-train -m algo.lr=1e-4,3e-4 seed=0,1     # a multirun: one directory per job
    uvpn-train -m hydra/launcher=joblib seed=0,1 # the same, jobs in parallel (the [launchers] extra)
    uvpn-train -m hydra/sweeper=optuna hydra.sweeper.direction=maximize hydra.sweeper.n_trials=8 \
        'algo.lr=tag(log, interval(1e-4, 1e-3))'  # Optuna maximises the returned `objective` (the [optuna] extra)
    uvpn-train resume=true hydra.run.dir=outputs/train/<run>   # continue a run
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

#: Where Hydra finds the package's config (package data, so it works from an installed wheel too).
CONFIG_PATH = "pkg://uvpn_rl.conf"

__all__ = ["main", "run", "compose_config", "CONFIG_PATH"]


def compose_config(overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """The trainer config ``uvpn-train <overrides>`` would run, as a plain dict (no ``hydra`` node), for building
    a :class:`~uvpn_rl.trainers.UVPNTrainer` from Python with the shipped defaults."""
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    from .config import register_configs

    register_configs()
    with initialize_config_module(config_module="uvpn_rl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=list(overrides))
    container = OmegaConf.to_container(cfg, resolve=True)
    container.pop("hydra", None)
    return container


def run(cfg) -> dict:
    """Train from a composed Hydra config (``run_dir`` defaults to Hydra's output directory); returns the
    summary."""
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

    from .config import register_configs

    register_configs()

    @hydra.main(config_path=CONFIG_PATH, config_name="config", version_base="1.3")
    def _main(cfg) -> float | None:
        # a sweeper (Optuna) optimises the returned figure: summary[cfg.objective], checked at start
        summary = run(cfg)
        return None if cfg.objective is None or cfg.objective not in summary else float(summary[cfg.objective])

    _main()


if __name__ == "__main__":
    main()
