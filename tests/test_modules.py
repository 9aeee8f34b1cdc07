"""uvpn_rl.modules: encoders, Siamese metric/value networks, pair heads and the categorical policies."""

import functools

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type

from uvpn_rl.modules import (
    AdvantageHead,
    ConvEncoder,
    DistanceValue,
    GoalPolicy,
    InverseModel,
    KeypointEncoder,
    LocalMetric,
    MLPEncoder,
    PairEncoder,
    ResNet18Encoder,
    UVPNPolicy,
    make_categorical_policy,
    make_encoder,
    resolve_encoder,
)


def test_mlp_encoder_leading_dims_and_bad_shape():
    enc = MLPEncoder(5, 3, hidden=(8,))
    assert enc(torch.randn(2, 7, 5)).shape == (2, 7, 3)
    assert enc(torch.randn(5)).shape == (3,)
    with pytest.raises(ValueError, match="MLPEncoder expects"):
        enc(torch.randn(4, 6))


def test_conv_encoder_uint8_scaled_and_float_equal():
    enc = ConvEncoder(8, image_size=64)
    img = torch.randint(0, 256, (2, 3, 3, 64, 64), dtype=torch.uint8)
    out = enc(img)
    assert out.shape == (2, 3, 8)
    torch.testing.assert_close(out, enc(img.float() / 255.0))
    with pytest.raises(ValueError, match="64x64"):
        enc(torch.zeros(1, 3, 32, 32))
    with pytest.raises(ValueError, match="images"):
        enc(torch.zeros(1, 4, 64, 64))


def test_resnet18_layout_and_coordconv():
    enc = ResNet18Encoder(16, in_channels=3, coord_conv=True).eval()
    n_blocks = sum(1 for m in enc.modules() if type(m).__name__ == "_BasicBlock")
    n_convs = sum(1 for m in enc.modules() if isinstance(m, torch.nn.Conv2d) and m.kernel_size != (1, 1))
    assert n_blocks == 8 and n_convs == 17  # 17 conv layers + the final linear = 18 layers
    assert enc.stem[0].in_channels == 5  # 3 image channels + x, y coordinates
    assert enc(torch.zeros(2, 3, 64, 64, dtype=torch.uint8)).shape == (2, 16)
    # coordinates make the embedding position dependent even for a constant image
    assert ResNet18Encoder(4, coord_conv=False).stem[0].in_channels == 3


def test_make_encoder_kinds_and_errors():
    assert isinstance(make_encoder("mlp", (4,), 2, hidden=(8,)), MLPEncoder)
    assert isinstance(make_encoder("conv", (3, 64, 64), 2), ConvEncoder)
    assert isinstance(make_encoder("resnet18", (3, 32, 32), 2, base_width=8), ResNet18Encoder)
    with pytest.raises(ValueError, match="unknown encoder kind 'vit'"):
        make_encoder("vit", (3, 64, 64), 2)
    with pytest.raises(ValueError, match="flat obs_shape"):
        make_encoder("mlp", (3, 64, 64), 2)
    with pytest.raises(ValueError, match=r"obs_shape \(C, H, W\)"):
        make_encoder("conv", (4,), 2)
    # auto follows the observation kind; an explicit kind that does not fit names itself
    assert isinstance(make_encoder("auto", (4,), 2, hidden=(8,)), MLPEncoder)
    assert isinstance(make_encoder("auto", (3, 32, 32), 2), ConvEncoder)
    assert resolve_encoder("auto", (3, 64, 64)) == "conv" and resolve_encoder("resnet18", (3, 8, 8)) == "resnet18"
    with pytest.raises(ValueError, match="algo.encoder='resnet18' needs images"):
        resolve_encoder("resnet18", (4,), "algo.encoder")


def test_conv_encoder_downsample_and_flops():
    img = torch.randint(0, 256, (2, 3, 64, 64), dtype=torch.uint8)
    pooled, full = ConvEncoder(8), ConvEncoder(8, downsample=1)
    assert pooled.downsample == 2 and pooled.head.in_features == 32 * 2 * 2 and full.head.in_features == 32 * 4 * 4
    assert pooled(img).shape == full(img).shape == (2, 8)
    assert full.forward_flops() > 3.5 * pooled.forward_flops()  # the convs cost ~4x less at 32x32
    with pytest.raises(ValueError, match="downsample must be >= 1 and divide image_size=64, got 3"):
        ConvEncoder(8, downsample=3)
    from uvpn_rl.modules.encoders import _average_pool  # the strided-sum pooling equals avg_pool2d on [0, 1] frames

    for d in (2, 4):
        ref = torch.nn.functional.avg_pool2d(img.float() / 255, d)
        assert torch.allclose(_average_pool(img, d), ref, atol=1e-6)
        assert torch.allclose(_average_pool(img.float() / 255, d), ref, atol=1e-6)
    with pytest.raises(TypeError, match="uint8 or floating images, got dtype torch.int64"):
        pooled(img.long())
    cc = ConvEncoder(8, coord_conv=True)  # CoordConv: two coordinate channels after pooling
    assert cc.convs[0].in_channels == 5 and cc(img).shape == (2, 8)
    torch.testing.assert_close(cc(img), cc(img.float() / 255), atol=1e-5, rtol=1e-5)


def test_keypoint_encoder_shapes_and_bad_values():
    enc = KeypointEncoder(8, image_size=32, channels=(8,), keypoints=4)
    img = torch.randint(0, 256, (2, 5, 3, 32, 32), dtype=torch.uint8)
    assert enc(img).shape == (2, 5, 8)
    torch.testing.assert_close(enc(img), enc(img.float() / 255), atol=1e-5, rtol=1e-5)
    kp = enc.keypoints_of(enc._prepare(img[0]))
    assert kp.shape == (5, 8) and (kp.abs() <= 1).all()  # expected coordinates in the [-1, 1] frame
    assert enc.forward_flops() > 0 and isinstance(make_encoder("keypoints", (3, 32, 32), 2), KeypointEncoder)
    with pytest.raises(ValueError, match="downsample must be >= 1 and divide image_size=32, got 3"):
        KeypointEncoder(8, image_size=32, downsample=3)
    with pytest.raises(ValueError, match="keypoints must be >= 1, got 0"):
        KeypointEncoder(8, keypoints=0)
    with pytest.raises(ValueError, match="32x32"):
        enc(torch.zeros(1, 3, 64, 64))
    with pytest.raises(ValueError, match="algo.encoder='keypoints' needs images"):
        resolve_encoder("keypoints", (4,), "algo.encoder")
    # the two-input heads fuse early beside it (auto), as beside the small conv net
    from uvpn_rl.modules import resolve_pair_fusion

    assert resolve_pair_fusion("auto", (3, 64, 64), encoder="keypoints") == "early"
    assert resolve_pair_fusion("auto", (3, 64, 64), encoder="resnet18") == "late"
    assert resolve_pair_fusion("auto", (4,), encoder="auto") == "late"


@pytest.mark.slow
def test_keypoint_encoder_locates_the_point_mass_where_the_conv_net_cannot():
    """The point of the encoder: dm-control's point mass is a 2x2-pixel dot in a 64x64 frame (the 3 cm success
    radius is 3 pixels). Regressed from 600 rendered frames (400 steps at batch 64, 100 frames held out), its place
    comes out within the radius from the keypoints (2.4 cm when written), the strided conv net's outside it
    (3.9 cm)."""
    from uvpn_rl.envs.dmc import make_dmc_env

    env = make_dmc_env("point_mass", from_pixels=True, seed=0)
    gen = torch.Generator().manual_seed(0)
    q = torch.rand(700, 2, generator=gen) * 0.58 - 0.29
    px = env.observation_at(q.numpy(), key="pixels")
    errors = {}
    for name, net in (("keypoints", KeypointEncoder(2)), ("conv", ConvEncoder(2))):
        torch.manual_seed(1)
        opt = torch.optim.Adam(net.parameters(), 1e-3)
        for _ in range(400):
            idx = torch.randint(0, 600, (64,), generator=gen)
            loss = (net(px[idx]) - q[idx] * 10).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            errors[name] = (net(px[600:]) / 10 - q[600:]).norm(dim=-1).median().item()  # metres, held out
    assert errors["keypoints"] < 0.03 and errors["conv"] > 1.4 * errors["keypoints"], errors


def test_distance_value_keys_embed_and_cached_distance():
    v = DistanceValue(MLPEncoder(4, 3, hidden=(16,)), p=2, observation_key="o", goal_key=("x", "g"), out_key="V")
    assert v.in_keys == ["o", ("x", "g")] and v.out_keys == ["V"]
    o, g = torch.randn(6, 4), torch.randn(6, 4)
    td = v(TensorDict({"o": o, "x": {"g": g}}, [6]))
    assert td["V"].shape == (6,) and (td["V"] >= 0).all()
    phi_o, phi_g = v.embed(o), v.embed(g)
    torch.testing.assert_close(td["V"], (phi_o - phi_g).norm(dim=-1))
    # one query against all cached vertex embeddings (what the graph's heuristic search does)
    torch.testing.assert_close(v.distance_from_embeddings(phi_o[:1], phi_g), (phi_o[:1] - phi_g).norm(dim=-1))
    assert v.distance(o[0], o[0]).item() == 0.0  # unbatched inputs work too
    v1 = DistanceValue(MLPEncoder(4, 3, hidden=(16,)), p=1)
    torch.testing.assert_close(v1.distance(o, g), (v1.embed(o) - v1.embed(g)).abs().sum(-1))
    with pytest.raises(ValueError, match=r"observation has shape \(6, 4\) but goal has shape \(5, 4\)"):
        v.distance(o, g[:5])
    with pytest.raises(ValueError, match="p > 0"):
        DistanceValue(MLPEncoder(4, 3), p=0)


def test_local_metric_symmetric_and_keys():
    m = LocalMetric(MLPEncoder(4, 8, hidden=(16,)))
    assert m.in_keys == ["observation", ("next", "observation")] and m.out_keys == ["local_distance"]
    o, o2 = torch.randn(5, 4), torch.randn(5, 4)
    td = m(TensorDict({"observation": o, "next": {"observation": o2}}, [5]))
    torch.testing.assert_close(td["local_distance"], m.distance(o2, o))
    torch.testing.assert_close(td["local_distance"], m.distance_from_embeddings(m.embed(o), m.embed(o2)))


@pytest.mark.parametrize("cls,keys,out", [
    (AdvantageHead, ["observation", "goal"], "advantage"),
    (InverseModel, ["observation", ("next", "observation")], "inverse_logits"),
    (GoalPolicy, ["observation", "goal"], "logits"),
])
def test_pair_heads_shapes_and_default_keys(cls, keys, out):
    head = cls(4, 5, feature_dim=8, hidden=(16,))
    assert head.in_keys == keys and head.out_keys == [out]
    td = TensorDict({"observation": torch.randn(3, 2, 4), "goal": torch.randn(3, 2, 4),
                     "next": {"observation": torch.randn(3, 2, 4)}}, [3, 2])
    assert head(td)[out].shape == (3, 2, 5)
    with pytest.raises(ValueError, match="has shape"):
        head.scores(torch.randn(3, 4), torch.randn(2, 4))


def test_pair_head_with_pixel_encoder_and_factory():
    head = InverseModel(ConvEncoder(16), 4, hidden=(32,))
    x = torch.randint(0, 256, (2, 3, 64, 64), dtype=torch.uint8)
    assert head.scores(x, x).shape == (2, 4)
    head = AdvantageHead(functools.partial(make_encoder, "conv", (3, 64, 64), 8), 4, hidden=(16,))
    assert isinstance(head.encoder, ConvEncoder) and head.feature_dim == 8
    with pytest.raises(TypeError, match="encoder must be"):
        AdvantageHead("conv", 4)


def test_early_fusion_pair_heads_share_the_feature_api_and_check_shapes():
    """Early fusion: one encoder over the stacked pair. ``encode`` returns the observations, so the losses' shared-
    feature path (``scores_from_features(encode(x), encode(y))``) gives the same scores as ``scores(x, y)``."""
    x = torch.randint(0, 256, (2, 5, 3, 64, 64), dtype=torch.uint8)
    y = torch.randint(0, 256, (2, 5, 3, 64, 64), dtype=torch.uint8)
    head = InverseModel(PairEncoder((3, 64, 64), 16), 8, hidden=(32,), fusion="early")
    assert head.encoder.trunk.in_channels == 9 and head.encoder.trunk.coords is not None  # [x, y, y - x], CoordConv
    s = head.scores(x, y)
    assert s.shape == (2, 5, 8)
    z = head.encode(torch.stack([x, y]))
    torch.testing.assert_close(head.scores_from_features(z[0], z[1]), s)
    # the pooled uint8 path equals float frames in [0, 1]
    torch.testing.assert_close(head.scores(x.float() / 255, y.float() / 255), s, atol=1e-5, rtol=1e-5)
    state = AdvantageHead(4, 5, feature_dim=8, hidden=(16,), fusion="early")  # flat: an MLP on [x, y, y - x]
    assert isinstance(state.encoder, PairEncoder) and state.scores(torch.randn(3, 4), torch.randn(3, 4)).shape == (3, 5)
    with pytest.raises(ValueError, match="has shape"):
        head.scores(x[:1], y)
    with pytest.raises(ValueError, match=r"built for observations of shape \(3, 64, 64\)"):
        head.scores(x[..., :32, :32], y[..., :32, :32])
    with pytest.raises(ValueError, match="resolve 'auto'"):
        InverseModel(4, 8, fusion="auto")
    with pytest.raises(ValueError, match="unknown fusion 'mid'"):
        InverseModel(4, 8, fusion="mid")
    with pytest.raises(ValueError, match="downsample must be >= 1 and divide"):
        PairEncoder((3, 64, 64), 8, downsample=3)


def _maze_pixel_moves(n: int, seed: int):
    """One-move transitions of the pixel C-maze (3 random moves from n random starts): frames, next frames,
    actions, and whether the robot moved (a move into a wall may leave it in place)."""
    from torchrl.envs.utils import step_mdp

    from uvpn_rl.envs import MazeEnv

    env = MazeEnv("c_maze", batch_size=[n], obs_mode="pixels", seed=seed)
    g = torch.Generator().manual_seed(seed)
    td, out = env.reset(), []
    for _ in range(3):
        td["action"] = torch.randint(0, 8, (n,), generator=g)
        td = env.step(td)
        moved = (td["next", "position"] - td["position"]).norm(dim=-1) > 0.05
        out.append((td["pixels"], td["next", "pixels"], td["action"], moved))
        td = step_mdp(td)
    return [torch.cat(z) for z in zip(*out)]


@pytest.mark.slow
def test_early_fusion_inverse_model_learns_pixel_moves_that_the_siamese_one_does_not():
    """Learning quality: on maze frames (a move shifts the robot by about 6 pixels of 64), an inverse model over
    the stacked pair generalises to held-out moves within 1,000 small steps; the Siamese conv model has not left
    chance by then (measured: 0.65 / 0.20 held out after 1,200 steps)."""
    import torch.nn.functional as F

    x, y, a, _ = _maze_pixel_moves(512, 0)
    xt, yt, at, moved = _maze_pixel_moves(256, 1)
    xt, yt, at = xt[moved], yt[moved], at[moved]
    acc = {}
    for fusion, enc in (("early", PairEncoder((3, 64, 64), 32)), ("late", ConvEncoder(32))):
        torch.manual_seed(0)
        net = InverseModel(enc, 8, hidden=(64,), fusion=fusion)
        opt = torch.optim.Adam(net.parameters(), 1e-3)
        g = torch.Generator().manual_seed(2)
        for _ in range(1000):
            i = torch.randint(len(x), (64,), generator=g)
            loss = F.cross_entropy(net.scores(x[i], y[i]), a[i])
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            acc[fusion] = (net.scores(xt, yt).argmax(-1) == at).float().mean().item()
    assert acc["early"] >= 0.45, acc  # chance: 0.125
    assert acc["early"] >= acc["late"] + 0.2, acc


def test_uvpn_policy_argmax_and_sampling():
    head = AdvantageHead(4, 6, feature_dim=8, hidden=(16,))
    policy = UVPNPolicy(head, beta=3.0)
    td = TensorDict(observation=torch.randn(500, 4), goal=torch.randn(500, 4), batch_size=[500])
    with set_interaction_type(InteractionType.DETERMINISTIC):
        out = policy(td.clone())
    assert out["action"].dtype == torch.int64 and out["action"].shape == (500,)
    torch.testing.assert_close(out["logits"], 3.0 * out["advantage"])
    assert torch.equal(out["action"], out["advantage"].argmax(-1))
    # sampling follows softmax(beta * A): compare empirical frequencies on a single state
    one = TensorDict(observation=torch.randn(1, 4).expand(4000, 4), goal=torch.randn(1, 4).expand(4000, 4),
                     batch_size=[4000])
    with set_interaction_type(InteractionType.RANDOM):
        s = policy(one.clone())
    freq = torch.bincount(s["action"], minlength=6).float() / 4000
    torch.testing.assert_close(freq, torch.softmax(s["logits"][0], -1), atol=0.03, rtol=0)


def test_goal_policy_custom_keys_policy():
    head = GoalPolicy(4, 3, feature_dim=8, hidden=(16,), observation_key="obs", goal_key="target", out_key="scores")
    pol = make_categorical_policy(head, action_key=("agent", "action"), return_log_prob=True)
    out = pol(TensorDict(obs=torch.randn(7, 4), target=torch.randn(7, 4), batch_size=[7]))
    assert out["agent", "action"].shape == (7,) and "logits" in out.keys()
    with pytest.raises(ValueError, match="beta"):
        make_categorical_policy(head, beta=0.0)
