"""scripts/seeds.py (a config over seeds, the mean and spread of every summary figure), scripts/refit_head.py and
scripts/diagnose_heuristic.py."""

import importlib.util
import json
import math

import pytest

from tests.cli import ROOT, TINY

def _script(name):
    spec = importlib.util.spec_from_file_location(f"{name}_script", ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _seeds():
    return _script("seeds")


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


@pytest.mark.slow
def test_refit_head_fits_a_policy_head_and_v_again_on_a_finished_run(tmp_path):
    """scripts/refit_head.py: a head refit with a changed loss option is scored, the run directory is untouched."""
    from tests.cli import train

    run = tmp_path / "run"
    train([*TINY, f"hydra.run.dir={run}", f"run_dir={run}"])
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    refit = _script("refit_head")
    out = refit.main(["--run-dir", str(run), "--head", "uvpn", "--steps", "3", "--set", "stay_cost=2.5",
                      "--out", str(tmp_path / "refits.jsonl")])
    assert 0.0 <= out["success"] <= 1.0 and out["set"] == {"stay_cost": 2.5} and "train/uvpn/loss_advantage" in out
    v = refit.main(["--run-dir", str(run), "--head", "value", "--steps", "3", "--keep", "--decay", "cosine",
                    "--weights", "1", "1.5"])
    assert {"expanded_per_step_w1", "plan_length_ratio_w1.5", "value_pearson_r"} <= set(v)
    assert len((tmp_path / "refits.jsonl").read_text().splitlines()) == 1
    h = _script("diagnose_heuristic").main(["--run-dir", str(run), "--weights", "1", "1.25", "--embedding-fit", "4:1",
                                            "--fit-steps", "5", "--vertex-pairs", "20"])
    assert h["expanded_per_step_exact"] <= h["expanded_per_step_dijkstra"] and h["plan_length_ratio_exact"] == 1.0
    assert {"expanded_per_step_value_vertex_w1.25", "plan_length_ratio_value_observation_w1", "value_error_std_2_5",
            "expanded_per_step_geodesic", "expanded_per_step_exact_rel0.02", "error_std_embedding_d4_p1"} <= set(h)
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()} == before
    with pytest.raises(SystemExit, match="UVPNLoss has no attribute 'nope'"):
        refit.main(["--run-dir", str(run), "--head", "uvpn", "--steps", "2", "--set", "nope=1"])
