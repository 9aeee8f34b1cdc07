"""``uvpn-train collector=ray`` end to end on a local Ray instance (the [distributed] extra)."""

import json

import pytest

from tests.cli import TINY, train


@pytest.mark.ray
@pytest.mark.slow
def test_uvpn_train_with_the_ray_collector(tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (optional extra uvpn_rl[distributed])")
    over = [o for o in TINY if not o.startswith("collector")]
    # two remote Collector actors on a local Ray instance sized to them (2 CPUs), two iterations
    out = train([*over, "collector=ray", "collector.num_workers=2", "collector.frames_per_batch=200",
                 "iterations=2", "env.max_steps=50", f"hydra.run.dir={tmp_path}"])
    assert "Started a local Ray instance" in out.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["iterations"] == 2 and summary["env_frames"] == 400  # iterations x frames_per_batch
    scalars = tmp_path / "uvpn" / "scalars"
    share = (scalars / "train" / "collect" / "plan_share.csv").read_text().split()
    assert len(share) == 2 and float(share[1].split(",")[1]) > 0  # batch 2: workers followed plans on the graph
    assert len((scalars / "time" / "collect_s.csv").read_text().split()) == 2
