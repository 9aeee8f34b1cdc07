"""The value-learning comparison (paper 6.7, Fig. 8/9): the baseline losses learn, the scores mean what they say,
and a tiny state-observation run ranks UVPN as the paper does, with every key of the JSON.

Run with ``-s`` to see the figures reached.
"""

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from uvpn_rl.experiments.value_comparison import (VALUE_METHODS, collect_transitions, config_from_args, fit,
                                                  run_value_comparison, score)
from uvpn_rl.graph import EpisodicMemoryGraph
from uvpn_rl.modules import VAE, DistanceValue, LocalMetric, MLPEncoder, ReachabilityNetwork, make_decoder
from uvpn_rl.objectives import NCELoss, Plan2VecLoss, SPTMReachabilityLoss, VAELoss, ValueDistillationLoss


@pytest.fixture(scope="module")
def data():
    return collect_transitions(config_from_args(num_pairs=128), seed=0)


def _transitions(data, n=64):
    i = torch.randint(data.shape[0], (n,))
    return TensorDict({"observation": data["observation"][i], ("next", "observation"): data["next", "observation"][i]},
                      [n])


def _decreases(history, factor=0.8):
    first, last = np.mean(history[:10]), np.mean(history[-10:])
    print(f"loss {first:.3f} -> {last:.3f}")
    assert last < factor * first


def test_vae_loss_decreases(data):
    vae = VAE(MLPEncoder(2, 4, hidden=(64,)), make_decoder("mlp", (2,), 2, hidden=(64,)), latent_dim=2)
    loss = VAELoss(vae, likelihood="gaussian", obs_std=0.1)
    _decreases(fit(loss, lambda: TensorDict(observation=data["observation"][torch.randint(128, (64,))],
                                            batch_size=[64]), 150, 3e-3))
    assert vae.distance(data["observation"][:5], data["observation"][5:10]).shape == (5,)


def test_vae_pixels_decoder_shape():
    dec = make_decoder("conv", (3, 64, 64), 2)
    assert dec(torch.zeros(4, 2)).shape == (4, 3, 64, 64)


def test_sptm_loss_decreases_and_separates(data):
    net = ReachabilityNetwork(MLPEncoder(2, 32, hidden=(64,)), feature_dim=32, hidden=(64,))
    _decreases(fit(SPTMReachabilityLoss(net), lambda: _transitions(data), 200, 3e-3))
    d_pos = net.distance(data["observation"], data["next", "observation"])
    d_neg = net.distance(data["observation"], data["next", "observation"].roll(1, 0))
    assert ((0 <= d_pos) & (d_pos <= 1)).all() and d_pos.mean() < d_neg.mean() - 0.3


def test_nce_loss_decreases(data):
    _decreases(fit(NCELoss(LocalMetric(MLPEncoder(2, 2, hidden=(64,)))), lambda: _transitions(data), 200, 3e-3))


def _line_graph(n=12):
    """A path 0 - 1 - ... - n-1 of unit edges (both directions); vertex i observes (i, 0)."""
    g = EpisodicMemoryGraph(n, max_degree=2, trajectory_degree=0, r_max=0.0)
    x = torch.stack([torch.arange(n).float(), torch.zeros(n)], -1)
    g.bulk_load(TensorDict(observation=x, embedding=x, batch_size=[n]))
    s = torch.arange(n - 1)
    g.add_edges(torch.cat([s, s + 1]), torch.cat([s + 1, s]), 1.0, kind="metric")
    return g, x


def test_plan2vec_bootstraps_path_lengths():
    g, x = _line_graph()
    n = x.shape[0]
    value = DistanceValue(MLPEncoder(2, 2, hidden=(64,)))
    loss = Plan2VecLoss.from_graph(value, g, target_update_interval=20)
    nb = loss.neighbors
    assert sorted(nb[3][nb[3] >= 0].tolist()) == [2, 4] and nb[0][nb[0] >= 0].tolist() == [1]
    idx = torch.arange(n)
    batch = lambda: TensorDict(observation=x, vertex_index=idx, goal=x, goal_index=idx, batch_size=[])  # noqa
    _decreases(fit(loss, batch, 600, 3e-3), 0.5)
    with torch.no_grad():
        v = value.distance(x[:, None].expand(n, n, 2), x[None].expand(n, n, 2))
    truth = (idx[:, None] - idx[None]).abs().float()
    print("plan2vec r", np.corrcoef(v.flatten(), truth.flatten())[0, 1])
    assert np.corrcoef(v.flatten(), truth.flatten())[0, 1] > 0.95


def test_pairwise_distillation_matches_pairs():
    value = DistanceValue(MLPEncoder(2, 3, hidden=(16,)))
    a, b = torch.randn(4, 2), torch.randn(5, 2)
    t = torch.rand(4, 5) * 3
    mask = torch.rand(4, 5) > 0.3
    t_inf = torch.where(mask, t, torch.inf)  # dropped pairs may be unreachable
    pw = ValueDistillationLoss(value, pairwise=True, reduction="none")
    pw.set_keys(mask="mask")
    out = pw(TensorDict(observation=a, goal=b, target_length=t_inf, mask=mask, batch_size=[]))
    flat = ValueDistillationLoss(value, reduction="none")
    ref = flat(TensorDict(observation=a[:, None].expand(4, 5, 2), goal=b[None].expand(4, 5, 2), target_length=t,
                          batch_size=[4, 5]))
    assert torch.allclose(out["loss_value"], torch.where(mask, ref["loss_value"], 0.0), atol=1e-6)
    assert int(out["num_pairs"]) == int(mask.sum())
    with pytest.raises(ValueError, match="target_length"):
        pw(TensorDict(observation=a, goal=b, target_length=t[:3], mask=mask, batch_size=[]))


def test_score_calibration():
    g = np.linspace(0.5, 40, 400)
    local = np.linspace(0.2, 1.9, 50)
    exact = score(3 * g, g, 3 * local, local)  # arbitrary units: scaled back to steps
    assert exact["slope"] == pytest.approx(1.0) and exact["underestimated"] == 0
    assert exact["scale"] == pytest.approx(1 / 3)
    crumpled = score(np.sqrt(g), g, np.sqrt(local), local)  # right locally, too short far away
    assert crumpled["slope"] < 0.5 and crumpled["underestimated"] > 0.8 and crumpled["spearman"] == pytest.approx(1)


@pytest.mark.slow
def test_quick_state_comparison(tmp_path):
    """All six methods on state observations, small budgets: UVPN follows the geodesic, the keys are all there."""
    cfg = config_from_args(obs_kinds=("state",), eval_pairs=400, local_pairs=100, hidden=64, grid=10,
                           state={"steps": 300, "batch": 128, "lr": 3e-3}, metric_restarts=1)
    summary = run_value_comparison(cfg, out_dir=tmp_path, progress=False)
    saved = json.loads((tmp_path / "value_comparison.json").read_text())
    for m in VALUE_METHODS:
        for k in ("pearson_r", "spearman", "slope", "underestimated"):
            assert np.isfinite(saved[f"{k}_{m}_state"]), (k, m)
    print({m: round(summary[f"pearson_r_{m}_state"], 3) for m in VALUE_METHODS}, summary["graph_pearson_r_state"])
    assert summary["pearson_r_uvpn_3d_state"] > 0.9 and summary["pearson_r_uvpn_2d_state"] > 0.9
    assert summary["pearson_r_uvpn_3d_state"] > summary["pearson_r_sptm_state"]
    assert summary["graph_pearson_r_state"] > 0.9 and "wall_time_s" in saved
    assert (tmp_path / "fig8_state.png").stat().st_size > 0 and (tmp_path / "fig9_state.png").stat().st_size > 0


def test_pixel_encoder_choices_and_bad_values():
    assert config_from_args(encoder="keypoints").encoder == "keypoints"
    with pytest.raises(ValueError, match="'bogus'"):
        config_from_args(encoder="bogus")
    assert config_from_args().metric_restarts == 5 and config_from_args(quick=True).metric_restarts == 1
    with pytest.raises(ValueError, match="metric_restarts must be >= 1, got 0"):
        config_from_args(metric_restarts=0)


def test_metric_restarts_keep_the_graph_with_the_longest_paths(data, monkeypatch):
    """Of several local metrics, the graph kept is the one whose shortest paths are longest on average (an edge
    across a wall only shortens them)."""
    from uvpn_rl.experiments import value_comparison as vc

    lengths = iter([2.0, 5.0, 3.0])

    def fake_once(ctx):
        d = torch.full((4, 4), next(lengths))
        d.fill_diagonal_(0.0)
        return {"dist": d, "info": {}}

    monkeypatch.setattr(vc, "_build_graph_once", fake_once)
    ctx = vc.Context(config_from_args(metric_restarts=3), "state", data, torch.zeros(0, 4))
    g = vc._build_graph(ctx)
    assert g["info"]["graph_mean_path"] == 5.0 and g["info"]["metric_restarts"] == 3
