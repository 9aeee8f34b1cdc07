"""The scripts of examples/ run (``--quick``) and do what their docstrings say."""

import importlib.util
import sys

from tests.cli import ROOT


def _main(name):
    spec = importlib.util.spec_from_file_location(f"example_{name}", ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # as for a script run directly: dataclasses resolve their annotations there
    spec.loader.exec_module(module)
    return module.main


def test_graph_as_replay_buffer_storage():
    out = _main("graph_replay_buffer")(["--quick"])
    assert out["vertices"] == 300 and out["edges"] > 300  # full at capacity (1600 frames offered), connected
    assert out["mean_target_length"] > 0


def test_graph_planner_in_a_tensordict_sequential_policy():
    out = _main("planner_policy")(["--quick"])
    assert out["vertices"] > 100 and out["expanded_per_step"] > 0
    assert out["success"] >= 0.5  # A* waypoints on a position graph; a greedy move toward each


def test_losses_in_a_plain_optimiser_loop():
    out = _main("train_losses")(["--quick"])
    assert out["loss_advantage_last"] < out["loss_advantage_first"]
    assert out["value_pearson_r"] > 0.5 and out["inverse_accuracy"] > 0.2  # 8 actions: chance is 0.125


def test_a_custom_method_in_one_module(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = _main("custom_method")(["--quick"])
    assert out["losses"] == ["metric", "value", "uvpn"]  # the trainer ran the method's entries, no others
    assert out["success_uvpn_policy"] == out["success_uvpn_policy"]  # evaluated (not NaN)
    assert "success_gred_policy" not in out or out["success_gred_policy"] != out["success_gred_policy"]
    rows = (tmp_path / "outputs/custom_method/uvpn/scalars/train/graph/mean_degree.csv").read_text().splitlines()
    assert rows and float(rows[-1].split(",")[-1]) > 1  # the after_learn callback's metric was logged
