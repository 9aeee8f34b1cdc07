"""Bad input fails at start or leaves everything stored as it was (the README's reliability section)."""

import json
import time

import hypothesis.strategies as st
import pytest
import torch
from hypothesis import HealthCheck, given, settings

from tests.fuzzing import BYTE_MUTATIONS, mutate_bytes
from tests.test_trainer import tiny
from uvpn_rl.envs.factory import make_env
from uvpn_rl.trainers import UVPNTrainer, load_config


@pytest.mark.parametrize("over, match", [
    ({"env": {"step_size": 5.0}}, r"only 0 of eval.num_pairs=4 start/goal pairs .*env.step_size=5.0"),
    ({"eval": {"num_pairs": 0}}, r"eval.num_pairs must be >= 1, got 0"),
    ({"threads": -1}, r"threads must be >= 0 .*got -1"),
    ({"collector": {"frames_per_batch": 401}}, r"frames_per_batch=401 .*not a multiple of env.num_envs=4"),
    ({"checkpoint_keep": 0}, r"checkpoint_keep must be >= 1, got 0"),
    ({"graph": {"trajectory_weight": 0.0}}, r"graph.trajectory_weight must be null or a finite number > 0, got 0.0"),
    ({"graph": {"target_distance_power": -0.5}}, r"graph.target_distance_power must be a finite number >= 0, got -0.5"),
    ({"algo": {"latent_p": 0.0}}, r"algo.latent_p must be a finite number > 0, got 0.0"),
    ({"algo": {"final_uvpn_steps": -1}}, r"algo.final_uvpn_steps must be >= 0 or null, got -1"),
    ({"algo": {"final_value_steps": -2}}, r"algo.final_value_steps must be >= 0, got -2"),
    ({"algo": {"final_metric_steps": -3}}, r"algo.final_metric_steps must be >= 0, got -3"),
    ({"algo": {"final_lr": 0.0}}, r"algo.final_lr must be a finite number > 0 or null, got 0.0"),
    ({"algo": {"final_lr_decay": "linear"}},
     r"unknown TrainConfig.algo.final_lr_decay 'linear'; expected one of \['constant', 'cosine'\]"),
    ({"algo": {"pair_fusion": "mid"}}, r"unknown TrainConfig.algo.pair_fusion 'mid'; expected one of \['auto', 'late', "
                                       r"'early'\]"),
    ({"algo": {"pair_fusion": "early", "encoder": "resnet18"}}, r"algo.pair_fusion='early' .* algo.encoder='resnet18'"),
    ({"env": {"kind": "dmc", "domain": "point_mass", "num_envs": 1}, "eval": {"max_steps": 3}},
     r"dm-control pairs need between 5 and 3 env steps"),
])
def test_bad_values_fail_before_training(tmp_path, over, match):
    with pytest.raises(ValueError, match=match):
        UVPNTrainer(tiny(tmp_path, **over))
    assert not (tmp_path / "checkpoints").exists()


def test_non_finite_observations_are_rejected_and_nothing_is_lost(tmp_path):
    trainer = UVPNTrainer(tiny(tmp_path, iterations=1))
    memory, embed = trainer.parts.memory, trainer.parts.nets.metric.embed
    env = make_env(trainer.cfg.env, seed=0)
    batch = env.rollout(10, break_when_any_done=False)  # [4 envs, 10 steps]
    with pytest.warns(UserWarning, match=r"no \('collector', 'traj_ids'\)"):  # a rollout, not a collector's batch
        memory.store(batch, embed)
    before = (len(memory.replay), memory.graph.num_vertices, memory.graph.state_dict()["graph"])
    bad = batch.clone()
    bad["next", "observation"][2, 3, 0] = float("nan")
    nonfinite = r"non-finite values .*\('next', 'observation'\): 1 of 40 rows, first at row 23"
    with pytest.raises(ValueError, match=nonfinite):
        memory.store(bad, embed)
    bad["next", "observation"][2, 3, 0] = float("inf")
    with pytest.raises(ValueError, match="NaN or inf"):
        memory.store(bad, embed)
    assert len(memory.replay) == before[0] and memory.graph.num_vertices == before[1]
    for k, v in memory.graph.state_dict()["graph"].items():
        assert torch.equal(v, before[2][k]), k


def test_planning_on_an_empty_graph_names_the_problem(tmp_path):
    trainer = UVPNTrainer(tiny(tmp_path, iterations=1))
    td = make_env(trainer.cfg.env, seed=0).reset()
    with pytest.raises(RuntimeError, match=r"GraphPlanner: the graph is empty \(0 of 300 vertices\)"):
        trainer.parts.planner()(td)


def test_goal_outside_the_arena_is_rejected():
    env = make_env(load_config({"env": {"num_envs": 2}}).env, seed=0)
    td = env.reset()
    td["goal_position"] = torch.tensor([[-0.8, -0.8], [1.5, 0.0]])
    with pytest.raises(ValueError, match=r"goal position \[1.5, 0.0\] \(batch element 1\) is outside the arena"):
        env.reset(td)


def test_resume_with_a_config_that_reshapes_the_run_is_refused(tmp_path):
    UVPNTrainer(tiny(tmp_path, iterations=2, stop_after=1)).train()
    manifest = (tmp_path / "checkpoints" / "manifest.json").read_text()
    with pytest.raises(ValueError, match=r"planner.low_level: 'inverse' -> 'advantage'"):
        UVPNTrainer(tiny(tmp_path, iterations=2, resume=True, planner={"low_level": "advantage"}))
    assert (tmp_path / "checkpoints" / "manifest.json").read_text() == manifest  # nothing touched
    resumed = UVPNTrainer(tiny(tmp_path, iterations=3, resume=True, eval={"num_pairs": 3}))  # free to change
    assert resumed.counters.iteration == 1


def test_a_key_added_to_the_schema_after_a_checkpoint_counts_as_its_default():
    """A checkpoint written before a config key existed resumes when the key holds its default, and is refused
    when it does not (config_changes compares a missing key against the schema's default)."""
    from uvpn_rl.trainers.trainer import config_changes

    defaults = {"algo": {"near_goal_fraction": 0.0, "lr": 1e-3}}
    saved = {"algo": {"lr": 1e-3}}  # written before near_goal_fraction existed
    assert config_changes(saved, {"algo": {"near_goal_fraction": 0.0, "lr": 1e-3}}, defaults) == []
    assert config_changes(saved, {"algo": {"near_goal_fraction": 0.5, "lr": 1e-3}}, defaults) == [
        "algo.near_goal_fraction: 0.0 -> 0.5"]


class _Payload:  # what a crafted checkpoint would hold: unpickling it runs code (here: it writes a file)
    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_checkpoints_are_data_a_pickled_payload_is_refused_and_old_runs_convert(tmp_path):
    from uvpn_rl.trainers import checkpoint as ckpt

    run = tmp_path / "run"
    UVPNTrainer(tiny(run, iterations=1)).train()
    path = run / "checkpoints" / "000001" / "state.pt"
    state = torch.load(path, weights_only=True)  # plain data: tensors, numbers, strings, containers
    assert isinstance(state["config"]["algo"]["metric_objective"], str)
    # a state.pt swapped for one holding a payload (with the manifest rewritten to match): refused, nothing runs
    marker = tmp_path / "ran"
    legit = ckpt.decode(state)
    torch.save({**state, "extra": _Payload(marker)}, path)
    manifest = run / "checkpoints" / "manifest.json"
    entries = json.loads(manifest.read_text())
    entries["checkpoints"][-1].update(bytes=path.stat().st_size, sha256=ckpt._sha256(path))
    manifest.write_text(json.dumps(entries))
    with pytest.raises(ckpt.UnsafeCheckpointError, match=r"state.pt is refused: it needs the Python global "
                                                         r"io.open, .*python -m uvpn_rl.trainers.convert"):
        UVPNTrainer(tiny(run, iterations=2, resume=True))
    assert not marker.exists()
    # a trusted run of an earlier release (pickled TensorDicts, numpy arrays, enums): converted, then it resumes
    torch.save(legit, path)  # objects, no payload
    entries["checkpoints"][-1].update(bytes=path.stat().st_size, sha256=ckpt._sha256(path))
    manifest.write_text(json.dumps(entries))
    with pytest.raises(ckpt.UnsafeCheckpointError):
        ckpt.load(run)
    assert ckpt.convert(run) == [path]
    resumed = UVPNTrainer(tiny(run, iterations=2, resume=True))
    assert resumed.counters.iteration == 1 and not marker.exists()


@pytest.fixture(scope="module")
def checkpoint_bytes(tmp_path_factory):
    run = tmp_path_factory.mktemp("ckpt")
    trainer = UVPNTrainer(tiny(run, iterations=1, graph={"capacity": 50}, replay={"capacity": 200}))
    return trainer.save(run).read_bytes()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_checkpoint_files_load_or_fail_naming_the_file(tmp_path_factory, checkpoint_bytes, data):
    from uvpn_rl.trainers import checkpoint as ckpt

    raw = mutate_bytes(checkpoint_bytes, data, data.draw(st.sampled_from(BYTE_MUTATIONS)))
    path = tmp_path_factory.mktemp("fuzz") / "state.pt"
    path.write_bytes(raw)
    t0 = time.perf_counter()
    try:
        state = ckpt.load(path)
    except RuntimeError as e:  # UnsafeCheckpointError included
        assert str(path) in str(e) and "\n" not in str(e)
    else:
        assert isinstance(state, dict) and "counters" in state
    assert time.perf_counter() - t0 < 5
    assert path.read_bytes() == raw  # a failed load changes nothing on disk
