"""Random exploration of an environment through a TorchRL collector: frames/s and a picture of the visited states.

Plain Python: ``explore(EnvConfig(...), CollectorConfig(...), out_dir)``. Hydra app (``uvpn-explore``): config
``conf/explore.yaml`` with the ``env`` and ``collector`` groups, e.g. ``uvpn-explore env=maze_four_rooms
collector=single``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

from .envs.collectors import make_collector, shutdown  # noqa: E402
from .envs.factory import EnvFactory, as_config  # noqa: E402

__all__ = ["explore", "main"]


def explore(env_cfg: Any, collector_cfg: Any, out_dir: str | Path = ".", progress: bool = True) -> dict:
    """Collect with a random policy; returns (and writes to ``out_dir/explore.json``) the throughput figures."""
    from tqdm import tqdm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    env_cfg = as_config(env_cfg)
    make = EnvFactory(env_cfg)
    t_start = time.perf_counter()
    collector = make_collector(collector_cfg, make, policy=None)
    positions, frames, t_first, frames_first = [], 0, None, 0
    bar = tqdm(total=collector.total_frames, unit="frames", disable=not progress, desc="explore")
    try:
        for batch in collector:
            n = batch.numel()
            if t_first is None:  # the first batch includes worker start-up: rates are timed after it
                t_first, frames_first = time.perf_counter(), n
            frames += n
            positions.append(batch["next", "position"].reshape(-1, batch["next", "position"].shape[-1]))
            bar.update(n)
        t_end = time.perf_counter()
    finally:
        bar.close()
        shutdown(collector)
    steady = (frames - frames_first) / max(t_end - t_first, 1e-9) if frames > frames_first else float("nan")
    pos = torch.cat(positions)
    stats = {"frames": frames, "wall_time_s": t_end - t_start, "frames_per_s": frames / (t_end - t_start),
             "steady_frames_per_s": steady, "distinct_cells_visited": _coverage(pos)}
    _plot(env_cfg, pos, out_dir / "visited.png")
    (out_dir / "explore.json").write_text(json.dumps(stats, indent=2))
    print(f"explored {frames} frames in {stats['wall_time_s']:.1f} s: {stats['frames_per_s']:.0f} frames/s overall, "
          f"{steady:.0f} frames/s after start-up; picture: {out_dir / 'visited.png'}")
    return stats


def _coverage(pos: torch.Tensor, cells: int = 20) -> int:
    """Distinct cells of a ``cells x cells`` grid over the visited positions' bounding box."""
    p = pos[:, :2]
    lo, hi = p.min(0).values, p.max(0).values
    ij = ((p - lo) / (hi - lo).clamp_min(1e-9) * (cells - 1)).round().long()
    return int(torch.unique(ij[:, 0] * cells + ij[:, 1]).numel())


def _plot(env_cfg, pos: torch.Tensor, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    if env_cfg.kind == "maze":
        from .envs.maze import MazeEnv

        env = MazeEnv(env_cfg.layout, batch_size=[1], obs_mode="state")
        s = env.size
        render = env.background.permute(1, 2, 0).numpy()
        ax.imshow(render, extent=(-s, s, -s, s), origin="upper")
        ax.set_xlim(-s, s)
        ax.set_ylim(-s, s)
    p = pos[:, :2].numpy()
    ax.scatter(p[:, 0], p[:, 1], s=1, alpha=0.2, c="tab:blue")
    ax.set_title(f"visited states ({len(p)} frames)")
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    import hydra
    from omegaconf import DictConfig

    config_path = str(Path(__file__).resolve().parent.parent / "conf")

    @hydra.main(config_path=config_path, config_name="explore", version_base="1.3")
    def _run(cfg: DictConfig) -> None:
        from hydra.core.hydra_config import HydraConfig

        explore(cfg.env, cfg.collector, HydraConfig.get().runtime.output_dir, progress=cfg.progress)

    _run()


if __name__ == "__main__":
    main()
