"""Random exploration of an environment through a TorchRL collector: frames/s and a picture of the visited states.

Plain Python: ``explore(EnvConfig(...), CollectorConfig(...), out_dir)``. Hydra app (``uvpn-explore``): the
package's ``conf/explore.yaml`` over :class:`ExploreConfig`, with the ``env`` and ``collector`` groups, e.g.
``uvpn-explore env=maze_four_rooms collector=single``.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

from ..collectors import CollectorConfig, make_collector, shutdown  # noqa: E402
from .._config import as_config  # noqa: E402
from ..envs.factory import EnvConfig, EnvFactory  # noqa: E402

__all__ = ["ExploreConfig", "explore", "main"]


@dataclass
class ExploreConfig:
    """The exploration app (``uvpn-explore``)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    frames: int = 16_000  # frames to collect (the collector's total_frames)
    seed: int = 0  # collector seed (workers derive theirs from it)
    progress: bool = True  # show a progress bar

    def __post_init__(self) -> None:
        from .._config import check

        check(self.frames >= 1, f"frames must be >= 1, got {self.frames}")
        check(self.collector.total_frames is None,
              f"collector.total_frames={self.collector.total_frames} is not used here: `frames` rules")


def explore(env_cfg: Any, collector_cfg: Any, out_dir: str | Path = ".", progress: bool = True) -> dict:
    """Collect with a random policy; returns (and writes to ``out_dir/explore.json``) the throughput figures."""
    from tqdm import tqdm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    env_cfg = as_config(env_cfg, EnvConfig)
    make = EnvFactory(env_cfg)
    t_start = time.perf_counter()
    collector = make_collector(collector_cfg, make, policy=None)
    if collector.total_frames < 0:
        shutdown(collector)
        raise ValueError("explore needs a finite collector.total_frames")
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
        from ..envs.maze import MazeEnv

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

    from hydra.core.config_store import ConfigStore


    ConfigStore.instance().store(name="explore_schema", node=ExploreConfig)

    @hydra.main(config_path="pkg://uvpn_rl.conf", config_name="explore", version_base="1.3")
    def _run(cfg: DictConfig) -> None:
        import dataclasses

        from hydra.core.hydra_config import HydraConfig

        c = as_config(cfg, ExploreConfig)
        collector = dataclasses.replace(c.collector, total_frames=c.frames, seed=c.seed)
        explore(c.env, collector, HydraConfig.get().runtime.output_dir, progress=c.progress)

    _run()


if __name__ == "__main__":
    main()
