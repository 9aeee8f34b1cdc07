"""Hydra multiruns through the optional plugins: the joblib launcher (the [launchers] extra) runs jobs in
parallel on this machine; the Optuna sweeper (the [optuna] extra) maximises the figure uvpn-train returns."""

import json

import pytest
import yaml

from tests.cli import TINY, train


def _jobs(sweep_dir):
    return sorted(p for p in sweep_dir.iterdir() if (p / "summary.json").exists())


@pytest.mark.slow
def test_joblib_launcher_runs_a_seed_sweep(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher", reason="pip install 'uvpn_rl[launchers]'")
    out = train(["-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={tmp_path}",
                 "seed=0,1", *TINY])
    assert "Joblib.Parallel(n_jobs=2" in out.stdout  # the plugin, not the basic launcher, ran the jobs
    jobs = _jobs(tmp_path)
    assert len(jobs) == 2
    assert {json.loads((j / "config.json").read_text())["seed"] for j in jobs} == {0, 1}
    assert all(json.loads((j / "summary.json").read_text())["env_frames"] == 200 for j in jobs)


@pytest.mark.slow
def test_optuna_sweeper_maximises_the_returned_objective(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="pip install 'uvpn_rl[optuna]'")
    train(["-m", "hydra/sweeper=optuna", "hydra.sweeper.direction=maximize", "hydra.sweeper.n_trials=2",
           "hydra.sweeper.n_jobs=1", "hydra.sweeper.sampler.seed=0", f"hydra.sweep.dir={tmp_path}",
           "objective=value_pearson_r",
           "algo.lr=interval(1e-4,1e-3)", *TINY])
    jobs = _jobs(tmp_path)
    assert len(jobs) == 2
    r = [json.loads((j / "summary.json").read_text())["value_pearson_r"] for j in jobs]
    best = yaml.safe_load((tmp_path / "optimization_results.yaml").read_text())
    assert best["best_value"] == pytest.approx(max(r))  # what main returned: summary[objective]
    lrs = {json.loads((j / "config.json").read_text())["algo"]["lr"] for j in jobs}
    assert len(lrs) == 2 and all(1e-4 <= lr <= 1e-3 for lr in lrs)
    assert best["best_params"]["algo.lr"] in lrs


def test_a_bad_objective_is_named_at_start():
    from uvpn_rl.trainers import load_config

    with pytest.raises(ValueError, match=r"objective='value_pearson'"):
        load_config({"objective": "value_pearson"})
    assert load_config({"objective": None}).objective is None
    assert load_config({"objective": "expanded_per_step_astar"}).objective == "expanded_per_step_astar"
