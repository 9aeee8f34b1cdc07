"""Goal-conditioned gymnasium envs (OGBench's point mazes), datasets in OGBench's layout, learning from them."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from torchrl.envs.utils import check_env_specs

pytest.importorskip("ogbench")

from tests.fuzzing import BYTE_MUTATIONS, mutate_bytes
from uvpn_rl.data import GoalDataset, generate_pointmaze, load_goal_dataset, to_table_actions, write_pointmaze  # noqa: E402
from uvpn_rl.envs.factory import make_env  # noqa: E402
from uvpn_rl.envs.gym_goal import GoalGymEnv, ogbench_env_name  # noqa: E402

MAZE = "pointmaze-medium-navigate-v0"
_ENV: dict = {}  # one env for the fuzz examples


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    """12 episodes of 151 steps by the recipe."""
    out = tmp_path_factory.mktemp("ogdata")
    return write_pointmaze(MAZE, out, seed=0, num_episodes=12, episode_length=151, val=False)


def test_env_specs_tasks_and_actions():
    assert ogbench_env_name(MAZE) == "pointmaze-medium-v0"
    env = GoalGymEnv(MAZE, seed=0)
    check_env_specs(env)
    assert env.num_tasks == 5 and env.max_steps == 1000 and env.step_size == pytest.approx(0.2)
    table = env.action_table
    assert table.shape == (8, 2) and np.allclose(np.linalg.norm(table, axis=-1), 1.0)
    # a benchmark task: the start in task 1's start cell, the goal observation in its goal cell
    np.random.seed(0)
    td = env.reset(task_id=1)
    u = env._env.unwrapped
    assert u.xy_to_ij(td["observation"].double().numpy()) == (1, 1)
    assert u.xy_to_ij(td["goal"].double().numpy()) == (6, 6)
    assert torch.equal(td["position"], td["observation"]) and not td["success"].item()
    # training resets draw from the env's own generator: numpy's global stream is left as it was
    state = np.random.get_state()[1].copy()
    td = env.reset()
    assert np.array_equal(np.random.get_state()[1], state)
    # one move of action 0 (east) is 0.2 to the east, inside the Box
    x0 = td["observation"].clone()
    nxt = env.step(td.set("action", torch.tensor(0)))["next"]
    assert torch.allclose(nxt["observation"] - x0, torch.tensor([0.2, 0.0]), atol=1e-4)
    assert nxt["step_count"].item() == 1 and nxt["reward"].item() == -1.0
    with pytest.raises(ValueError, match="task_id=9"):
        env.reset(task_id=9)
    # continuous actions: the env's Box, clipped (the env itself does not clip)
    cont = make_env({"kind": "gym", "name": MAZE, "action_mode": "continuous", "max_steps": 1000, "num_envs": 1})
    check_env_specs(cont)
    td = cont.reset()
    x0 = td["observation"].clone()
    nxt = cont.step(td.set("action", torch.tensor([5.0, 0.0])))["next"]
    assert torch.allclose(nxt["observation"] - x0, torch.tensor([0.2, 0.0]), atol=1e-4)


def test_env_without_goal_is_refused():
    env = GoalGymEnv("MountainCarContinuous-v0", action_mode="continuous", position_dims=(0, 1))
    with pytest.raises(ValueError, match="gives no goal: its reset info has keys"):
        env.reset()
    with pytest.raises(ValueError, match="env.kind=gym needs env.name"):
        make_env({"kind": "gym"})


def test_recipe_dataset_layout_and_expert(tiny_data):
    with np.load(tiny_data) as f:
        obs, act, term = f["observations"], f["actions"], f["terminals"]
    assert obs.dtype == act.dtype == term.dtype == np.float32
    assert obs.shape == act.shape == (12 * 151, 2) and term.sum() == 12 and term[150] == 1 and term[151] == 0
    assert np.abs(act).max() <= 1.0
    same = term[:-1] == 0
    moves = np.linalg.norm(np.diff(obs, axis=0), axis=-1)[same]
    assert moves.max() <= 0.2 * np.sqrt(2) + 1e-4 and 0.1 < moves.mean() < 0.25
    # the expert makes progress: noisy moves toward the oracle subgoal go mostly forward (net drift per episode)
    drift = [np.linalg.norm(obs[e * 151 + 150] - obs[e * 151]) for e in range(12)]
    assert np.mean(drift) > 5.0  # 150 moves of 0.2 at random would drift ~2.4
    # the same seed writes the same arrays
    again = generate_pointmaze(MAZE, num_episodes=2, episode_length=151, seed=0)
    assert np.array_equal(again["observations"], obs[:302])


def test_dataset_loader_and_refusals(tiny_data, tmp_path):
    env = GoalGymEnv(MAZE)
    td = load_goal_dataset(tiny_data, env)
    assert td.shape == (12 * 150,)  # the last step of an episode has no next observation
    assert td["action"].dtype == torch.int64 and int(td["action"].max()) < 8
    assert torch.equal(td["episode"][:150], torch.zeros(150, dtype=torch.int64))
    assert torch.equal(td["step_count"][:3, 0], torch.tensor([0, 1, 2]))
    assert torch.equal(td["next", "observation"][0], td["observation"][1])
    assert to_table_actions(np.array([[0.9, 0.1], [0.0, -1.0]]), env.action_table).tolist() == [0, 6]
    rb = GoalDataset(tiny_data, env, batch_size=32)
    assert len(rb) == 12 * 150 and rb.sample().shape == (32,) and rb.num_episodes == 12
    with np.load(tiny_data) as f:
        good = {k: f[k] for k in f.files}
    bad_cases = {
        "no key 'terminals'": {k: v for k, v in good.items() if k != "terminals"},
        "'observations' has shape \\[1812, 3\\]": {**good, "observations": np.zeros((1812, 3), np.float32)},
        "'actions' has dtype int64": {**good, "actions": good["actions"].astype(np.int64)},
        "'actions' row 5 .* outside the env's bounds": {**good, "actions": np.where(
            np.arange(1812)[:, None] == 5, 3.0, good["actions"]).astype(np.float32)},
        "'observations' holds non-finite": {**good, "observations": np.where(
            np.arange(1812)[:, None] == 7, np.nan, good["observations"]).astype(np.float32)},
    }
    for msg, arrays in bad_cases.items():
        p = tmp_path / "bad.npz"
        np.savez(p, **arrays)
        with pytest.raises(ValueError, match=msg):
            load_goal_dataset(p, env)


@pytest.mark.slow
def test_learning_from_a_tiny_dataset(tiny_data, tmp_path):
    """Fill, learn, evaluate: no env frame, every transition in the replay, the graph full; V orders the maze;
    a dataset too big for the replay is refused and leaves the memory as it was."""
    from uvpn_rl.trainers.trainer import UVPNTrainer

    cfg = {"env": {"kind": "gym", "name": MAZE, "max_steps": 1000, "num_envs": 1},
           "data": {"path": str(tiny_data), "collect": False, "graph_stride": 3},
           "graph": {"capacity": 300, "r_max": 4.0, "insert_per_iteration": 2000},
           "replay": {"capacity": 2000},
           "algo": {"metric_steps": 150, "value_steps": 150, "uvpn_steps": 30, "inverse_steps": 30, "gred_steps": 0,
                    "final_uvpn_steps": 0},
           "eval": {"num_pairs": 5, "max_steps": 150, "value_pairs": 300,
                    "priorities": ["dijkstra", "uvpn_star"]},
           "iterations": 2, "run_dir": str(tmp_path / "run"), "plots": False, "progress": False,
           "checkpoint_every": 0}
    trainer = UVPNTrainer(cfg)
    summary = trainer.train()
    assert summary["env_frames"] == 0 and summary["data_transitions"] == 12 * 150
    assert len(trainer.parts.memory.replay) == 12 * 150 and trainer.parts.graph.num_vertices == 300
    assert summary["value_pearson_r"] > 0.6, summary["value_pearson_r"]
    assert {f"success_planner_task{k}" for k in range(1, 6)} <= set(summary)
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["data_transitions"] == 1800
    with pytest.raises(ValueError, match="raise replay.capacity to at least 3600"):
        trainer.load_data()
    assert len(trainer.parts.memory.replay) == 1800 and trainer.parts.graph.num_vertices == 300


@pytest.fixture(scope="module")
def dataset_arrays(tiny_data):
    with np.load(tiny_data) as f:
        return {k: f[k][:300].copy() for k in f.files} | {"terminals": np.r_[np.zeros(149), 1, np.zeros(149), 1]
                                                        .astype(np.float32)}


def _huge_header_npz(path, arrays):
    """An npz whose 'observations' header claims 10^12 rows over a few bytes."""
    import io
    import zipfile

    with zipfile.ZipFile(path, "w") as zf:
        for k, v in arrays.items():
            buf = io.BytesIO()
            if k == "observations":
                np.lib.format.write_array_header_1_0(buf, {"descr": "<f4", "fortran_order": False,
                                                           "shape": (10**12, 2)})
                buf.write(v.tobytes()[:64])
            else:
                np.lib.format.write_array(buf, v)
            zf.writestr(f"{k}.npy", buf.getvalue())


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_datasets_load_or_fail_naming_the_file(tmp_path_factory, dataset_arrays, data):
    import io
    import time

    env = _ENV.setdefault("env", GoalGymEnv(MAZE))
    path = tmp_path_factory.mktemp("fuzz") / "data.npz"
    arrays = {k: v.copy() for k, v in dataset_arrays.items()}
    kind = data.draw(st.sampled_from(["truncate", "flip", "splice", "dtype", "shape", "nonfinite", "huge",
                                      "missing", "extra"]))
    key = data.draw(st.sampled_from(sorted(arrays)))
    if kind == "dtype":
        arrays[key] = arrays[key].astype(data.draw(st.sampled_from([np.int64, np.float16, np.bool_, np.uint8])))
    elif kind == "shape":
        arrays[key] = arrays[key].reshape(-1)[: data.draw(st.integers(0, arrays[key].size))]
    elif kind == "nonfinite":
        flat = arrays[key].reshape(-1)
        flat[data.draw(st.integers(0, flat.size - 1))] = data.draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    elif kind == "missing":
        del arrays[key]
    elif kind == "extra":
        arrays["qpos"] = np.zeros((3, 7), np.float64)
    if kind == "huge":
        _huge_header_npz(path, arrays)
    else:
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        raw = buf.getvalue()
        path.write_bytes(mutate_bytes(raw, data, kind) if kind in BYTE_MUTATIONS else raw)
    before = path.read_bytes()
    t0 = time.perf_counter()
    try:
        td = load_goal_dataset(path, env)
    except ValueError as e:
        assert str(path) in str(e), e
    else:
        assert td.numel() >= 1 and torch.isfinite(td["observation"]).all() and int(td["action"].max()) < 8
    assert time.perf_counter() - t0 < 5
    assert path.read_bytes() == before  # a failed load changes nothing on disk



@pytest.mark.slow
def test_online_collection_on_an_ogbench_maze(tmp_path):
    """No dataset: the trainer's own collection (a TorchRL collector over GoalGymEnv) fills the replay and graph."""
    from uvpn_rl.trainers.trainer import UVPNTrainer

    cfg = {"env": {"kind": "gym", "name": MAZE, "max_steps": 1000, "num_envs": 1},
           "collector": {"kind": "single", "frames_per_batch": 1000},
           "graph": {"capacity": 200, "r_max": 4.0},
           "algo": {"metric_steps": 30, "value_steps": 30, "uvpn_steps": 10, "inverse_steps": 10, "gred_steps": 10,
                    "final_uvpn_steps": 0, "final_gred_steps": 0},
           "eval": {"num_pairs": 5, "max_steps": 50, "value_pairs": 100, "priorities": ["dijkstra"]},
           "iterations": 1, "run_dir": str(tmp_path / "run"), "plots": False, "progress": False,
           "checkpoint_every": 0}
    trainer = UVPNTrainer(cfg)
    summary = trainer.train()
    assert summary["env_frames"] == 1000 and "data_transitions" not in summary
    assert len(trainer.parts.memory.replay) == 1000 and trainer.parts.graph.num_vertices == 200
    assert 0.0 <= summary["success_planner"] <= 1.0 and "success_planner_task5" in summary
