"""scripts/seeds.py: a config over seeds, the mean and spread of every summary figure."""

import importlib.util
import json
import math

import pytest

from tests.cli import ROOT, TINY

def _seeds():
    spec = importlib.util.spec_from_file_location("seeds_script", ROOT / "scripts" / "seeds.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_aggregate_means_and_population_std_ignoring_nan():
    agg = _seeds().aggregate({0: {"a": 1.0, "b": float("nan"), "flag": True, "name": "x"}, 1: {"a": 3.0, "b": 2.0}})
    assert agg["a_mean"] == 2.0 and agg["a_std"] == 1.0 and agg["b_mean"] == 2.0 and agg["b_std"] == 0.0
    assert "flag_mean" not in agg and "name_mean" not in agg


@pytest.mark.slow
def test_seeds_script_runs_each_seed_and_writes_the_spread(tmp_path):
    res = _seeds().main(["--seeds", "3", "--out", str(tmp_path), "--", *TINY])  # the means: test_aggregate_...
    assert res["seeds_done"] == [3] and not res["failed"]
    run = json.loads((tmp_path / "seed_3" / "summary.json").read_text())
    assert math.isclose(res["value_pearson_r_mean"], run["value_pearson_r"]) and res["value_pearson_r_std"] == 0
    assert json.loads((tmp_path / "seeds.json").read_text())["env_frames_mean"] == 200
    assert "| `value_pearson_r` |" in (tmp_path / "seeds.md").read_text()
    assert res["matmul_gflops_before"] > 0
