"""uvpn_rl.objectives: each loss learns its target on a grid world with a wall; keys, gradients, bad input.

Run with ``-s`` to see the figures reached (Pearson r, accuracies, success rates).
"""

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.objectives import SoftUpdate

from tests.gridworld import GridWorld
from uvpn_rl.modules import (AdvantageHead, DistanceValue, EnsembleEncoder, GoalPolicy, InverseModel, LatentModel,
                             LocalMetric, MLPEncoder)
from uvpn_rl.objectives import (
    GREDLoss,
    InverseModelLoss,
    LatentModelLoss,
    LocalMetricLoss,
    UVPNLoss,
    ValueDistillationLoss,
    relabel_goals,
)


@pytest.fixture(scope="module")
def gw():
    return GridWorld()  # 9x9, wall in column 4 over rows 0-6: 74 free cells, path lengths up to 22


def transitions(gw, n, g, drop_blocked=False):
    s, a, s2 = gw.random_transitions(n, g)
    if drop_blocked:
        keep = s2 != s
        s, a, s2 = s[keep], a[keep], s2[keep]
    return TensorDict({"observation": gw.obs(s), "action": a, "next": {"observation": gw.obs(s2)}}, [len(s)])


def all_pairs(gw, min_dist=1):
    S, G = torch.meshgrid(torch.arange(gw.N), torch.arange(gw.N), indexing="ij")
    S, G = S.reshape(-1), G.reshape(-1)
    keep = gw.dist_t[S, G] >= min_dist
    return S[keep], G[keep]


class CellIndex(nn.Module):
    """Recovers the cell index from a one-hot (row, col) observation."""

    def __init__(self, gw):
        super().__init__()
        self.register_buffer("table", torch.as_tensor(gw.index))
        self.H = gw.H

    def forward(self, x):
        return self.table[x[..., : self.H].argmax(-1), x[..., self.H:].argmax(-1)].unsqueeze(-1).float()


class OracleValue(DistanceValue):
    """V fixed to the true (BFS) path length."""

    def __init__(self, gw):
        super().__init__(CellIndex(gw))
        self.register_buffer("D", gw.dist_t)

    def distance_from_embeddings(self, a, b):
        return self.D[a[..., 0].long(), b[..., 0].long()]


def path_batch(gw, n, g, max_len=24):
    s, t = torch.randint(gw.N, (n,), generator=g), torch.randint(gw.N, (n,), generator=g)
    keep = s != t
    s, t = s[keep], t[keep]
    P = torch.zeros(len(s), max_len, dtype=torch.long)
    M = torch.zeros(len(s), max_len, dtype=torch.bool)
    for i, (a, b) in enumerate(zip(s.tolist(), t.tolist())):
        p = gw.shortest_path(a, b)
        P[i, : len(p)] = torch.tensor(p)
        M[i, : len(p)] = True
    return TensorDict(path_observations=gw.obs(P), path_mask=M, batch_size=[len(s)])


# ------------------------------------------------------------------------------------------------ learning
def test_value_distillation_reaches_r099_on_held_out_pairs(gw):
    g = torch.Generator().manual_seed(0)
    S, G = all_pairs(gw, min_dist=0)
    perm = torch.randperm(len(S), generator=g)
    n_train = int(0.7 * len(S))
    tr, te = perm[:n_train], perm[n_train:]  # held-out (o, g) pairs never seen in training
    v = DistanceValue(MLPEncoder(gw.obs_dim, 16, hidden=(128, 128)))
    loss = ValueDistillationLoss(v)
    opt = torch.optim.Adam(loss.parameters(), 3e-3)
    for _ in range(400):
        i = tr[torch.randint(n_train, (256,), generator=g)]
        td = TensorDict(observation=gw.obs(S[i]), goal=gw.obs(G[i]), target_length=gw.dist_t[S[i], G[i]],
                        batch_size=[256])
        out = loss(td)
        opt.zero_grad()
        out["loss_value"].backward()
        opt.step()
    with torch.no_grad():
        res = loss(TensorDict(observation=gw.obs(S[te]), goal=gw.obs(G[te]), target_length=gw.dist_t[S[te], G[te]],
                              batch_size=[len(te)]))
    print(f"\n[distillation] held-out pairs {len(te)}: pearson r = {res['pearson_r']:.4f}, "
          f"MAE = {res['mae']:.3f} steps")
    assert res["pearson_r"] >= 0.99


def test_l1_value_fits_grid_shortest_paths_that_l2_cannot():
    """On an open 4-connected grid the shortest path is the L1 distance: a 2-D L1 value (``p=1``, what
    ``algo.latent_p`` sets) fits it, a 2-D L2 value cannot (diagonal pairs are sqrt(2) too short)."""
    grid = GridWorld(wall_rows=0)  # 9 x 9, no wall
    S, G = all_pairs(grid, min_dist=0)
    mae = {}
    for p in (1.0, 2.0):
        g = torch.Generator().manual_seed(0)
        torch.manual_seed(0)
        loss = ValueDistillationLoss(DistanceValue(MLPEncoder(grid.obs_dim, 2, hidden=(64, 64)), p=p))
        opt = torch.optim.Adam(loss.parameters(), 3e-3)
        for _ in range(600):
            i = torch.randint(len(S), (256,), generator=g)
            out = loss(TensorDict(observation=grid.obs(S[i]), goal=grid.obs(G[i]),
                                  target_length=grid.dist_t[S[i], G[i]],
                                  batch_size=[256]))
            opt.zero_grad()
            out["loss_value"].backward()
            opt.step()
        with torch.no_grad():
            mae[p] = float(loss(TensorDict(observation=grid.obs(S), goal=grid.obs(G), target_length=grid.dist_t[S, G],
                                           batch_size=[len(S)]))["mae"])
    print(f"\n[distillation, open grid, 2-D value] MAE: L1 {mae[1.0]:.3f}, L2 {mae[2.0]:.3f} moves")
    assert mae[1.0] < 0.3 and mae[1.0] < 0.5 * mae[2.0]


def test_value_distillation_discounted_target_and_local_mask(gw):
    v = DistanceValue(MLPEncoder(gw.obs_dim, 8, hidden=(32,)))
    loss = ValueDistillationLoss(v, target="discounted", gamma=0.9, min_target_length=2.0)
    length = torch.tensor([1.0, 3.0, 5.0])
    td = TensorDict(observation=gw.obs(torch.tensor([0, 1, 2])), goal=gw.obs(torch.tensor([3, 4, 5])),
                    target_length=length, target_hops=torch.tensor([1, 3, 5]), batch_size=[3])
    torch.testing.assert_close(loss.regression_target(td), (1 - 0.9 ** length) / 0.1)
    out = loss(td)
    assert out["num_pairs"].item() == 2  # the local pair (length 1 <= 2) is masked out
    v_pred = v.distance(td["observation"], td["goal"]).detach()
    torch.testing.assert_close(out["loss_value"], ((v_pred - (1 - 0.9 ** length) / 0.1).abs())[1:].mean())
    loss.set_keys(mask="keep")
    td["keep"] = torch.tensor([True, True, False])
    assert loss(td)["num_pairs"].item() == 1


def test_advantage_argmax_with_true_distance(gw):
    """V fixed to the true distance: argmax_a A*(a|s,g) is an optimal action (with the step-cost floor)."""
    S, G = all_pairs(gw)
    figures = {}
    for min_step_cost in (0.0, 1.0):
        loss = UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(8,)), OracleValue(gw),
                        min_step_cost=min_step_cost)
        A = torch.stack([loss.advantage_target(gw.obs(S), gw.obs(gw.next_t[S, a]), gw.obs(G)) for a in range(4)], -1)
        assert (A <= 1e-6).all()  # distance sign convention: A* <= 0, 0 on a geodesic
        figures[min_step_cost] = gw.optimal[S, G, A.argmax(-1)].float().mean().item()
    print(f"\n[advantage, true V] argmax optimal: {figures[1.0]:.3f} (min_step_cost=1), "
          f"{figures[0.0]:.3f} (paper form: blocked moves tie with optimal ones)")
    assert figures[1.0] >= 0.95


def test_stay_cost_sets_the_target_of_moves_that_left_the_observation_unchanged(gw):
    """``stay_cost``: every blocked move (o' == o) gets the target -stay_cost whatever the goal; every other move
    keeps Eq. 3's; with a few goals per transition the same holds row by row."""
    S, G = all_pairs(gw)
    a = torch.arange(len(S)) % 4
    S2 = gw.next_t[S, a]
    stay = S2 == S
    assert stay.any() and (~stay).any()
    plain = UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(8,)), OracleValue(gw), min_step_cost=1.0)
    costly = UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(8,)), OracleValue(gw), min_step_cost=1.0,
                      stay_cost=5.0)
    ref = plain.advantage_target(gw.obs(S), gw.obs(S2), gw.obs(G))
    got = costly.advantage_target(gw.obs(S), gw.obs(S2), gw.obs(G))
    assert (got[stay] == -5.0).all() and torch.equal(got[~stay], ref[~stay])
    assert (ref[stay] == -1.0).all()  # Eq. 3 with the step-cost floor: a blocked move costs one step only
    # with the oracle V the best move of every (s, g) still has A* = 0, so the argmax stays optimal
    A = torch.stack([costly.advantage_target(gw.obs(S), gw.obs(gw.next_t[S, b]), gw.obs(G)) for b in range(4)], -1)
    assert gw.optimal[S, G, A.argmax(-1)].float().mean().item() == 1.0
    # K goals per transition (relabelled from the batch): a blocked transition's K targets are all -stay_cost
    n = 64
    td = TensorDict({"observation": gw.obs(S[:n]), "action": a[:n], ("next", "observation"): gw.obs(S2[:n])},
                    batch_size=[n])
    multi = UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(8,)), OracleValue(gw), min_step_cost=1.0,
                     stay_cost=5.0, relabel_goals=True, goals_per_transition=3)
    obs, _, nxt, goal, rows = multi._inputs(td)
    t = multi.advantage_target(obs, nxt, goal, rows).view(n, 3)
    assert (t[stay[:n]] == -5.0).all() and (t[~stay[:n]] > -5.0).all()
    with pytest.raises(ValueError, match="stay_cost must be > 0 or None, got 0"):
        UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(8,)), OracleValue(gw), stay_cost=0)
    with pytest.raises(ValueError, match="goals_per_transition=2 draws goals from the batch: it needs"):
        UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(8,)), OracleValue(gw), goals_per_transition=2)


@pytest.mark.slow
def test_uvpn_loss_recovers_optimal_actions_from_data(gw):
    g = torch.Generator().manual_seed(0)
    head = AdvantageHead(gw.obs_dim, 4, feature_dim=64, hidden=(256, 256))
    loss = UVPNLoss(head, OracleValue(gw), min_step_cost=1.0, relabel_goals=True)
    opt = torch.optim.Adam(loss.parameters(), 1e-3)
    for _ in range(500):
        out = loss(transitions(gw, 256, g))
        opt.zero_grad()
        (out["loss_advantage"] + out["loss_inverse"]).backward()
        opt.step()
    S, G = all_pairs(gw)
    with torch.no_grad():
        best = head.scores(gw.obs(S), gw.obs(G)).argmax(-1)
    frac = gw.optimal[S, G, best].float().mean().item()
    print(f"\n[UVPNLoss] argmax A optimal on {frac:.3f} of {len(S)} (s, g) pairs; "
          f"inverse-term accuracy {out['inverse_accuracy']:.3f}")
    assert frac >= 0.95


def fit_regression_metric(loss, gw, g, steps: int) -> None:
    """``steps`` Adam steps of a regression :class:`LocalMetricLoss` on the grid world's unblocked transitions."""
    opt = torch.optim.Adam(loss.parameters(), 3e-3)
    for _ in range(steps):
        out = loss(transitions(gw, 256, g, drop_blocked=True))
        opt.zero_grad()
        (out["loss_local"] + out["loss_hinge"]).backward()
        opt.step()


def fit_latent_model(distance, dim: int, gw, g, steps: int):
    """A :class:`LatentModel` over ``distance``'s embedding fitted on the grid world's transitions: (model, loss)."""
    model = LatentModel(distance, 4, dim, hidden=(64, 64))
    loss = LatentModelLoss(model)
    opt = torch.optim.Adam(model.delta.parameters(), 3e-3)
    for _ in range(steps):
        out = loss(transitions(gw, 256, g))
        opt.zero_grad()
        out["loss_model"].backward()
        opt.step()
    return model, loss


def test_latent_model_in_v_embedding_steers_as_v_greedy_does_with_the_true_moves(gw):
    """Learning quality: a one-step model in a learned V's embedding (V frozen) predicts the moves, and its V-greedy
    scores reach as many goals as V-greedy with the grid's true next cells, where a random policy reaches few."""
    g = torch.Generator().manual_seed(0)
    S, G = all_pairs(gw, min_dist=0)
    value = DistanceValue(MLPEncoder(gw.obs_dim, 8, hidden=(128, 128)), p=1.0)  # V: distilled from the geodesic
    vloss = ValueDistillationLoss(value)
    opt = torch.optim.Adam(vloss.parameters(), 3e-3)
    for _ in range(400):
        i = torch.randint(len(S), (256,), generator=g)
        out = vloss(TensorDict(observation=gw.obs(S[i]), goal=gw.obs(G[i]), target_length=gw.dist_t[S[i], G[i]],
                               batch_size=[256]))
        opt.zero_grad()
        out["loss_value"].backward()
        opt.step()
    value.zero_grad(set_to_none=True)
    frozen = {k: v.clone() for k, v in value.state_dict().items()}
    model, loss = fit_latent_model(value, 8, gw, g, 500)
    assert all(p.grad is None for p in value.parameters())  # no gradient reaches V ...
    assert all(torch.equal(frozen[k], v) for k, v in value.state_dict().items())  # ... nor does any update
    s, a = torch.arange(gw.N).repeat_interleave(4), torch.arange(4).repeat(gw.N)  # every cell and move
    with torch.no_grad():
        res = loss(TensorDict({"observation": gw.obs(s), "action": a, "next": {"observation": gw.obs(gw.next_t[s, a])}},
                              [len(s)]))
        zs = value.embed(gw.features)  # V-greedy with the true next cells: the bound the model aims at

        def true_greedy(obs, goal):
            idx = (obs[:, None, :] == gw.features[None]).all(-1).float().argmax(-1)
            return value.distance_from_embeddings(zs[gw.next_t[idx]], value.embed(goal)[:, None]).argmin(-1)

        def model_greedy(obs, goal):
            return model.scores(obs, goal).argmax(-1)

        far = gw.dist_t[S, G] >= 4
        st, gl = S[far], G[far]
        steps = 30
        success = {name: gw.rollout_success(f, st, gl, steps) for name, f in
                   (("model", model_greedy), ("true", true_greedy),
                    ("random", lambda o, _: torch.randint(4, (len(o),), generator=g)))}
    print(f"\n[latent model] error {res['error']:.3f} against {res['error_no_move']:.3f} predicting no move; "
          f"V-greedy success over {len(st)} pairs: model {success['model']:.3f}, true moves {success['true']:.3f}, "
          f"random {success['random']:.3f}")
    assert res["error"] < 0.3 * res["error_no_move"], res
    assert success["model"] >= 0.9 and success["model"] >= success["true"] - 0.05, success
    assert success["random"] < 0.5, success
    with pytest.raises(TypeError, match="needs the DistanceValue or LocalMetric"):
        LatentModel(MLPEncoder(4, 4), 4, 8)
    with pytest.raises(ValueError, match="latent_dim=3"):
        LatentModel(value, 4, 3).scores(gw.obs(S[:2]), gw.obs(G[:2]))
    with pytest.raises(ValueError, match="num_actions must be >= 1, got 0"):
        LatentModel(value, 0, 8)
    with pytest.raises(TypeError, match="needs a LatentModel, got DistanceValue"):
        LatentModelLoss(value)


@pytest.fixture(scope="module")
def trained_inverse(gw):
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    inv = InverseModel(gw.obs_dim, 4, feature_dim=64, hidden=(128,))
    loss = InverseModelLoss(inv)
    opt = torch.optim.Adam(loss.parameters(), 1e-3)
    for _ in range(300):
        out = loss(transitions(gw, 256, g))
        opt.zero_grad()
        out["loss_inverse"].backward()
        opt.step()
    return inv


def test_latent_model_in_the_local_metric_steers_to_near_targets(gw):
    """Learning quality: a one-step model in a learned local metric's embedding (``LatentModel(metric, ...)``, the
    metric frozen) steers greedily to targets one and two moves away as often as metric-greedy with the grid's true
    next cells; its scores' argmax does not depend on the metric's calibration scale."""
    g = torch.Generator().manual_seed(1)
    torch.manual_seed(0)
    metric = LocalMetric(MLPEncoder(gw.obs_dim, 16, hidden=(64,)))
    fit_regression_metric(LocalMetricLoss(metric, objective="regression", margin=2.0), gw, g, 300)
    metric.zero_grad(set_to_none=True)
    model, _ = fit_latent_model(metric, 16, gw, g, 400)
    assert all(p.grad is None for p in metric.parameters())  # no gradient reaches the metric
    S, G = all_pairs(gw, min_dist=1)
    near = gw.dist_t[S, G] <= 2
    st, gl = S[near], G[near]
    with torch.no_grad():
        zs = metric.encoder(gw.features)

        def true_greedy(obs, goal):
            idx = (obs[:, None, :] == gw.features[None]).all(-1).float().argmax(-1)
            return (zs[gw.next_t[idx]] - metric.encoder(goal)[:, None]).norm(dim=-1).argmin(-1)

        def model_greedy(obs, goal):
            return model.scores(obs, goal).argmax(-1)

        success = {name: gw.rollout_success(f, st, gl, 4) for name, f in
                   (("model", model_greedy), ("true", true_greedy),
                    ("random", lambda o, _: torch.randint(4, (len(o),), generator=g)))}
        x, y = gw.obs(st[:64]), gw.obs(gl[:64])
        before = model.scores(x, y).argmax(-1)
        metric.scale.fill_(3.0)  # a re-calibration
        assert torch.equal(model.scores(x, y).argmax(-1), before)
    print(f"\n[latent model, local metric] greedy success over {len(st)} pairs 1-2 moves apart, 4 steps: model "
          f"{success['model']:.3f}, true moves {success['true']:.3f}, random {success['random']:.3f}")
    assert success["model"] >= 0.9 and success["model"] >= success["true"] - 0.05, success
    assert success["random"] < 0.5, success


def test_inverse_model_accuracy(gw, trained_inverse):
    S = torch.arange(gw.N).repeat_interleave(4)
    A = torch.arange(4).repeat(gw.N)
    S2 = gw.next_t[S, A]
    with torch.no_grad():
        pred = trained_inverse.scores(gw.obs(S), gw.obs(S2)).argmax(-1)
    moved = S2 != S
    exact = (pred == A)[moved].float().mean().item()  # identifiable transitions
    consistent = (gw.next_t[S, pred] == S2).float().mean().item()  # all transitions, blocked moves included
    print(f"\n[inverse] accuracy {exact:.3f} on moving transitions; predicted action reproduces o' on {consistent:.3f}")
    assert exact >= 0.95 and consistent >= 0.95


@pytest.mark.parametrize("relabel", ["forward", "backward", "all"])
def test_gred_goal_policy_beats_random(gw, trained_inverse, relabel):
    g = torch.Generator().manual_seed(2)
    paths = [path_batch(gw, 64, g) for _ in range(20)]
    pol = GoalPolicy(gw.obs_dim, 4, feature_dim=64, hidden=(128, 128))
    loss = GREDLoss(pol, trained_inverse, relabel=relabel, goal_stride=1)
    opt = torch.optim.Adam(pol.parameters(), 1e-3)
    for it in range(500):  # measured: success 0.70 (forward) / 1.00 (backward) at 500 steps, random 0.08
        out = loss(paths[it % len(paths)])
        opt.zero_grad()
        out["loss_gred"].backward()
        opt.step()
    S, G = all_pairs(gw, min_dist=5)
    with torch.no_grad():
        succ = gw.rollout_success(lambda o, goal: pol.scores(o, goal).argmax(-1), S, G, max_steps=40)
    rand = gw.rollout_success(lambda o, goal: torch.randint(4, (o.shape[0],), generator=g), S, G, max_steps=40)
    print(f"\n[GRED {relabel}] success {succ:.3f} vs random {rand:.3f} on {len(S)} goals >= 5 steps away (40 steps)")
    assert succ >= rand + 0.3


def test_local_metric_regression_and_contrastive_learn(gw):
    g = torch.Generator().manual_seed(3)
    S, G = all_pairs(gw, min_dist=0)
    d = gw.dist_t[S, G]
    near, far = d == 1, d >= 3
    for objective in ("regression", "contrastive"):
        m = LocalMetric(MLPEncoder(gw.obs_dim, 16, hidden=(64,)))
        loss = LocalMetricLoss(m, objective=objective, margin=2.0)
        opt = torch.optim.Adam(loss.parameters(), 3e-3)
        for _ in range(300):
            out = loss(transitions(gw, 256, g, drop_blocked=True))
            opt.zero_grad()
            sum(v for k, v in out.items() if k.startswith("loss_")).backward()
            opt.step()
        with torch.no_grad():
            dist = m.distance(gw.obs(S), gw.obs(G))
        thr = dist[near].max()
        sep = (dist[far] > thr).float().mean().item()  # far pairs beyond every 1-step neighbour
        print(f"\n[local metric {objective}] d(1-step) mean {dist[near].mean():.3f} max {thr:.3f}; "
              f"far pairs (>=3 steps) beyond max 1-step distance: {sep:.3f}")
        assert sep >= 0.95
        if objective == "regression":
            assert (dist[near] - 1.0).abs().mean() < 0.15
        else:  # the contrastive unit is arbitrary: calibration puts one step at 1, unseen by the loss
            td = transitions(gw, 1024, g, drop_blocked=True)
            before = loss(td)["loss_contrastive"]
            scale = m.calibrate_(td["observation"], td["next", "observation"])
            assert scale > 0 and float(m.scale) == pytest.approx(scale)
            assert torch.allclose(loss(td)["loss_contrastive"], before)
            with torch.no_grad():
                dist = m.distance(gw.obs(S), gw.obs(G))
            print(f"[local metric contrastive] scale {scale:.3f}; calibrated d(1-step) median "
                  f"{dist[near].median():.3f}")
            assert abs(float(dist[near].median()) - 1.0) < 0.15
            assert (dist[far] > dist[near].max()).float().mean() >= 0.95


def test_local_metric_failure_margin_pushes_failed_pairs_just_beyond_it(gw):
    # failed traversals that were real one-step neighbours (the low level's misses, most failures on pixels):
    # failure_margin 1.5 holds them just beyond it, where the default (the random pairs' margin, 3) drags them
    # far; other one-step pairs stay at one step; the term is failure_coef * relu(failure_margin - d)
    rows = torch.arange(7)
    fs, fw = torch.as_tensor(gw.index)[rows, 0], torch.as_tensor(gw.index)[rows, 1]  # (row, 0) -> (row, 1)
    d_fail = {}
    for fm in (1.5, None):
        g = torch.Generator().manual_seed(5)
        torch.manual_seed(0)
        m = LocalMetric(MLPEncoder(gw.obs_dim, 16, hidden=(64,)))
        loss = LocalMetricLoss(m, objective="regression", margin=3.0, failure_coef=0.3, failure_margin=fm)
        assert loss.failure_margin == (3.0 if fm is None else fm)
        opt = torch.optim.Adam(loss.parameters(), 3e-3)
        for _ in range(300):
            td = transitions(gw, 256, g, drop_blocked=True)
            q = torch.randint(len(fs), (td.batch_size[0],), generator=g)
            td["failure_observation"], td["failure_other"] = gw.obs(fs[q]), gw.obs(fw[q])
            out = loss(td)
            opt.zero_grad()
            sum(v for k, v in out.items() if k.startswith("loss_")).backward()
            opt.step()
        with torch.no_grad():
            d_fail[fm] = m.distance(gw.obs(fs), gw.obs(fw))
            S, G = all_pairs(gw, min_dist=1)
            one = gw.dist_t[S, G] == 1
            d_one = m.distance(gw.obs(S), gw.obs(G))[one]
            z = m.encoder(torch.stack([td["failure_observation"], td["failure_other"]]))
            expect = 0.3 * torch.relu(loss.failure_margin - m.distance_from_embeddings(z[0], z[1])).mean()
            torch.testing.assert_close(loss(td)["loss_failure"], expect)
        print(f"\n[failure margin {fm}] failed one-step pairs d {d_fail[fm].mean():.3f}; all one-step pairs "
              f"{d_one.mean():.3f}")
        if fm is not None:
            assert (d_one - 1.0).abs().mean() < 0.15
    assert 1.15 < d_fail[1.5].mean() < 1.7
    assert d_fail[None].mean() > d_fail[1.5].mean() + 0.3
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="failure_margin"):
            LocalMetricLoss(m, failure_margin=bad)


def test_local_metric_ensemble_trains_each_member_and_takes_their_power_mean(gw):
    g = torch.Generator().manual_seed(3)
    torch.manual_seed(0)
    members = [MLPEncoder(gw.obs_dim, 16, hidden=(64,)) for _ in range(3)]
    m = LocalMetric(EnsembleEncoder(members))
    assert m.num_members == 3 and m.encoder.out_dim == 48
    loss = LocalMetricLoss(m, objective="regression", margin=2.0)
    td = transitions(gw, 64, g, drop_blocked=True)
    torch.manual_seed(5)
    out = loss(td)
    singles = []
    for enc in members:  # the same shuffled negatives: the same RNG state before each call
        torch.manual_seed(5)
        singles.append(LocalMetricLoss(LocalMetric(enc), objective="regression", margin=2.0)(td))
    for key in ("loss_local", "loss_hinge"):  # each member trained on its own distance, the mean over members
        assert torch.allclose(out[key], sum(s[key] for s in singles) / 3)
    fit_regression_metric(loss, gw, g, 300)
    S, G = all_pairs(gw, min_dist=0)
    d = gw.dist_t[S, G]
    near, far = d == 1, d >= 3
    with torch.no_grad():
        x, y = gw.obs(S), gw.obs(G)
        dist = m.distance(x, y)
        own = torch.stack([(enc(x) - enc(y)).norm(dim=-1) for enc in members], -1)
    assert torch.allclose(dist, own.pow(2).mean(-1).sqrt(), atol=1e-5)  # the graph's metric: their power mean
    assert torch.allclose(m.member_distances_from_embeddings(m.embed(x), m.embed(y)), own, atol=1e-5)
    sep = (dist[far] > dist[near].max()).float().mean().item()
    print(f"\n[local metric ensemble of 3] d(1-step) mean {dist[near].mean():.3f}; far beyond every 1-step: {sep:.3f}")
    assert sep >= 0.95 and (dist[near] - 1.0).abs().mean() < 0.15
    with pytest.raises(ValueError, match=r"one positive out_dim, got \[16, 8\]"):
        EnsembleEncoder([MLPEncoder(gw.obs_dim, 16), MLPEncoder(gw.obs_dim, 8)])


# ------------------------------------------------------------------------------------------------ target network
def test_uvpn_target_value_network_soft_update(gw):
    g = torch.Generator().manual_seed(4)
    v = DistanceValue(MLPEncoder(gw.obs_dim, 8, hidden=(32,)))
    uvpn = UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(16,)), v, target_value_network=True)
    distill = ValueDistillationLoss(v)  # shares V's parameters with uvpn.value_network_params
    updater = SoftUpdate(uvpn, tau=0.5)
    td = transitions(gw, 64, g)
    td["goal"] = td["observation"].flip(0)
    before = uvpn.advantage_target(td["observation"], td["next", "observation"], td["goal"])
    opt = torch.optim.SGD(distill.parameters(), lr=0.5)
    S, G = all_pairs(gw)
    dtd = TensorDict(observation=gw.obs(S[:256]), goal=gw.obs(G[:256]), target_length=gw.dist_t[S[:256], G[:256]],
                     batch_size=[256])
    distill(dtd)["loss_value"].backward()
    opt.step()
    w_online = uvpn.value_network_params.flatten_keys()
    w_target = uvpn.target_value_network_params.flatten_keys()
    key = next(iter(w_online.keys()))
    old_target = w_target[key].clone()
    assert not torch.equal(w_online[key], old_target)  # online moved, target did not
    torch.testing.assert_close(uvpn.advantage_target(td["observation"], td["next", "observation"], td["goal"]), before)
    updater.step()
    torch.testing.assert_close(w_target[key], 0.5 * old_target + 0.5 * w_online[key])
    assert uvpn.target_value_network_params.requires_grad is False or all(
        not p.requires_grad for p in uvpn.target_value_network_params.values(True, True))


# ------------------------------------------------------------------------------------------------ keys & gradients
def _uvpn(gw):
    return UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(16,)),
                    DistanceValue(MLPEncoder(gw.obs_dim, 4, hidden=(16,))), awr_coef=1.0)


def test_set_keys_remaps_every_loss(gw):
    g = torch.Generator().manual_seed(5)
    base = transitions(gw, 16, g)
    td = TensorDict({"o": base["observation"], "act": base["action"], "succ": base["next", "observation"],
                     "target": base["observation"].flip(0), "len": torch.rand(16) * 5,
                     "paths": torch.stack([base["observation"], base["next", "observation"]], 1),
                     "pm": torch.ones(16, 2, dtype=torch.bool)}, [16])
    uvpn = _uvpn(gw)
    uvpn.set_keys(observation="o", action="act", next_observation="succ", goal="target")
    assert set(uvpn.in_keys) == {"o", "act", "succ", "target"}
    assert {"loss_advantage", "loss_inverse", "loss_awr"} <= set(uvpn(td).keys())
    inv = InverseModelLoss(InverseModel(gw.obs_dim, 4, feature_dim=8, hidden=(16,)))
    inv.set_keys(observation="o", action="act", next_observation="succ")
    assert "loss_inverse" in inv(td).keys()
    vd = ValueDistillationLoss(DistanceValue(MLPEncoder(gw.obs_dim, 4, hidden=(16,))))
    vd.set_keys(observation="o", goal="target", target_length="len")
    assert vd.in_keys == ["o", "target", "len"] and "loss_value" in vd(td).keys()
    lm = LocalMetricLoss(LocalMetric(MLPEncoder(gw.obs_dim, 4, hidden=(16,))))
    lm.set_keys(observation="o", next_observation="succ")
    assert {"loss_local", "loss_hinge"} <= set(lm(td).keys())
    gred = GREDLoss(GoalPolicy(gw.obs_dim, 4, feature_dim=8, hidden=(16,)),
                    InverseModel(gw.obs_dim, 4, feature_dim=8, hidden=(16,)), train_inverse=True)
    gred.set_keys(path_observations="paths", path_mask="pm", observation="o", action="act", next_observation="succ")
    assert {"loss_gred", "loss_inverse"} <= set(gred(td).keys())
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        uvpn.set_keys(obs="o")
    uvpn.set_keys(observation=None)  # back to the default
    assert uvpn.tensor_keys.observation == "observation"
    with pytest.raises(ValueError, match="no entry 'observation'"):
        uvpn(td)


def test_gradients_reach_only_documented_parameters(gw):
    g = torch.Generator().manual_seed(6)
    td = transitions(gw, 32, g)
    td["goal"] = td["observation"].flip(0)
    # UVPN: every term updates the advantage head only, never V
    uvpn = _uvpn(gw)
    for term in ("loss_advantage", "loss_inverse", "loss_awr"):
        uvpn.zero_grad(set_to_none=True)
        out = uvpn(td)
        out[term].backward()
        assert all(p.grad is None for p in uvpn.value_network_params.values(True, True)), term
        assert any(p.grad is not None for p in uvpn.advantage_network_params.values(True, True)), term
    for k, v in out.items():
        if not k.startswith("loss_"):
            assert not v.requires_grad, k  # diagnostics are detached
    # GRED: KL term -> goal policy only; L_inv -> inverse model only
    gred = GREDLoss(GoalPolicy(gw.obs_dim, 4, feature_dim=8, hidden=(16,)),
                    InverseModel(gw.obs_dim, 4, feature_dim=8, hidden=(16,)), train_inverse=True)
    td["path_observations"] = torch.stack([td["observation"], td["next", "observation"], td["goal"]], 1)
    td["path_mask"] = torch.ones(32, 3, dtype=torch.bool)
    for term, yes, no in (("loss_gred", "goal_policy_params", "inverse_model_params"),
                          ("loss_inverse", "inverse_model_params", "goal_policy_params")):
        gred.zero_grad(set_to_none=True)
        gred(td)[term].backward()
        assert all(p.grad is not None for p in getattr(gred, yes).values(True, True)), term
        assert all(p.grad is None for p in getattr(gred, no).values(True, True)), term
    # single-network losses: every parameter of their network gets a gradient
    for loss, term in ((ValueDistillationLoss(DistanceValue(MLPEncoder(gw.obs_dim, 4, hidden=(16,)))), "loss_value"),
                       (InverseModelLoss(InverseModel(gw.obs_dim, 4, feature_dim=8, hidden=(16,))), "loss_inverse"),
                       (LocalMetricLoss(LocalMetric(MLPEncoder(gw.obs_dim, 4, hidden=(16,)))), "loss_hinge")):
        td["target_length"] = torch.rand(32) * 5 + 2
        loss(td)[term].backward()
        assert all(p.grad is not None for p in loss.parameters()), term


def test_loss_does_not_mutate_input(gw):
    g = torch.Generator().manual_seed(7)
    td = transitions(gw, 16, g)
    snapshot = td.clone()
    loss = UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(16,)),
                    DistanceValue(MLPEncoder(gw.obs_dim, 4, hidden=(16,))), relabel_goals=True)
    loss(td)
    assert set(td.keys(True, True)) == set(snapshot.keys(True, True))
    assert (td == snapshot).all()


def test_relabel_goals_draws_other_rows():
    td = TensorDict(observation=torch.arange(50.0).unsqueeze(-1), batch_size=[50])
    out = relabel_goals(td, torch.Generator().manual_seed(0))
    assert "goal" not in td.keys() and out["goal"].shape == (50, 1)
    assert (out["goal"] != td["observation"]).all()  # never the row's own state
    assert set(out["goal"].squeeze(-1).tolist()) <= set(range(50))
    with pytest.raises(ValueError, match="1-D batch"):
        relabel_goals(td.reshape(5, 10))


def test_relabel_goals_fraction_keeps_the_other_rows_goals():
    n = 4000
    td = TensorDict(observation=torch.arange(float(n)).unsqueeze(-1), goal=torch.full((n, 1), -1.0), batch_size=[n])
    out = relabel_goals(td, torch.Generator().manual_seed(0), fraction=0.5)
    kept = out["goal"].squeeze(-1) == -1
    assert 0.45 < float(kept.float().mean()) < 0.55  # about half the rows relabelled
    assert (out["goal"][~kept] != td["observation"][~kept]).all() and (td["goal"] == -1).all()
    with pytest.raises(ValueError, match="goal"):  # fraction < 1 needs goals to keep
        relabel_goals(td.exclude("goal"), fraction=0.5)
    with pytest.raises(ValueError, match="fraction must be in"):
        relabel_goals(td, fraction=1.5)


def test_uvpn_near_goals_come_from_the_nearest_rows_and_rest_dims_are_zeroed(gw):
    """near_goal_fraction=1: every relabelled goal is one of the k batch rows nearest to the row's state in V
    (here the true distance); goal_rest_dims zero those goal dims (dm-control: velocities)."""
    g = torch.Generator().manual_seed(0)
    td = transitions(gw, 128, g)
    s = CellIndex(gw)(td["observation"])[:, 0].long()
    loss = UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(8,)), OracleValue(gw), relabel_goals=True,
                    near_goal_fraction=1.0, near_goal_k=3)
    _, _, _, goal, _ = loss._inputs(td)
    d = gw.dist_t[s][:, s].float()
    d.fill_diagonal_(float("inf"))
    third = d.sort(-1).values[:, 2]
    goal_cell = CellIndex(gw)(goal)[:, 0].long()
    assert (gw.dist_t[s, goal_cell].float() <= third).all()
    far = UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(8,)), OracleValue(gw), relabel_goals=True)
    _, _, _, goal_uniform, _ = far._inputs(td)
    mean_near = gw.dist_t[s, goal_cell].float().mean()
    mean_uniform = gw.dist_t[s, CellIndex(gw)(goal_uniform)[:, 0].long()].float().mean()
    assert mean_near < 0.3 * mean_uniform
    rest = UVPNLoss(AdvantageHead(4, 4, feature_dim=8, hidden=(8,)), DistanceValue(MLPEncoder(4, 8)),
                    relabel_goals=True, near_goal_fraction=0.5, goal_rest_dims=(2, 3))
    td4 = TensorDict({"observation": torch.randn(64, 4), "action": torch.randint(4, (64,)),
                      "next": {"observation": torch.randn(64, 4)}}, [64])
    _, _, _, goal4, _ = rest._inputs(td4)
    assert (goal4[:, 2:] == 0).all() and (goal4[:, :2] != 0).all()
    assert set(map(tuple, goal4[:, :2].tolist())) <= set(map(tuple, td4["observation"][:, :2].tolist()))
    out = rest(td4)
    assert torch.isfinite(out["loss_advantage"]) and torch.isfinite(out["loss_inverse"])
    with pytest.raises(ValueError, match="near_goal_fraction must be in"):
        UVPNLoss(AdvantageHead(4, 4), DistanceValue(MLPEncoder(4, 8)), relabel_goals=True, near_goal_fraction=1.5)
    with pytest.raises(ValueError, match="needs relabel_goals=True"):
        UVPNLoss(AdvantageHead(4, 4), DistanceValue(MLPEncoder(4, 8)), near_goal_fraction=0.5)
    with pytest.raises(ValueError, match=r"goal_rest_dims \[7\]"):
        UVPNLoss(AdvantageHead(4, 4), DistanceValue(MLPEncoder(4, 8)), relabel_goals=True,
                 goal_rest_dims=(7,))(td4)


def test_uvpn_goals_of_stacked_frames_are_taken_at_rest():
    """goal_rest_frames=2: a relabelled goal of two stacked frames is its latest frame twice (dm-control pixels with
    env.frame_stack=2); the observations stay as they are; a goal that cannot hold 2 frames names itself."""
    from uvpn_rl.modules import ConvEncoder

    obs = torch.rand(16, 6, 16, 16)
    td = TensorDict({"observation": obs, "action": torch.randint(4, (16,)), "next": {"observation": obs.flip(0)}},
                    [16])
    enc = lambda: ConvEncoder(8, in_channels=6, image_size=16)  # noqa: E731
    loss = UVPNLoss(AdvantageHead(enc(), 4, feature_dim=8), DistanceValue(enc()), relabel_goals=True,
                    goal_rest_frames=2)
    o, _, _, goal, _ = loss._inputs(td)
    assert torch.equal(o, obs) and torch.equal(goal[:, :3], goal[:, 3:])
    latest = {bytes(x.numpy()) for x in obs[:, 3:]}
    assert all(bytes(x.numpy()) in latest for x in goal[:, :3])
    assert torch.isfinite(loss(td)["loss_advantage"])
    with pytest.raises(ValueError, match="goal_rest_frames=4 needs image goals"):
        UVPNLoss(AdvantageHead(enc(), 4, feature_dim=8), DistanceValue(enc()), relabel_goals=True,
                 goal_rest_frames=4)._inputs(td)
    with pytest.raises(ValueError, match="goal_rest_frames must be >= 1"):
        UVPNLoss(AdvantageHead(enc(), 4, feature_dim=8), DistanceValue(enc()), goal_rest_frames=0)


def _grads(module):
    return {k: None if p.grad is None else p.grad.clone() for k, p in module.named_parameters()}


@pytest.mark.parametrize("fusion", ["late", "early"])
def test_shared_encodings_give_the_losses_and_gradients_of_encoding_every_pair(gw, fusion):
    """UVPNLoss gathers relabelled goals' embeddings (V and the head) from the observations', and GREDLoss encodes
    each path vertex once: the same losses and gradients as encoding every pair's frames apart."""
    from uvpn_rl.objectives.losses import _other_rows

    g = torch.Generator().manual_seed(9)
    td = transitions(gw, 64, g)
    head = AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(16,), fusion=fusion)
    value = DistanceValue(MLPEncoder(gw.obs_dim, 4, hidden=(16,)))
    apart = UVPNLoss(head, value, relabel_goals=False, awr_coef=1.0)

    def same_as_apart(k_goals: int) -> None:
        """The relabelling loss with ``k_goals`` goals per transition gives the losses and gradients of ``apart`` on
        the batch repeated ``k_goals`` times with the same goals set (the same draws)."""
        torch.manual_seed(3)
        out = UVPNLoss(head, value, relabel_goals=True, awr_coef=1.0, goals_per_transition=k_goals)(td)
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        got = _grads(head)
        head.zero_grad(set_to_none=True)
        torch.manual_seed(3)
        rows = torch.stack([_other_rows(64, None, "cpu") for _ in range(k_goals)], 1).reshape(-1)
        ref = apart(td[torch.arange(64).repeat_interleave(k_goals)].set("goal", td["observation"][rows]))
        sum(v for k, v in ref.items() if k.startswith("loss_")).backward()
        for k in ("loss_advantage", "loss_inverse", "loss_awr", "advantage_target_mean"):
            torch.testing.assert_close(out[k], ref[k], msg=k)
        for k, v in _grads(head).items():
            torch.testing.assert_close(got[k], v, msg=k)
        head.zero_grad(set_to_none=True)

    same_as_apart(1)
    same_as_apart(3)  # K goals per transition: each transition's loss is the mean over its K goals
    for relabel in ("backward", "forward", "all"):
        pol = GoalPolicy(gw.obs_dim, 4, feature_dim=8, hidden=(16,), fusion=fusion)
        inv = InverseModel(gw.obs_dim, 4, feature_dim=8, hidden=(16,), fusion=fusion)
        loss = GREDLoss(pol, inv, relabel=relabel, goal_stride=2)
        paths = path_batch(gw, 16, g)
        out = loss(paths)
        out["loss_gred"].backward()
        path, mask = paths["path_observations"], paths["path_mask"]
        lengths = mask.sum(1)
        flat = path[mask]
        s_o, s_g, t_o, t_n = (flat[i] for i in loss._pair_rows(mask, lengths))
        with torch.no_grad():
            log_t = torch.log_softmax(inv.scores(t_o, t_n), -1)
        log_s = torch.log_softmax(pol.scores(s_o, s_g), -1)
        ref_kl = (log_t.exp() * (log_t - log_s)).sum(-1).mean()
        got = _grads(pol)
        pol.zero_grad(set_to_none=True)
        ref_kl.backward()
        torch.testing.assert_close(out["loss_gred"], ref_kl)
        for k, v in _grads(pol).items():
            torch.testing.assert_close(got[k], v, msg=k)
        b = torch.arange(len(lengths))
        if relabel == "backward":  # the pairs themselves: every (o_t, o_g) of each path, in path-major order
            want = torch.cat([path[i, : lengths[i] - 1] for i in b])
            torch.testing.assert_close(s_o, want)
            torch.testing.assert_close(s_g, torch.cat([path[i, lengths[i] - 1].expand(lengths[i] - 1, -1) for i in b]))
            torch.testing.assert_close(t_n, torch.cat([path[i, 1: lengths[i]] for i in b]))
        if relabel == "all":  # every step toward every later vertex on the stride (2) and the path's end
            want = [(i, t, j) for i in b.tolist() for t in range(int(lengths[i]) - 1)
                    for j in range(t + 1, int(lengths[i])) if j % 2 == 0 or j == int(lengths[i]) - 1]
            torch.testing.assert_close(s_o, torch.stack([path[i, t] for i, t, _ in want]))
            torch.testing.assert_close(s_g, torch.stack([path[i, j] for i, _, j in want]))
            torch.testing.assert_close(t_n, torch.stack([path[i, t + 1] for i, t, _ in want]))


# ------------------------------------------------------------------------------------------------ bad input
def test_bad_input_raises_clear_errors(gw):
    g = torch.Generator().manual_seed(8)
    td = transitions(gw, 8, g)
    td["goal"] = td["observation"].flip(0)
    uvpn = _uvpn(gw)
    bad = td.clone()
    bad["action"][0] = 4
    with pytest.raises(ValueError, match=r"action holds values outside \[0, 4\)"):
        uvpn(bad)
    bad["action"][0] = -1
    with pytest.raises(ValueError, match="outside"):
        InverseModelLoss(InverseModel(gw.obs_dim, 4, feature_dim=8, hidden=(16,)))(bad)
    bad = td.clone()
    bad["action"] = bad["action"].float()
    with pytest.raises(ValueError, match="integer index"):
        uvpn(bad)
    bad = td.clone()
    bad["action"] = bad["action"].unsqueeze(-1)
    with pytest.raises(ValueError, match=r"action has shape \(8, 1\)"):
        uvpn(bad)
    bad = td.clone(recurse=False).exclude("goal").set("goal", torch.zeros(8, gw.obs_dim + 1))
    with pytest.raises(ValueError, match="observation has shape .* but goal has shape"):
        uvpn(bad)

    vd = ValueDistillationLoss(DistanceValue(MLPEncoder(gw.obs_dim, 4, hidden=(16,))))
    td["target_length"] = torch.rand(8, 1)  # [B, 1] against a [B] prediction: never broadcast
    with pytest.raises(ValueError, match=r"target_length has shape \(8, 1\) but must have shape \(8,\)"):
        vd(td)
    td["target_length"] = torch.tensor([1.0, 2.0, float("inf"), 1.0, 1.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="target_length holds non-finite values"):
        vd(td)
    td["target_length"] = torch.full((8,), -1.0)
    with pytest.raises(ValueError, match="negative path lengths"):
        vd(td)

    gred = GREDLoss(GoalPolicy(gw.obs_dim, 4, feature_dim=8, hidden=(16,)),
                    InverseModel(gw.obs_dim, 4, feature_dim=8, hidden=(16,)))
    paths = TensorDict(path_observations=torch.zeros(2, 3, gw.obs_dim),
                       path_mask=torch.tensor([[True, False, True], [True, True, True]]), batch_size=[2])
    with pytest.raises(ValueError, match="prefix"):
        gred(paths)
    paths["path_mask"] = torch.tensor([[True, False, False], [True, True, True]])
    with pytest.raises(ValueError, match=">= 2 valid vertices"):
        gred(paths)
    with pytest.raises(ValueError, match="unknown relabel 'sideways'"):
        GREDLoss(GoalPolicy(gw.obs_dim, 4, feature_dim=8), InverseModel(gw.obs_dim, 4, feature_dim=8),
                 relabel="sideways")
    with pytest.raises(ValueError, match="unknown local-metric objective 'triplet'"):
        LocalMetricLoss(LocalMetric(MLPEncoder(4, 4)), objective="triplet")


def test_oracle_value_nonfinite_advantage_target_rejected(gw):
    class InfValue(OracleValue):
        def distance_from_embeddings(self, a, b):
            return torch.full(a.shape[:-1], float("inf"))

    loss = UVPNLoss(AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(8,)), InfValue(gw))
    td = transitions(gw, 8, torch.Generator().manual_seed(9))
    td["goal"] = td["observation"]
    with pytest.raises(ValueError, match="advantage target .* non-finite"):
        loss(td)


def test_reset_parameters_recursive_changes_weights(gw):
    losses = [
        _uvpn(gw),
        InverseModelLoss(InverseModel(gw.obs_dim, 4, feature_dim=8, hidden=(16,))),
        ValueDistillationLoss(DistanceValue(MLPEncoder(gw.obs_dim, 4, hidden=(16,)))),
        LocalMetricLoss(LocalMetric(MLPEncoder(gw.obs_dim, 4, hidden=(16,)))),
        GREDLoss(GoalPolicy(gw.obs_dim, 4, feature_dim=8, hidden=(16,)), InverseModel(gw.obs_dim, 4, feature_dim=8)),
    ]
    for loss in losses:
        before = [p.detach().clone() for p in loss.parameters()]
        loss.reset_parameters_recursive()
        after = list(loss.parameters())
        assert any(not torch.equal(b, a) for b, a in zip(before, after)), type(loss).__name__


# ------------------------------------------------------------------------------------------------ reduction="none"
def _by_reduction(make, td, seed=0):
    """The loss outputs for reduction mean / sum / none, each call from the same RNG state (same negatives and
    relabelled goals)."""
    out = {}
    for r in ("mean", "sum", "none"):
        torch.manual_seed(seed)
        loss = make(r)
        torch.manual_seed(seed + 1)
        out[r] = loss(td.clone())
    return out


def _check_terms(outs, shapes):
    for key, shape in shapes.items():
        none, mean, s = outs["none"][key], outs["mean"][key], outs["sum"][key]
        assert none.shape == shape, (key, none.shape, shape)
        assert mean.shape == () and s.shape == ()
        torch.testing.assert_close(none.mean(), mean, rtol=1e-6, atol=1e-6)
        torch.testing.assert_close(none.sum(), s, rtol=1e-5, atol=1e-5)
        assert none.requires_grad
    for key in outs["mean"].keys():  # diagnostics stay scalars, equal across reductions
        if not key.startswith("loss_"):
            torch.testing.assert_close(outs["none"][key], outs["mean"][key], equal_nan=True)


def test_reduction_none_gives_per_sample_losses_whose_mean_is_the_mean(gw):
    g = torch.Generator().manual_seed(21)
    flat = transitions(gw, 32, g)
    td2 = flat.reshape(4, 8)  # a [4, 8] batch: per-transition terms come back [4, 8]
    td2["goal"] = gw.obs(torch.randint(gw.N, (4, 8), generator=g))
    torch.manual_seed(0)
    metric = LocalMetric(MLPEncoder(gw.obs_dim, 4, hidden=(16,)))
    for objective, keys in (("regression", ("loss_local", "loss_hinge")), ("contrastive", ("loss_contrastive",))):
        outs = _by_reduction(lambda r: LocalMetricLoss(metric, objective=objective, reduction=r), td2)
        _check_terms(outs, {k: (4, 8) for k in keys})
    # the optional failure term is over the failure pairs: one entry per pair
    fail = td2.clone()
    fail["failure_observation"] = gw.obs(torch.randint(gw.N, (4, 8, 3), generator=g))
    fail["failure_other"] = gw.obs(torch.randint(gw.N, (4, 8, 3), generator=g))
    outs = _by_reduction(lambda r: LocalMetricLoss(metric, margin=5.0, reduction=r), fail)
    _check_terms(outs, {"loss_local": (4, 8), "loss_hinge": (4, 8), "loss_failure": (96,)})

    v = DistanceValue(MLPEncoder(gw.obs_dim, 4, hidden=(16,)))
    vd = flat.clone()
    vd["goal"] = gw.obs(torch.randint(gw.N, (32,), generator=g))
    vd["target_length"] = torch.arange(32, dtype=torch.float32) / 4
    outs = _by_reduction(lambda r: ValueDistillationLoss(v, reduction=r), vd)
    _check_terms(outs, {"loss_value": (32,)})
    # dropped rows (local pairs, mask): aligned [B] with zeros there; sum = "sum", mean over kept rows = "mean"
    outs = _by_reduction(lambda r: ValueDistillationLoss(v, min_target_length=2.0, reduction=r), vd)
    keep = vd["target_length"] > 2.0
    none = outs["none"]["loss_value"]
    assert none.shape == (32,) and (none[~keep] == 0).all() and (none[keep] > 0).all()
    torch.testing.assert_close(none.sum(), outs["sum"]["loss_value"])
    torch.testing.assert_close(none[keep].mean(), outs["mean"]["loss_value"])
    torch.testing.assert_close(none.sum() / outs["none"]["num_pairs"], outs["mean"]["loss_value"])
    none.sum().backward()

    adv = AdvantageHead(gw.obs_dim, 4, feature_dim=8, hidden=(16,))
    val = DistanceValue(MLPEncoder(gw.obs_dim, 4, hidden=(16,)))
    terms = ("loss_advantage", "loss_inverse", "loss_awr")
    for relabel, k_goals in ((False, 1), (True, 1), (True, 3)):
        outs = _by_reduction(lambda r: UVPNLoss(adv, val, awr_coef=0.5, advantage_coef=2.0, relabel_goals=relabel,
                                                goals_per_transition=k_goals, reduction=r), td2)
        _check_terms(outs, {k: (4, 8) for k in terms})

    inv = InverseModel(gw.obs_dim, 4, feature_dim=8, hidden=(16,))
    _check_terms(_by_reduction(lambda r: InverseModelLoss(inv, reduction=r), td2), {"loss_inverse": (4, 8)})

    pol = GoalPolicy(gw.obs_dim, 4, feature_dim=8, hidden=(16,))
    paths = path_batch(gw, 12, torch.Generator().manual_seed(22))
    paths.batch_size = []
    paths.update(flat)  # transitions for train_inverse
    for relabel in ("forward", "backward", "all"):
        outs = _by_reduction(lambda r: GREDLoss(pol, inv, relabel=relabel, train_inverse=True, inverse_coef=0.5,
                                                reduction=r), paths)
        n_pairs = int(outs["mean"]["num_pairs"])
        _check_terms(outs, {"loss_gred": (n_pairs,), "loss_inverse": (32,)})
    # mean / sum outputs are bit-identical to before (the same reduce path): a spot check against a direct mean
    out = InverseModelLoss(inv)(flat)
    with torch.no_grad():
        ce = torch.nn.functional.cross_entropy(inv.scores(flat["observation"], flat["next", "observation"]),
                                               flat["action"], reduction="none")
    assert torch.equal(out["loss_inverse"].detach(), ce.mean())
    with pytest.raises(ValueError, match=r"reduction must be one of \('mean', 'sum', 'none'\), got 'max'"):
        InverseModelLoss(inv, reduction="max")
