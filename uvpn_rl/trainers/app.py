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

__all__ = ["main", "run", "compose_config", "check_command_line", "CONFIG_PATH"]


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


def _keys(node: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in node.items():
        out += _keys(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"]
    return out


def _closest(word: str, choices) -> list[str]:
    import difflib

    choices = list(choices)
    near = difflib.get_close_matches(word, choices, n=len(choices), cutoff=0.0)
    return near


def check_command_line(overrides: list[str]) -> str | None:
    """One line saying what is wrong with ``uvpn-train <overrides>`` (an unknown key or option, a value of the
    wrong type or out of range), with the valid choices closest first; ``None`` when it composes and validates.
    Hydra's own overrides (``hydra.*``, ``hydra/...``) are left to Hydra."""
    import dataclasses
    import re

    from hydra.errors import ConfigCompositionException, MissingConfigException
    from omegaconf.errors import OmegaConfBaseException

    from .config import TrainConfig, load_config

    ours = [o for o in overrides if not o.lstrip("+~").startswith(("hydra.", "hydra/"))]
    try:
        container = compose_config(ours)
    except (ConfigCompositionException, MissingConfigException, OmegaConfBaseException) as e:
        text = f"{e}\n{e.__cause__ or ''}"
        keys = _keys(dataclasses.asdict(TrainConfig()))
        missing = re.search(r"Could not find '([^']+)/([^']+)'", text)
        if missing:
            group, option = missing.groups()
            from hydra import initialize_config_module
            from hydra.core.global_hydra import GlobalHydra

            with initialize_config_module(config_module="uvpn_rl.conf", version_base="1.3"):
                options = GlobalHydra.instance().config_loader().get_group_options(group)
            return f"unknown {group} option {option!r}; {group} options, closest first: {_closest(option, options)}"
        unknown = re.search(r"Key '([^']+)' (?:not in|is not in)", text) or re.search(r"Could not override '([^']+)'",
                                                                                   text)
        if unknown:
            key = next((o.split("=", 1)[0].lstrip("+~") for o in ours if o.split("=", 1)[0].lstrip("+~").endswith(
                unknown.group(1))), unknown.group(1))
            parent = key.rsplit(".", 1)[0] + "." if "." in key else ""
            near = _closest(key, [k for k in keys if k.startswith(parent)] or keys)
            return f"unknown key {key!r}; did you mean {near[0]!r}? Keys{' of ' + parent[:-1] if parent else ''}, " \
                   f"closest first: {near[:12]}"
        full = re.search(r"full_key: (\S+)", text)
        first = str(e).strip().splitlines()
        detail = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith(("Error merging", "    "))]
        return f"{full.group(1) + ': ' if full else ''}{(detail or first or [type(e).__name__])[0].strip()}"
    try:
        from .methods import get_method

        get_method(load_config(container).algo)
    except (ValueError, TypeError) as e:
        return str(e).splitlines()[0]
    return None


def main(argv: list[str] | None = None) -> None:
    import sys

    import hydra

    from .config import register_configs

    register_configs()
    args = list(sys.argv[1:] if argv is None else argv)
    overrides = [a for a in args if "=" in a and not a.startswith("-")]
    if not any(a in ("-m", "--multirun") or a.startswith(("--cfg", "-c", "--help", "-h", "--info", "--hydra-help"))
               for a in args):
        problem = check_command_line(overrides)
        if problem is not None:
            print(f"uvpn-train: {problem}", file=sys.stderr)
            raise SystemExit(2)
        run_dir = next((a.split("=", 1)[1] for a in overrides if a.startswith("run_dir=")), None)
        if run_dir and not any(a.startswith("hydra.run.dir=") for a in overrides):
            args.append(f"hydra.run.dir={run_dir}")  # Hydra's own files (.hydra/, the log) go there too
    sys.argv = [sys.argv[0], *args]

    @hydra.main(config_path=CONFIG_PATH, config_name="config", version_base="1.3")
    def _main(cfg) -> float | None:
        # a sweeper (Optuna) optimises the returned figure: summary[cfg.objective], checked at start
        summary = run(cfg)
        return None if cfg.objective is None or cfg.objective not in summary else float(summary[cfg.objective])

    _main()


if __name__ == "__main__":
    main()
