"""The think-act-learn trainer end to end (tiny settings), resume, bad config, and the Hydra app."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from uvpn_rl.trainers import UVPNTrainer, load_config
from uvpn_rl.trainers.checkpoint import CHECKPOINT_DIR, _read_manifest, load as load_checkpoint

ROOT = Path(__file__).resolve().parents[1]
PRIOS = ["bfs", "dijkstra", "greedy", "astar", "uvpn", "uvpn_star"]


def tiny(run_dir, **over):
    cfg = {
        "run_dir": str(run_dir), "iterations": 2, "progress": False, "plots": False, "threads": 1,
        "env": {"num_envs": 4, "max_steps": 50},
        "collector": {"kind": "single", "frames_per_batch": 400},
        "graph": {"capacity": 300},
        "algo": {"hidden": 64, "metric_steps": 20, "value_steps": 20, "uvpn_steps": 10, "inverse_steps": 10,
                 "gred_steps": 5, "gred_paths": 4, "batch_size": 64},
        "eval": {"num_pairs": 4, "value_pairs": 100, "max_steps": 30, "priorities": PRIOS},
    }
    for k, v in over.items():
        if isinstance(v, dict):
            cfg.setdefault(k, {}).update(v)
        else:
            cfg[k] = v
    return cfg


def test_smoke_maze_outputs(tmp_path):
    summary = UVPNTrainer(tiny(tmp_path, plots=True)).train()
    from uvpn_rl.trainers.trainer import SUMMARY_KEYS

    for key in ("value_pearson_r", "value_rel_error", "success_planner", "success_uvpn_policy",
                "success_gred_policy", "success_inverse_only", "graph_size", "env_frames", "wall_time_s"):
        assert key in summary and key in SUMMARY_KEYS
    for p in PRIOS:
        assert f"expanded_per_step_{p}" in summary and f"generated_per_step_{p}" in summary
    assert summary["env_frames"] == 800 and summary["graph_size"] == 300
    assert json.loads((tmp_path / "summary.json").read_text())["env_frames"] == 800
    for f in ("checkpoints/manifest.json", "checkpoints/000002/state.pt", "config.json", "value_vs_geodesic.png",
              "embedding.png", "planning_cost.png", "graph_plan.png"):
        assert (tmp_path / f).exists(), f
    rows = (tmp_path / "uvpn" / "scalars" / "train" / "value" / "loss_value.csv").read_text().strip().splitlines()
    assert len(rows) == 2  # one row per iteration
    assert (tmp_path / "uvpn" / "scalars" / "time" / "collect_s.csv").exists()
    assert (tmp_path / "uvpn" / "scalars" / "eval" / "success_planner.csv").exists()
    assert summary["plan_length_ratio_astar"] == pytest.approx(1.0)  # A* finds Dijkstra's path lengths here
    # eval.heuristic_weights (default [1.25]): UVPN* measured at D + 1.25 V too
    assert {"expanded_per_step_uvpn_star_w1.25", "generated_per_step_uvpn_star_w1.25"} <= set(summary)
    assert summary["plan_length_ratio_uvpn_star_w1.25"] >= 1.0 - 1e-9


def test_a_network_trained_zero_steps_gets_no_success_figure(tmp_path):
    """``algo.gred_steps=0`` (GRED off): the untrained goal policy is not evaluated; its summary key is NaN."""
    summary = UVPNTrainer(tiny(tmp_path, iterations=1, algo={"gred_steps": 0})).train()
    assert math.isnan(summary["success_gred_policy"]) and "steps_gred_policy" not in summary
    assert math.isfinite(summary["success_uvpn_policy"]) and math.isfinite(summary["success_planner"])


def test_smoke_dmc_point_mass(tmp_path):
    cfg = tiny(tmp_path, env={"kind": "dmc", "domain": "point_mass", "task": "easy", "max_steps": 100},
               graph={"capacity": 200}, eval={"num_pairs": 2, "max_steps": 20, "value_pairs": 50},
               algo={"final_uvpn_steps": 7, "final_value_steps": 5, "final_metric_steps": 3,
                     "metric_objective": "contrastive", "final_lr_decay": "cosine", "final_lr": 1e-3})
    trainer = UVPNTrainer(cfg)
    lrs = {"value": [], "uvpn": [], "metric": []}  # the learning rate of every optimiser step
    for name, seen in lrs.items():
        opt = trainer.parts.losses[name].optimizer
        opt.register_step_pre_hook(lambda o, args, kw, seen=seen: seen.append(o.param_groups[0]["lr"]))
    summary = trainer.train()
    assert summary["env_frames"] == 800
    a = cfg["algo"]  # every loss's steps in each of the 2 iterations, and the closing fits' 7 + 5 + 3 in the last only
    per_iteration = sum(a[k] for k in ("metric_steps", "value_steps", "uvpn_steps", "inverse_steps", "gred_steps"))
    # ... and the GRED policy's default closing fit (algo.final_gred_steps null: 5 x gred_steps)
    assert summary["optim_steps"] == 2 * per_iteration + 7 + 5 + 3 + 5 * a["gred_steps"]
    # algo.final_lr_decay=cosine: the last iteration's fit of a loss with a closing fit runs from algo.final_lr
    # down to ~0
    lr, peak = trainer.cfg.algo.lr, 1e-3
    for name, extra in (("value", 5), ("uvpn", 7), ("metric", 3)):
        n = a[f"{name}_steps"] + extra
        assert len(lrs[name]) == a[f"{name}_steps"] + n and set(lrs[name][:-n]) == {lr}
        assert lrs[name][-n:] == pytest.approx([peak * 0.5 * (1 + math.cos(math.pi * k / n)) for k in range(n)])
        assert trainer.parts.losses[name].optimizer.param_groups[0]["lr"] == lr  # set back afterwards
    value_rows = (tmp_path / "uvpn" / "scalars" / "train" / "value" / "loss_value.csv").read_text().split()
    assert len(value_rows) == 2  # the closing value fit is part of the last iteration's value phase
    # the contrastive metric is calibrated after its steps (algo.metric_calibration null: on), logged and saved
    scale = float(trainer.parts.nets.metric.scale)
    rows = (tmp_path / "uvpn" / "scalars" / "train" / "metric" / "scale.csv").read_text().strip().splitlines()
    assert len(rows) == 2 and float(rows[-1].split(",")[1]) == pytest.approx(scale) and scale != 1.0
    with pytest.warns(RuntimeWarning, match=r"closing fit \(algo.final_metric_steps=3, algo.final_value_steps=5, "
                                                 r"algo.final_uvpn_steps=7, algo.final_gred_steps=25\)"):
        resumed = UVPNTrainer({**cfg, "iterations": 3, "resume": True})
    assert float(resumed.parts.nets.metric.scale) == pytest.approx(scale)
    assert np.isfinite(summary["value_pearson_r"])  # against the task's reference (dmc_reference)
    assert "success_planner" in summary and "expanded_per_step_uvpn_star" in summary


def test_resume_continues_counters_and_graph(tmp_path):
    first = UVPNTrainer(tiny(tmp_path, iterations=3, stop_after=1))
    assert first.train() == {"stopped_at": 1}
    graph_before = first.parts.graph.state_dict()["graph"]
    resumed = UVPNTrainer(tiny(tmp_path, iterations=3, resume=True))
    assert resumed.counters.iteration == 1 and resumed.counters.env_frames == 400
    for k, v in resumed.parts.graph.state_dict()["graph"].items():
        assert torch.equal(v, graph_before[k]), k
    assert len(resumed.parts.memory.replay) == 400
    storage = load_checkpoint(tmp_path)["replay"]["_storage"]  # the in-RAM replay: only the rows written are saved
    assert storage["rows"].shape == (400,) and storage["max_size"] == resumed.parts.memory.replay.storage.max_size
    assert resumed.parts.memory.replay.storage._total_shape[0] == 200_000  # and it loads back at its full capacity
    for key in ("observation", ("next", "observation"), "action"):
        assert torch.equal(resumed.parts.memory.replay[:400][key], first.parts.memory.replay[:400][key]), key
    for p0, p1 in zip(first.parts.nets.value.parameters(), resumed.parts.nets.value.parameters()):
        assert torch.equal(p0, p1)
    summary = resumed.train()
    assert summary["iterations"] == 3 and summary["env_frames"] == 1200
    # trajectory edges join consecutive steps of one episode, across the resume too (ids do not restart at 0)
    g = resumed.parts.graph
    src, dst, _, _ = g.edge_list(include_disabled=True, kind="trajectory")
    episode, step = g.vertex_data("episode"), g.vertex_data("step")
    assert len(src) > 0
    assert (episode[src] == episode[dst]).all() and (step[dst] == step[src] + 1).all()
    live = g.live_indices()
    assert episode[live].max() > episode[live].min()


def _same_summary(a: dict, b: dict) -> dict:
    """The keys on which two summaries differ, timings aside (NaN equals NaN)."""
    def same(x, y):
        return x == y or (isinstance(x, float) and isinstance(y, float) and x != x and y != y)
    return {k: (a.get(k), b.get(k)) for k in set(a) | set(b) if k != "wall_time_s" and not same(a.get(k), b.get(k))}


def _newest_checkpoint(run_dir: Path) -> int:
    """The newest iteration the run's checkpoint manifest lists (0: none yet)."""
    return max((e["iteration"] for e in _read_manifest(run_dir / CHECKPOINT_DIR) or []), default=0)


@pytest.mark.slow
def test_sigkill_at_a_random_point_resumes_exactly(tmp_path):
    """SIGKILL at a seeded random moment (mid-iteration or mid-save), resume: the same summary.json as the
    uninterrupted run on every figure but the timings."""
    cfg = tiny(tmp_path / "killed", iterations=4)
    cfg["algo"]["value_steps"] = 150  # slow enough to be killed mid-iteration
    cfg["algo"]["final_value_steps"] = 600  # the last iteration far longer than the others (below)
    cfg["eval"]["priorities"] = ["uvpn_star", "dijkstra"]
    script = ("import json, sys\nfrom uvpn_rl.trainers import UVPNTrainer\n"
              "if __name__ == '__main__':\n    UVPNTrainer(json.loads(sys.argv[1])).train()\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", script, json.dumps(cfg)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    # the kill point in units of this machine's iteration (a fixed 0-2 s sleep let a fast machine finish the whole
    # run first): a seeded random share of the time between the checkpoints of iterations 1 and 2, after the second.
    # Iterations 3 and 4 (with its closing fit) take longer than that together, even when iteration 2's time held a
    # first compile (a fresh clone's cold numba cache), so the kill lands in iteration 3 or 4, or in a save
    saved_at = {}
    deadline = time.time() + 240
    while time.time() < deadline and 2 not in saved_at and proc.poll() is None:
        it = _newest_checkpoint(tmp_path / "killed")
        if it >= 1:
            saved_at.setdefault(1, time.perf_counter())
        if it >= 2:
            saved_at[2] = time.perf_counter()
        time.sleep(0.01)
    assert 2 in saved_at and 1 in saved_at, f"the run did not checkpoint iterations 1 and 2 in time: {saved_at}"
    iteration_s = saved_at[2] - saved_at[1]
    time.sleep(np.random.default_rng(13).uniform(0.0, 1.0) * iteration_s)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = load_checkpoint(tmp_path / "killed")["counters"]["iteration"]
    assert 2 <= done < 4, (done, iteration_s)  # killed before the end
    resumed = UVPNTrainer({**cfg, "resume": True})
    assert resumed.counters.iteration == done
    summary = resumed.train()
    assert summary["iterations"] == 4 and summary["env_frames"] == 4 * 400
    straight = UVPNTrainer({**cfg, "run_dir": str(tmp_path / "straight")}).train()
    assert _same_summary(summary, straight) == {}
    saved = json.loads((tmp_path / "killed" / "summary.json").read_text())
    assert _same_summary(saved, json.loads((tmp_path / "straight" / "summary.json").read_text())) == {}


def test_latent_model_low_level_trains_resumes_and_is_evaluated(tmp_path):
    """``algo.model_steps`` builds and trains the latent model (its steps counted, its policy evaluated), plan
    following uses it (``planner.low_level=model``), a resume restores it; a checkpoint of a run without it does
    not load into a config that has it."""
    cfg = tiny(tmp_path / "model", algo={"model_steps": 15, "final_model_steps": 6}, planner={"low_level": "model"})
    trainer = UVPNTrainer(cfg)
    assert trainer.parts.low_level() is trainer.parts.nets.model and trainer.parts.nets.model.value is \
        trainer.parts.nets.value
    summary = trainer.train()
    a = cfg["algo"]
    per_iteration = sum(a[k] for k in ("metric_steps", "value_steps", "uvpn_steps", "inverse_steps", "gred_steps",
                                       "model_steps"))
    closing = 6 + 5 * (a["uvpn_steps"] + a["gred_steps"])  # the model's 6, the policy heads' defaults (5 x steps)
    assert summary["optim_steps"] == 2 * per_iteration + closing  # the closing fits in the last iteration
    assert math.isfinite(summary["success_model_policy"])
    assert (tmp_path / "model" / "uvpn" / "scalars" / "train" / "model" / "error.csv").exists()
    saved = {k: v.clone() for k, v in trainer.parts.nets.model.delta.state_dict().items()}
    with pytest.warns(RuntimeWarning, match="algo.final_model_steps=6"):  # its closing fit is kept
        resumed = UVPNTrainer({**cfg, "resume": True, "iterations": 3})
    assert all(torch.equal(saved[k], v) for k, v in resumed.parts.nets.model.delta.state_dict().items())
    assert resumed.train()["optim_steps"] == 3 * per_iteration + 2 * closing  # iterations 2 and 3 both closed
    plain = tiny(tmp_path / "plain", iterations=1)
    summary = UVPNTrainer(plain).train()
    assert math.isnan(summary["success_model_policy"])  # no model built: no figure
    with pytest.raises(ValueError, match=r"algo.model_steps: 0 -> 5"):  # the config check at resume ...
        UVPNTrainer(tiny(tmp_path / "plain", iterations=2, resume=True, algo={"model_steps": 5}))
    sd = resumed.state_dict()
    del sd["nets"]["model"]
    with pytest.raises(ValueError, match="the checkpoint has no 'model' network"):  # ... and a state without it
        resumed.load_state_dict(sd)
    with pytest.raises(ValueError, match="planner.low_level='model' follows plans with the latent model, but "
                                         "algo.model_steps=0"):
        load_config({"planner": {"low_level": "model"}})
    with pytest.raises(ValueError, match="algo.value_steps=0 trains no value net"):
        load_config({"planner": {"low_level": "model", "priority": "dijkstra"}, "algo": {"model_steps": 5,
                                                                                        "value_steps": 0}})
    with pytest.raises(ValueError, match="algo.model_steps must be >= 0, got -1"):
        load_config({"algo": {"model_steps": -1}})
    with pytest.raises(ValueError, match="algo.model_space 'latent'; expected one of \\['value', 'metric'\\]"):
        load_config({"algo": {"model_steps": 5, "model_space": "latent"}})


def test_latent_model_in_the_local_metric_steers_plan_following(tmp_path):
    """``algo.model_space=metric``: the latent model predicts in the local metric's embedding (its encoder's raw
    output, whatever the calibration), trains in the loop and steers plan following; V is not needed by it."""
    cfg = tiny(tmp_path / "metric_model", algo={"model_steps": 15, "model_space": "metric"},
               planner={"low_level": "model"})
    trainer = UVPNTrainer(cfg)
    nets = trainer.parts.nets
    assert trainer.parts.low_level() is nets.model and nets.model.value is nets.metric
    assert nets.model.latent_dim == nets.metric.encoder.out_dim
    summary = trainer.train()
    assert math.isfinite(summary["success_planner"]) and math.isfinite(summary["success_model_policy"])
    assert (tmp_path / "metric_model" / "uvpn" / "scalars" / "train" / "model" / "error.csv").exists()
    load_config({"planner": {"low_level": "model", "priority": "dijkstra"},
                 "algo": {"model_steps": 5, "value_steps": 0, "model_space": "metric"}})  # V not needed


def test_bad_config_and_checkpoints(tmp_path):
    with pytest.raises(ValueError, match=r"unknown TrainConfig key 'graph.capacty'"):
        load_config({"graph": {"capacty": 10}})
    with pytest.raises(TypeError, match="TrainConfig.algo.lr must be float, got 'fast'"):
        load_config({"algo": {"lr": "fast"}})
    with pytest.raises(ValueError, match="planner.priority 'dfs'"):
        load_config({"planner": {"priority": "dfs"}})
    with pytest.raises(ValueError, match="needs a value net"):
        load_config({"planner": {"priority": "uvpn"}, "algo": {"value_steps": 0}})
    with pytest.raises(ValueError, match="iterations rules"):  # never silently overwritten by the trainer
        load_config({"collector": {"total_frames": 1000}})
    with pytest.raises(ValueError, match="graph.r_min"):
        load_config({"graph": {"r_min": 2.0, "r_max": 1.0}})
    with pytest.raises(ValueError, match="graph.skip_duplicates=true is a density-writer option"):
        load_config({"graph": {"writer": "novelty", "r_min": 0.1, "skip_duplicates": True}})
    with pytest.raises(FileNotFoundError, match="no checkpoint to resume from"):
        UVPNTrainer(tiny(tmp_path / "empty", resume=True))


def test_corrupt_checkpoint_falls_back_and_failed_save_keeps_the_last(tmp_path, monkeypatch):
    from uvpn_rl.trainers import checkpoint as ckpt

    run = tmp_path / "run"
    trainer = UVPNTrainer(tiny(run))
    first = trainer.save(run)
    trainer.counters.iteration = 1
    newest = trainer.save(run)
    assert newest != first and newest.parent.name == "000001"
    good = newest.read_bytes()
    newest.write_bytes(good[: len(good) // 3])  # truncated newest: warned by name, the previous one is used
    with pytest.warns(RuntimeWarning, match=r"000001/state.pt is unusable .*falling back to .*000000/state.pt"):
        assert UVPNTrainer(tiny(run, resume=True)).counters.iteration == 0
    newest.write_bytes(b"x" * len(good))  # same size, wrong bytes: the hash catches it
    with pytest.warns(RuntimeWarning, match="SHA-256 does not match"):
        assert ckpt.load(run)["counters"]["iteration"] == 0
    first.write_bytes(b"")
    with pytest.raises(RuntimeError, match="no good checkpoint"), pytest.warns(RuntimeWarning):
        ckpt.load(run)
    (run / "checkpoints" / "manifest.json").write_text("{not json")  # a broken manifest: the directories are tried
    newest.write_bytes(good)
    with pytest.warns(RuntimeWarning, match="manifest .* is unreadable"):
        assert ckpt.load(run)["counters"]["iteration"] == 1

    # a save that fails half-way (no space left) never touches the last good checkpoint, and training goes on
    run2 = tmp_path / "run2"
    t2 = UVPNTrainer(tiny(run2, iterations=1))
    t2.save(run2)
    manifest = (run2 / "checkpoints" / "manifest.json").read_text()
    real_save = torch.save

    def full_disk(obj, f, *a, **k):
        f.write(b"partial bytes")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ckpt.torch, "save", full_disk)
    t2.counters.iteration = 5
    with pytest.raises(ckpt.CheckpointSaveError, match=r"000005/state.pt failed .*No space left.*"
                                                       r"000000/state.pt is intact"):
        t2.save(run2)
    assert (run2 / "checkpoints" / "manifest.json").read_text() == manifest
    assert sorted(p.name for p in (run2 / "checkpoints").iterdir()) == ["000000", "manifest.json"]
    assert ckpt.load(run2)["counters"]["iteration"] == 0
    with pytest.warns(RuntimeWarning, match="No space left"):
        t2._save_or_warn()
    assert t2.checkpoint_failures == 1
    monkeypatch.setattr(ckpt.torch, "save", real_save)
    t2._save_or_warn()
    assert ckpt.load(run2)["counters"]["iteration"] == 5


def _compose(overrides):
    from uvpn_rl.trainers.app import compose_config

    return compose_config(overrides)


def _group_options():
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from uvpn_rl.trainers.config import register_configs

    register_configs()
    with initialize_config_module(config_module="uvpn_rl.conf", version_base="1.3"):
        loader = GlobalHydra.instance().config_loader()
        return {g: loader.get_group_options(g) for g in ("env", "collector", "planner", "algo", "logger", "loop")}


OPTIONS = [(g, o) for g, opts in _group_options().items() for o in opts]


@pytest.mark.parametrize("group,option", OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_every_group_option_composes_and_validates(group, option):
    cfg = load_config(_compose([f"{group}={option}"]))
    from uvpn_rl.trainers.config import ALGO_OPTIONS

    picked = {"planner": cfg.planner.priority, "collector": cfg.collector.kind, "logger": cfg.logger.backend}
    if group in picked:
        assert picked[group] == option  # each option is its registry's member of the same name
    if group == "algo":  # each option sets exactly its registry entry over the defaults
        assert {k: getattr(cfg.algo, k) for k in ALGO_OPTIONS[option]} == ALGO_OPTIONS[option]
    if group == "env":
        assert cfg.env.obs_mode == ("pixels" if option.endswith("_pixels") else "state")
    if group == "loop":  # one switch turns the tight think-act-learn loop off
        off = option == "off"
        assert cfg.graph.persistent_pruning != off and (cfg.algo.planner_collect_fraction == 0) == off


def test_street_cities_share_every_street_option():
    # env=street_helsinki copied Manhattan's options, so a change to one city's (algo.latent_dim) could miss the
    # other: it now inherits them, and differs only in the map and the graph capacity its larger sub-area needs
    def flat(d, prefix=""):
        out = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
        return out

    for state, other in (("street_manhattan", "street_helsinki"),
                         ("street_manhattan_pixels", "street_helsinki_pixels")):
        a, b = flat(_compose([f"env={state}"])), flat(_compose([f"env={other}"]))
        assert {k for k in a.keys() | b.keys() if a.get(k) != b.get(k)} == {"env.city", "env.max_views",
                                                                          "graph.capacity"}


from uvpn_rl.trainers.methods import METHODS  # noqa: E402


@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_registered_method_trains_one_iteration(tmp_path, method):
    trainer = UVPNTrainer(tiny(tmp_path, iterations=1, algo={"name": method}, eval={"num_pairs": 2}))
    summary = trainer.train()
    head = trainer.parts.method.collect_head(trainer.parts.nets)
    assert trainer.parts.collect_policy.learned.head is head  # the method's head collects
    steps = sum(e.steps + e.final_steps for e in trainer.parts.losses.values())
    assert summary["optim_steps"] == steps > 0  # every entry of the method ran its steps
    for b, name in trainer.parts.method.evaluated().items():  # every policy whose network trained is reported
        trained = name is None or (name in trainer.parts.losses and trainer.parts.losses[name].steps > 0)
        assert (summary.get(f"success_{b.label}", float("nan")) >= 0) == trained, b


def test_presets_compose_with_the_other_groups_and_the_command_line_wins():
    street = _compose(["env=street_manhattan"])
    assert street["collector"]["frames_per_batch"] == 3200 and street["iterations"] == 16
    # another collector kind keeps the domain's tuned frames; an explicit key wins over the preset
    other = _compose(["env=street_manhattan", "collector=multi_async"])
    assert other["collector"]["kind"] == "multi_async" and other["collector"]["frames_per_batch"] == 3200
    assert _compose(["env=street_manhattan", "collector=multi_async", "collector.frames_per_batch=1600"]
                    )["collector"]["frames_per_batch"] == 1600
    assert _compose(["env=street_manhattan", "graph.r_max=1.5"])["graph"]["r_max"] == 1.5
    # the ablation still turns the loop off over a preset that tunes the failure push
    off = _compose(["env=maze_c_pixels", "loop=off"])
    assert off["algo"]["failure_coef"] == 0.0 and off["graph"]["persistent_pruning"] is False
    # an env option holds env keys only: without its preset it differs from the defaults in env.* alone
    defaults = _compose([])
    for env in _group_options()["env"]:
        bare = _compose([f"env={env}", "~preset"])
        assert {k for k in bare if bare[k] != defaults[k]} <= {"env"}, env


def test_config_choices_name_what_the_losses_accept():
    from uvpn_rl.objectives import GREDLoss, LocalMetricLoss
    from uvpn_rl.trainers.config import GREDRelabel, MetricObjective

    assert MetricObjective.names() == LocalMetricLoss.OBJECTIVES and GREDRelabel.names() == GREDLoss.RELABEL


def test_registries_define_the_groups():
    from uvpn_rl.collectors import CollectorKind
    from uvpn_rl.graph import Priority
    from uvpn_rl.trainers.config import Algo, LoggerBackend

    opts = _group_options()
    from uvpn_rl.trainers.config import ALGO_OPTIONS

    assert opts["planner"] == sorted(Priority.names()) and opts["algo"] == sorted(ALGO_OPTIONS)
    assert set(Algo.names()) <= set(ALGO_OPTIONS)
    assert opts["collector"] == sorted(CollectorKind.names()) and opts["logger"] == sorted(LoggerBackend.names())
    # the defaults of the composed app are the dataclasses' defaults: one source of truth
    from uvpn_rl.trainers import TrainConfig

    assert load_config(_compose([])) == TrainConfig()


def test_hydra_composition_rejects_bad_keys_types_and_options():
    from hydra.errors import ConfigCompositionException

    for bad, msg in ((["env=maze_nope"], "Could not find 'env/maze_nope'"),
                     (["graph.capacty=3"], "capacty"),
                     (["algo.lr=fast"], "lr"),
                     (["planner.priority=dfs"], "dfs")):
        with pytest.raises(ConfigCompositionException, match=msg):
            _compose(bad)


@pytest.mark.slow
def test_hydra_multirun_one_dir_per_job(tmp_path):
    over = ["-m", f"hydra.sweep.dir={tmp_path}", "algo.lr=1e-4,3e-4", "iterations=1", "collector=single",
            "collector.frames_per_batch=200", "env.num_envs=4", "graph.capacity=150", "algo.metric_steps=5",
            "algo.value_steps=5", "algo.uvpn_steps=2", "algo.inverse_steps=2", "algo.gred_steps=2",
            "algo.hidden=32", "eval.num_pairs=2", "eval.value_pairs=20", "eval.max_steps=5",
            "eval.priorities=[dijkstra,uvpn_star]", "plots=false", "progress=false"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), *over], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=300)
    jobs = sorted(p for p in tmp_path.iterdir() if p.is_dir() and (p / "summary.json").exists())
    assert len(jobs) == 2
    lrs = {json.loads((j / "config.json").read_text())["algo"]["lr"] for j in jobs}
    assert lrs == {1e-4, 3e-4}


def _tiny_pixels(run_dir, **over):
    cfg = tiny(run_dir, env={"obs_mode": "pixels", "image_size": 32}, graph={"capacity": 150},
               algo={"batch_size": 16, "metric_steps": 5, "value_steps": 5, "uvpn_steps": 3, "inverse_steps": 3,
                     "gred_steps": 2, "gred_paths": 2},
               eval={"num_pairs": 2, "value_pairs": 20, "max_steps": 5, "priorities": ["dijkstra", "uvpn_star"]})
    for k, v in over.items():
        cfg[k] = {**cfg.get(k, {}), **v} if isinstance(v, dict) else v
    return cfg


def test_metric_ensemble_and_shortcut_filter_run_end_to_end(tmp_path):
    """algo.metric_ensemble (K metrics, the graph's embedding K times as wide, the collectors' mirror too) and
    graph.shortcut_jaccard (the filter after every rebuild) train, evaluate and resume."""
    from uvpn_rl.modules import EnsembleEncoder

    ev = {"num_pairs": 2, "value_pairs": 50, "priorities": ["dijkstra"]}
    algo = {"metric_ensemble": 2, "metric_dim": 8, "gred_steps": 0}
    trainer = UVPNTrainer(tiny(tmp_path, iterations=1, algo=algo, graph={"shortcut_jaccard": 0.2}, eval=ev))
    metric = trainer.parts.nets.metric
    assert isinstance(metric.encoder, EnsembleEncoder) and metric.num_members == 2
    summary = trainer.train()
    graph = trainer.parts.graph
    assert graph.vertex_data(graph.embedding_key).shape[-1] == 16 and graph.shortcut_jaccard == 0.2
    assert graph.shortcuts_filtered > 0 and math.isfinite(summary["value_pearson_r"])
    rows = (tmp_path / "uvpn" / "scalars" / "train" / "graph" / "shortcuts_filtered.csv").read_text().split()
    assert rows == [f"1,{float(graph.shortcuts_filtered)}"]
    resumed = UVPNTrainer(tiny(tmp_path, iterations=2, resume=True, algo=algo, graph={"shortcut_jaccard": 0.2},
                               eval=ev))
    assert resumed.train()["env_frames"] == 800
    with pytest.raises(ValueError, match="metric_ensemble: 2 -> 1"):
        UVPNTrainer(tiny(tmp_path, iterations=3, resume=True, algo={**algo, "metric_ensemble": 1},
                         graph={"shortcut_jaccard": 0.2}, eval=ev))


def test_smoke_maze_pixels_defaults_memmap_replay_by_reference(tmp_path):
    from torchrl.data import LazyMemmapStorage

    from uvpn_rl.modules import ConvEncoder

    trainer = UVPNTrainer(_tiny_pixels(tmp_path, iterations=2, stop_after=1))  # no encoder given: conv for pixels
    assert trainer.parts.spec.obs_key == "pixels" and trainer.parts.spec.obs_shape == (3, 32, 32)
    assert isinstance(trainer.parts.nets.value.encoder, ConvEncoder)
    memory = trainer.parts.memory
    assert isinstance(memory.replay.storage, LazyMemmapStorage) and memory.replay_by_reference
    assert trainer.train() == {"stopped_at": 1}
    assert (tmp_path / "replay" / "transitions" / "pixels.memmap").exists()
    sd = load_checkpoint(tmp_path)
    assert set(sd["replay"]) >= {"memmap_dir", "length", "writer"} and sd["replay"]["length"] == 400
    assert not any(isinstance(v, torch.Tensor) and v.numel() > 1000 for v in sd["replay"].values())
    frames = memory.replay[:400]["pixels"].clone()
    resumed = UVPNTrainer(_tiny_pixels(tmp_path, iterations=2, resume=True))
    assert len(resumed.parts.memory.replay) == 400  # mapped back from the run's files
    assert torch.equal(resumed.parts.memory.replay[:400]["pixels"], frames)
    summary = resumed.train()
    assert summary["env_frames"] == 800 and summary["graph_size"] == 150
    assert resumed.parts.graph.vertex_data("pixels").dtype == torch.uint8
    assert "value_pearson_r" in summary and "expanded_per_step_uvpn_star" in summary


@pytest.mark.slow
def test_memmap_replay_resumes_exactly_from_a_checkpoint_older_than_its_files(tmp_path):
    """The newest checkpoint corrupt (skipped, with a warning): the run resumes from the one before, whose replay
    length is shorter than the memory-mapped files' (their metadata is the newest save's). The replay counts only the
    checkpoint's rows, so the run goes on as the uninterrupted one, not sampling rows that were never written."""
    cfg = tiny(tmp_path / "killed", iterations=3, replay={"storage": "memmap"})
    assert UVPNTrainer({**cfg, "stop_after": 2}).train() == {"stopped_at": 2}
    newest = tmp_path / "killed" / "checkpoints" / "000002" / "state.pt"
    newest.write_bytes(newest.read_bytes()[:1000])  # truncated
    with pytest.warns(RuntimeWarning, match="000002"):
        resumed = UVPNTrainer({**cfg, "resume": True})
    replay = resumed.parts.memory.replay
    assert resumed.counters.iteration == 1 and len(replay) == 400 and replay.writer.state_dict()["_cursor"] == 400
    summary = resumed.train()
    assert len(replay) == 1200
    straight = UVPNTrainer({**cfg, "run_dir": str(tmp_path / "straight")}).train()
    assert _same_summary(summary, straight) == {}


def test_encoder_follows_the_observation_kind_and_bad_choices_name_the_key(tmp_path):
    from uvpn_rl.envs.factory import EnvConfig
    from uvpn_rl.modules import MLPEncoder
    from uvpn_rl.trainers import make_env_spec, make_networks
    from uvpn_rl.trainers.config import AlgoConfig

    state = make_env_spec(EnvConfig(num_envs=1))
    pixels = make_env_spec(EnvConfig(num_envs=1, obs_mode="pixels", image_size=32))
    assert isinstance(make_networks(AlgoConfig(hidden=8), state).value.encoder, MLPEncoder)
    assert make_networks(AlgoConfig(), pixels).value.encoder.downsample == 2
    from uvpn_rl.modules import KeypointEncoder, PairEncoder  # algo.encoder=keypoints: V and the metric on keypoints,

    kp = make_networks(AlgoConfig(encoder="keypoints"), pixels)  # the two-input heads fused early (auto)
    assert isinstance(kp.value.encoder, KeypointEncoder) and isinstance(kp.metric.encoder, KeypointEncoder)
    assert isinstance(kp.advantage.encoder, PairEncoder) and kp.advantage.fusion == "early"
    late = make_networks(AlgoConfig(encoder="keypoints", pair_fusion="late"), pixels)
    assert isinstance(late.inverse.encoder, KeypointEncoder) and late.inverse.fusion == "late"
    with pytest.raises(ValueError, match="algo.encoder='mlp' needs flat"):
        make_networks(AlgoConfig(encoder="mlp"), pixels)
    with pytest.raises(ValueError, match="algo.encoder='conv' needs images"):
        make_networks(AlgoConfig(encoder="conv"), state)
    with pytest.raises(ValueError, match="unknown TrainConfig.algo.encoder 'vit'"):
        load_config({"algo": {"encoder": "vit"}})
    with pytest.raises(ValueError, match="unknown TrainConfig.replay.storage 'disk'"):
        load_config({"replay": {"storage": "disk"}})
    with pytest.raises(ValueError, match="algo.value_batch_size must be >= 1 or null, got 0"):
        load_config({"algo": {"value_batch_size": 0}})


def test_uvpn_paper_option_holds_the_paper_settings():
    cfg = load_config(_compose(["algo=uvpn_paper"]))
    a = cfg.algo
    assert (a.name, a.lr, a.value_batch_size, a.metric_batch_size, a.batch_size) == ("uvpn", 3e-5, 16, 16, 256)
    assert a.awr_coef > 0 and a.encoder == "auto"  # AWR weights normalised to max 1 inside UVPNLoss
    from uvpn_rl.trainers import TrainConfig

    default = TrainConfig().algo
    assert all(getattr(a, k) == getattr(default, k) for k in ("metric_steps", "value_steps", "hidden"))


@pytest.mark.parametrize("kind", ["single", pytest.param("multi_sync", marks=pytest.mark.slow)])
def test_planner_driven_collection_reports_back(tmp_path, kind):
    # every episode follows plans on the workers' snapshot of the graph; their failures come back by vertex id
    trainer = UVPNTrainer(tiny(tmp_path, iterations=3, collector={"kind": kind}, threads=2,
                               algo={"planner_collect_fraction": 1.0}))
    threads, learn = [], trainer.learn
    trainer.learn = lambda batch: threads.append(torch.get_num_threads()) or learn(batch)
    summary = trainer.train()
    assert summary["env_frames"] == 1200
    assert threads == [2, 2, 2]  # `threads` holds beside TorchRL's workers (which set this process to cores - 2)
    rows = {}
    for name in ("reports_failed", "pruned_edges", "blocked_pairs"):
        f = tmp_path / "uvpn" / "scalars" / "train" / "graph" / f"{name}.csv"
        rows[name] = [float(r.split(",")[1]) for r in f.read_text().strip().splitlines()]
    share = (tmp_path / "uvpn" / "scalars" / "train" / "collect" / "plan_share.csv").read_text().strip().splitlines()
    assert [float(r.split(",")[1]) for r in share][1:] == [1.0, 1.0]  # the first batch: no graph yet
    assert sum(rows["reports_failed"]) > 0 and rows["blocked_pairs"][-1] > 0
    assert trainer.parts.graph.num_blocked_pairs == rows["blocked_pairs"][-1]
    with pytest.raises(ValueError, match="planner_collect_fraction"):
        load_config({"algo": {"planner_collect_fraction": 1.5}})



@pytest.mark.parametrize("kind", ["multi_sync", pytest.param("ray", marks=pytest.mark.ray)])
@pytest.mark.slow
def test_dead_collector_worker_fails_loudly_and_keeps_the_checkpoint(tmp_path, kind):
    """A worker killed from outside mid-run: an error naming it within 60 s, no hang, the checkpoint intact."""
    from uvpn_rl.collectors import CollectorWorkerError

    if kind == "ray":
        pytest.importorskip("ray", reason="ray is not installed (optional extra uvpn_rl[distributed])")
    cfg = tiny(tmp_path, iterations=3)
    cfg["collector"].update(kind=kind, num_workers=2)
    trainer = UVPNTrainer(cfg)
    made, learn = [], trainer.learn
    build = trainer._collector

    def collector():
        made.append(build())
        return made[-1]

    def learn_then_kill(batch):
        out = learn(batch)
        if trainer.counters.iteration == 1:  # the second learn phase: kill worker 1 before the next batch
            if kind == "ray":
                import ray

                ray.kill(made[0].remote_collectors[1])
            else:
                os.kill(made[0].procs[1].pid, signal.SIGKILL)
        return out

    trainer._collector, trainer.learn = collector, learn_then_kill
    t0 = time.time()
    # the pid is gone when torchrl's own watchdog saw the death first and closed the process objects
    with pytest.raises(CollectorWorkerError, match="Ray worker 1" if kind == "ray" else r"worker 1( \(pid \d+\))?: "
                                                                                        r"killed by signal 9"):
        trainer.train()
    assert time.time() - t0 < 60 + 30  # the first iterations and worker start-up included
    assert load_checkpoint(tmp_path)["counters"]["iteration"] == 2  # the last good checkpoint is intact
    if kind != "ray":
        assert not any(p.is_alive() for p in made[0].procs if not p._closed)  # the other worker is shut down


def test_command_line_errors_are_one_line_naming_the_key_and_the_choices():
    from uvpn_rl.trainers.app import check_command_line

    cases = {"iteratons=1": "unknown key 'iteratons'; did you mean 'iterations'?",
             "algo.lrr=3": "unknown key 'algo.lrr'; did you mean 'algo.lr'? Keys of algo",
             "env=maze_x": "unknown env option 'maze_x'; env options, closest first: ['maze_c'",
             "graph.capacity=0": "graph.capacity must be >= 1, got 0",
             "algo.lr=fast": "algo.lr: Value 'fast'",
             "graph.writer=dense": "graph.writer: Invalid value 'dense'",
             "algo.name=foo": "unknown algo.name 'foo'; registered methods"}
    for arg, msg in cases.items():
        got = check_command_line([arg])
        assert got is not None and got.startswith(msg) and "\n" not in got, (arg, got)
    assert check_command_line(["env=street_manhattan", "collector=single", "hydra.run.dir=x"]) is None


def test_command_line_error_exits_2_without_a_traceback_or_files(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "uvpn_rl.trainers.app", "graph.capacity=0"], cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip() == "uvpn-train: graph.capacity must be >= 1, got 0"
    assert not (tmp_path / "outputs").exists()


def test_run_dir_on_the_command_line_holds_every_file(tmp_path):
    from tests.cli import TINY, train

    train([*TINY, f"run_dir={tmp_path / 'run'}"], cwd=tmp_path)
    assert (tmp_path / "run" / "summary.json").exists() and not (tmp_path / "outputs").exists()


def _non_timing(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "wall_time_s" and not k.startswith("time/") and "time" not in k}


def _train_scalars(run_dir: Path) -> dict:
    root = run_dir / "uvpn" / "scalars" / "train"
    return {str(f.relative_to(root)): [r.split(",")[1] for r in f.read_text().split()] for f in root.rglob("*.csv")}


@pytest.mark.slow
def test_two_multi_sync_runs_of_one_seed_are_identical(tmp_path):
    """Two runs of one seed with the multi-process collector, on two learner threads: the same summary.json (timings
    aside), the same per-iteration training figures and the same graph. The UVPN and GRED losses gather repeated
    rows (relabelled goals) whose backward, as advanced indexing, added the gradients with parallel atomic adds (>= 2
    threads, >= 32768 elements: the batch of 256 here) in no fixed order; and the workers draw trajectory ids from a
    shared counter in the order their episodes end."""
    runs = []
    for name in ("a", "b"):
        cfg = tiny(tmp_path / name, threads=2, collector={"kind": "multi_sync", "num_workers": 2},
                   algo={"batch_size": 256, "uvpn_steps": 20, "gred_paths": 16})
        cfg["eval"]["priorities"] = ["uvpn_star"]
        trainer = UVPNTrainer(cfg)
        trainer.train()
        graph = trainer.parts.graph.state_dict()
        runs.append((json.loads((tmp_path / name / "summary.json").read_text()), _train_scalars(tmp_path / name),
                     {**graph["graph"], "records": graph["graph_records"]}))
    (sa, ta, ga), (sb, tb, gb) = runs
    assert _same_summary(_non_timing(sa), _non_timing(sb)) == {}
    assert ta == tb and "uvpn/loss_advantage.csv" in ta
    assert ga.keys() == gb.keys() and "episode" in ga  # the trajectory ids too
    assert [k for k in ga if not torch.equal(ga[k], gb[k])] == []


def test_a_methods_own_keys_are_checked_by_the_method():
    from dataclasses import dataclass

    from uvpn_rl.trainers.methods import UVPN, get_method

    with pytest.raises(ValueError, match=r"algo.options \['beta2'\]: method 'uvpn' takes no options"):
        get_method(load_config({"algo": {"options": {"beta2": 1}}}).algo)

    class WithKeys(UVPN):
        @dataclass
        class Config:
            horizon: int = 3

    cfg = load_config(_compose(["+algo.options.horizon=5"]))
    assert WithKeys(cfg.algo).options.horizon == 5
    with pytest.raises(ValueError, match="horizn"):
        WithKeys(load_config({"algo": {"options": {"horizn": 5}}}).algo)
