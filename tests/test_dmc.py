"""Goal-conditioned dm-control envs: specs, goals, success, pixels, seeding, bad input."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from uvpn_rl.envs.dmc import GoalDMControlEnv, make_dmc_env


@pytest.mark.parametrize("domain", ["point_mass", "reacher"])
@pytest.mark.parametrize("from_pixels", [False, True])
def test_check_env_specs(domain, from_pixels):
    env = make_dmc_env(domain, from_pixels=from_pixels, seed=0)
    check_env_specs(env)
    td = env.rollout(5, break_when_any_done=False)
    obs_key = "pixels" if from_pixels else "observation"
    goal_key = "goal_pixels" if from_pixels else "goal"
    assert td[obs_key].shape[1:] == td[goal_key].shape[1:]
    if from_pixels:
        assert td["pixels"].dtype == torch.uint8 and td["pixels"].shape == (5, 3, 64, 64)
    else:
        assert td["observation"].dtype == torch.float32
    assert td["action"].dtype == torch.int64 and td["action"].shape == (5,)
    assert td["next", "reward"].shape == (5, 1) and td["next", "success"].dtype == torch.bool
    assert td["position"].shape == td["goal_position"].shape == (5, 2)
    # the goal is fixed within an episode
    assert (td["goal_position"] == td["goal_position"][0]).all()


def test_check_env_specs_continuous_and_state_with_pixels():
    env = make_dmc_env("point_mass", discrete=False, seed=0)
    check_env_specs(env)
    env = make_dmc_env("reacher", from_pixels=True, pixels_only=False, image_size=32, seed=0)
    check_env_specs(env)
    assert {"observation", "goal", "pixels", "goal_pixels"} <= set(env.reset().keys())


@pytest.mark.parametrize("domain", ["point_mass", "reacher"])
def test_success_when_physics_at_goal(domain):
    env = make_dmc_env(domain, seed=1)
    td = env.reset()
    assert not td["success"].item()
    far = env.step(td.set("action", torch.tensor(0)))["next"]
    assert not far["success"].item() and far["reward"].item() == -1.0 and not far["done"].item()
    env.set_physics_qpos(env.goal_qpos)
    out = env.step(far.set("action", torch.tensor(0)))["next"]
    assert torch.dist(out["position"], out["goal_position"]) < env.radius
    assert out["success"].item() and out["terminated"].item() and out["done"].item()
    assert out["reward"].item() == 0.0 and not out["truncated"].item()


@pytest.mark.parametrize("domain", ["point_mass", "reacher"])
def test_goal_is_observation_of_goal_state(domain):
    env = make_dmc_env(domain, from_pixels=True, pixels_only=False, image_size=32, seed=2)
    first = env.reset()
    q = env.goal_qpos
    td = env.reset(TensorDict({"init_qpos": torch.as_tensor(q), "desired_goal_qpos": torch.as_tensor(q)}))
    assert td["success"].item() and not td["done"].item()
    torch.testing.assert_close(td["observation"], td["goal"])
    torch.testing.assert_close(td["position"], td["goal_position"])
    assert torch.equal(td["pixels"], td["goal_pixels"])
    torch.testing.assert_close(td["goal_position"], first["goal_position"])


def test_requested_goal_position():
    env = make_dmc_env("point_mass", seed=0)
    td = env.reset(desired_goal_position=torch.tensor([0.1, -0.2]))
    torch.testing.assert_close(td["goal_position"], torch.tensor([0.1, -0.2]))
    torch.testing.assert_close(td["goal"], torch.tensor([0.1, -0.2, 0.0, 0.0]))
    env = make_dmc_env("reacher", seed=0)
    for xy in ([0.15, 0.05], [-0.1, -0.12], [0.0, 0.2]):
        td = env.reset(TensorDict({"desired_goal_position": torch.tensor(xy)}))
        # inverse kinematics, checked by MuJoCo's own forward kinematics
        torch.testing.assert_close(td["goal_position"], torch.tensor(xy), atol=1e-5, rtol=0)


def test_pixels_follow_the_point_mass():
    env = make_dmc_env("point_mass", from_pixels=True, seed=0)
    env.reset(init_qpos=[0.0, 0.0])

    def where_is_the_mass(x, y):
        env.set_physics_qpos([x, y])
        img = env._render().int()
        mask = img[0] > img[2] + 40  # the orange mass on the blue floor
        assert mask.any()
        rows, cols = torch.nonzero(mask, as_tuple=True)
        return rows.float().mean().item(), cols.float().mean().item()

    r_left, c_left = where_is_the_mass(-0.2, 0.0)
    r_right, c_right = where_is_the_mass(0.2, 0.0)
    r_up, c_up = where_is_the_mass(0.0, 0.2)
    assert c_left < 32 - 10 and c_right > 32 + 10 and abs(r_left - r_right) < 2  # image x = world x
    assert r_up < 32 - 10  # image rows go down, world y goes up

    # stepping east moves the rendered mass to the right
    td = env.reset(init_qpos=[-0.1, 0.0])
    start = td["pixels"].clone()
    east = torch.tensor(0)
    for _ in range(40):
        td = env.step(td.set("action", east))["next"]
    assert td["position"][0] > -0.1 + 0.02
    assert not torch.equal(start, td["pixels"])

    # close frees the renderer (an OpenGL context and its render thread) now, not at interpreter exit
    assert env.physics._contexts is not None
    env.close()
    assert env.is_closed and env.physics._contexts is None
    env.close()  # a second close is a no-op


def test_seeded_and_reproducible():
    actions = torch.randint(8, (30,), generator=torch.Generator().manual_seed(0))

    def run(seed):
        env = make_dmc_env("reacher", seed=seed)
        td, obs = env.reset(), []
        for a in actions:
            td = env.step(td.set("action", a))["next"]
            obs.append(td["observation"])
        return td["goal"], torch.stack(obs)

    g1, o1 = run(7)
    g2, o2 = run(7)
    g3, _ = run(8)
    assert torch.equal(g1, g2) and torch.equal(o1, o2)
    assert not torch.equal(g1, g3)


def test_truncated_after_max_steps():
    env = make_dmc_env("point_mass", max_steps=4, seed=0)
    td = env.rollout(10, break_when_any_done=True)
    assert td.shape == (4,)
    assert td["next", "truncated"][-1].item() and not td["next", "terminated"][-1].item()


def test_bad_input():
    with pytest.raises(ValueError, match="cartpole"):
        make_dmc_env("cartpole")
    with pytest.raises(ValueError, match="hard"):
        make_dmc_env("reacher", "hard")
    with pytest.raises(ValueError, match="image_size=8"):
        make_dmc_env("point_mass", from_pixels=True, image_size=8)
    with pytest.raises(ValueError, match="num_directions=4"):
        make_dmc_env(num_directions=4)
    env = make_dmc_env("point_mass", seed=0)
    td = env.reset()
    for bad in (8, -1):
        with pytest.raises(ValueError, match=f"action index {bad}"):
            env.step(td.clone().set("action", torch.tensor(bad)))
    goal = td["goal_position"].clone()
    with pytest.raises(ValueError, match="0.5"):
        env.reset(desired_goal_position=[0.5, 0.0])
    with pytest.raises(ValueError, match="not reachable"):
        make_dmc_env("reacher", seed=0).reset(desired_goal_position=[0.3, 0.0])
    # a rejected request leaves the episode as it was
    assert isinstance(env, GoalDMControlEnv)
    assert torch.equal(env.step(td.set("action", torch.tensor(1)))["next", "goal_position"], goal)


# ----------------------------------------------------------------------------- the ground truth (evaluation only)
from uvpn_rl.envs.dmc_reference import dmc_reference, octagon_distance  # noqa: E402


def test_octagon_distance():
    z = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 0.5], [3.0, 0.0]])
    d = octagon_distance(z, np.array([1.0, 1.0, 1.0, 0.0]))
    np.testing.assert_allclose(d, [0.0, 1.0, 0.0, 3.0], atol=1e-12)


def test_point_mass_reference_zero_at_goal_and_monotone():
    ref = dmc_reference("point_mass", 0.03)
    start = np.zeros((6, 2))
    goal = np.array([[0.01, 0.0], [0.05, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.0], [0.5, 0.0]])
    t = ref.control_steps(start, goal)
    assert t[0] == 0 and np.all(np.diff(t) > 0)
    # diagonal bearings use a full-speed action, bearings between two actions are slower per metre
    diag = ref.control_steps(np.zeros((1, 2)), np.array([[0.2, 0.2]]) / np.sqrt(2))
    between = ref.control_steps(np.zeros((1, 2)), 0.2 * np.array([[np.cos(np.pi / 8), np.sin(np.pi / 8)]]))
    assert diag == t[3] and between > t[3]
    # a start velocity toward the goal helps, away from it hurts
    toward = ref.control_steps(np.zeros((1, 2)), goal[3:4], np.array([[0.1, 0.0]]))
    away = ref.control_steps(np.zeros((1, 2)), goal[3:4], np.array([[-0.1, 0.0]]))
    assert toward < t[3] < away


@pytest.mark.parametrize("action,goal", [(0, [0.2, 0.0]), (1, [0.15, 0.15]), (6, [0.0, -0.25])])
def test_point_mass_reference_matches_the_physics(action, goal):
    """Pushing straight at the goal along an action direction is optimal: the physics needs the reference's
    control steps (within one), and the env's action repeat divides them."""
    ref = dmc_reference("point_mass", 0.03)
    expect = ref.control_steps(np.zeros((1, 2)), np.array([goal]))[0]
    for repeat in (1, 8):
        env = make_dmc_env("point_mass", action_repeat=repeat, max_steps=1000, seed=0)
        td = env.reset(init_qpos=[0.0, 0.0], desired_goal_position=goal)
        for n in range(1, 1000):
            td = env.step(td.set("action", torch.tensor(action)))["next"]
            if td["success"].item():
                break
        assert td["success"].item()
        assert n == env.reference_steps(np.zeros((1, 2)), np.array([goal]))[0]
        if repeat == 1:
            assert abs(n - expect) <= 1


def test_reacher_reference():
    env = make_dmc_env("reacher", seed=0)
    ref = env.reference()
    q = np.array([[0.3, 1.0], [-2.0, -0.5]])
    np.testing.assert_allclose(ref.fingertip(q), env.effector_position(q), atol=1e-5)
    start = np.zeros((4, 2))
    # goals along the shoulder's circle (wrist straight): zero at the start, monotone in the angle; at most the
    # shoulder's turn less the success disk (the shoulder alone gets there), at least that over 1.5 (the fingertip's
    # bearing q1 + q2 / 2 turns at most 1.5x the Chebyshev step when both joints move)
    angles = np.array([0.0, 0.5, 1.0, 2.0])
    goals = np.stack([angles, np.zeros(4)], -1)
    d = ref.joint_distance(start, env.effector_position(goals))
    assert d[0] == 0 and np.all(np.diff(d) > 0)
    slack = 2 * np.arcsin(env.radius / (2 * 0.24))  # the disk's angular half-width at full reach
    tol = np.radians(1.5)
    assert np.all(d[1:] <= angles[1:] - slack + tol) and np.all(d[1:] >= (angles[1:] - 2 * slack) / 1.5 - tol)
    # the shoulder wraps: -3 rad is as far as 3 rad from pi
    w = ref.joint_distance(np.array([[np.pi - 0.01, 0.0]]), env.effector_position(np.array([[-np.pi + 1.0, 0.0]])))
    assert w[0] < 1.0


@pytest.mark.parametrize("domain", ["point_mass", "reacher"])
def test_dmc_eval_pairs_need_navigation(domain):
    from uvpn_rl.trainers.evaluation import DMC_MIN_STEPS, dmc_eval_pairs

    env = make_dmc_env(domain, action_repeat=4, seed=0)
    s, g = dmc_eval_pairs(env, 20, seed=3, max_steps=100)
    s2, g2 = dmc_eval_pairs(env, 20, seed=3, max_steps=100)
    assert torch.equal(s, s2) and torch.equal(g, g2)  # seeded
    assert not torch.equal(dmc_eval_pairs(env, 20, seed=4, max_steps=100)[0], s)
    steps = env.reference_steps(s.numpy(), g.numpy())
    assert np.all(steps >= DMC_MIN_STEPS) and np.all(steps <= 100)
    # not within reach at the start: the env agrees the start does not succeed
    td = env.reset(TensorDict({"init_qpos": s[0], "desired_goal_qpos": g[0]}))
    assert not td["success"].item()
    obs = env.observation_at(s[:3])
    assert obs.shape == (3, env.observation_spec["observation"].shape[-1]) and torch.all(obs[:, -2:] == 0)


def test_frame_stack_shows_the_motion_and_goals_at_rest():
    """``frame_stack=2``: the renders of the last two env steps, oldest first; the first render repeated at reset;
    the goal (at rest) its render twice; ``observation_at`` stacks at rest; bad values name themselves."""
    env = make_dmc_env("point_mass", from_pixels=True, frame_stack=2, action_repeat=8, seed=0)
    check_env_specs(env)
    td = env.reset(init_qpos=[-0.1, 0.0], desired_goal_position=[0.2, 0.1])
    px, goal = td["pixels"], td["goal_pixels"]
    assert px.shape == goal.shape == (6, 64, 64)
    assert torch.equal(px[:3], px[3:]) and torch.equal(goal[:3], goal[3:])
    prev = px[3:].clone()
    east = torch.tensor(0)
    for _ in range(4):
        td = env.step(td.set("action", east))["next"]
        assert torch.equal(td["pixels"][:3], prev)  # the older frame is the last step's render
        prev = td["pixels"][3:].clone()
    assert not torch.equal(td["pixels"][:3], td["pixels"][3:])  # moving: the two frames differ
    at = env.observation_at(torch.tensor([[0.2, 0.1]]), "pixels")
    assert at.shape == (1, 6, 64, 64) and torch.equal(at[0], goal)
    assert env.observation_at(torch.zeros(0, 2), "pixels").shape == (0, 6, 64, 64)
    with pytest.raises(ValueError, match="frame_stack=0"):
        make_dmc_env("point_mass", from_pixels=True, frame_stack=0)
    with pytest.raises(ValueError, match="frame_stack=2 needs pixel"):
        make_dmc_env("point_mass", frame_stack=2)


def test_frame_stack_config_must_agree():
    from uvpn_rl.trainers.config import load_config

    base = {"env": {"kind": "dmc", "obs_mode": "pixels", "num_envs": 1, "frame_stack": 2}}
    cfg = load_config({**base, "algo": {"goal_rest_frames": 2}, "planner": {"target_rest_frames": 2}})
    assert cfg.env.frame_stack == 2
    with pytest.raises(ValueError, match=r"algo.goal_rest_frames=3 does not match env.frame_stack=2"):
        load_config({**base, "algo": {"goal_rest_frames": 3}})
    with pytest.raises(ValueError, match=r"env.frame_stack=2 needs env.kind=dmc with obs_mode=pixels"):
        load_config({"env": {"kind": "dmc", "num_envs": 1, "frame_stack": 2}})


@pytest.mark.parametrize("option", ["dmc_point_mass", "dmc_reacher", "dmc_point_mass_pixels", "dmc_reacher_pixels"])
def test_dmc_options_keep_the_task(option):
    """The measured options change how the agent acts and learns, never the task: success radius (the domain's
    default), episode and evaluation lengths in env steps, and evaluation stays within dm-control's 20 s episodes."""
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    from uvpn_rl.trainers.config import load_config, register_configs

    register_configs()
    with initialize_config_module(config_module="uvpn_rl.conf", version_base="1.3"):
        raw = OmegaConf.to_container(compose(config_name="config", overrides=[f"env={option}"]), resolve=True)
    raw.pop("hydra", None)
    cfg = load_config(raw)
    assert cfg.env.success_radius is None and cfg.env.max_steps == 200 and cfg.eval.max_steps == 100
    assert cfg.eval.max_steps * cfg.env.action_repeat * 0.02 <= 20.0 + 1e-9
    if not option.endswith("_pixels"):  # the plan follower's targets at rest: the velocity dims of the state
        assert cfg.planner.target_rest_dims == ([2, 3] if "point_mass" in option else [])


def test_plan_follower_targets_at_rest():
    """``target_rest_dims`` zeroes those dims of the low-level target (the vertex observation), nothing else."""
    from tensordict.nn import TensorDictModule

    from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph
    from uvpn_rl.planners import GraphPlanner, PlanFollowingPolicy

    seen = {}

    def scores(o, t):
        seen["target"] = t.clone()
        return torch.zeros(o.shape[0], 8)

    low = TensorDictModule(scores, in_keys=["observation", "target"], out_keys=["scores"])
    obs = torch.tensor([[0.0, 0.0, 0.05, 0.0], [0.01, 0.0, 0.05, 0.02], [0.02, 0.0, 0.04, 0.01]])
    graph = EpisodicMemoryGraph(8, max_degree=4, r_max=1.5, num_masks=1, trajectory_edges=False)
    w = DensityEvictionWriter()
    w.register_storage(graph)
    w.extend(TensorDict(observation=obs, embedding=obs[:, :2] * 100, batch_size=[3]))
    planner = GraphPlanner(graph, lambda o: o[..., :2] * 100, priority="dijkstra")
    for dims, expect_vel in (((), True), ((2, 3), False)):
        pol = PlanFollowingPolicy(planner, low, num_envs=1, horizon=5.0, target_rest_dims=dims)
        td = TensorDict({"observation": obs[:1].clone(), "goal": torch.tensor([[0.02, 0.0, 0.0, 0.0]])},
                        batch_size=[1])
        pol(td)
        t = seen["target"][0]
        torch.testing.assert_close(t[:2], obs[2, :2])
        assert bool((t[2:] != 0).any()) is expect_vel


def test_plan_follower_targets_of_stacked_frames_at_rest():
    """``target_rest_frames=2``: a target of two stacked frames becomes its latest frame twice."""
    from tensordict.nn import TensorDictModule

    from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph
    from uvpn_rl.planners import GraphPlanner, PlanFollowingPolicy

    seen = {}

    def scores(o, t):
        seen["target"] = t.clone()
        return torch.zeros(o.shape[0], 8)

    low = TensorDictModule(scores, in_keys=["pixels", "target"], out_keys=["scores"])
    frames = torch.randint(0, 255, (3, 6, 8, 8), dtype=torch.uint8)
    graph = EpisodicMemoryGraph(8, max_degree=4, r_max=1.5, num_masks=1, trajectory_edges=False)
    w = DensityEvictionWriter()
    w.register_storage(graph)
    pos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    w.extend(TensorDict(pixels=frames, embedding=pos, batch_size=[3]))
    lookup = {bytes(f.numpy()): p for f, p in zip(frames, pos)}

    def embed(o):
        return torch.stack([lookup.get(bytes(x.numpy()), torch.tensor([2.0, 0.0])) for x in o.reshape(-1, 6, 8, 8)])

    planner = GraphPlanner(graph, embed, priority="dijkstra", observation_key="pixels", goal_key="goal_pixels",
                           vertex_observation_key="pixels")
    for k, rest in ((1, False), (2, True)):
        pol = PlanFollowingPolicy(planner, low, num_envs=1, horizon=5.0, target_rest_frames=k)
        td = TensorDict({"pixels": frames[:1].clone(), "goal_pixels": frames[2:].clone()}, batch_size=[1])
        pol(td)
        t = seen["target"][0]
        expect = torch.cat([frames[2, 3:], frames[2, 3:]]) if rest else frames[2]
        assert torch.equal(t, expect.to(t.dtype))


def test_collected_dmc_steps_become_trajectory_edges():
    """dm-control emits ``step_count`` (0 at reset), so the states a collector stores in the graph are linked along
    their episode by trajectory edges carrying the action taken, as on the Maze."""
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler
    from uvpn_rl.trainers.memory import Memory

    env = make_dmc_env("point_mass", max_steps=12, action_repeat=8, seed=0)
    collector = Collector(env, env.rand_action, frames_per_batch=30, total_frames=30)
    batch = next(iter(collector))
    collector.shutdown()
    assert torch.equal(batch["next", "step_count"], batch["step_count"] + 1)
    graph = EpisodicMemoryGraph(64, max_degree=4, r_max=0.0, num_masks=1)  # r_max 0: no metric edges at all
    memory = Memory(TensorDictReplayBuffer(storage=graph, writer=DensityEvictionWriter()),
                    TensorDictReplayBuffer(storage=LazyTensorStorage(64)), GoalPairSampler(return_path=True))
    memory.store(batch, lambda o: o[..., :2] * 100.0)
    src, dst, _, act = graph.edge_list(kind="trajectory")
    # 30 frames in episodes of 12 steps: 12 + 12 + 6 states, 11 + 11 + 5 walked transitions
    assert src.numel() == 27
    obs = graph.vertex_data("observation", torch.arange(graph.num_vertices))
    for u, v, a in zip(src.tolist(), dst.tolist(), act.tolist()):
        row = int(torch.nonzero((batch["observation"] == obs[u]).all(-1))[0])
        assert torch.equal(batch["next", "observation"][row], obs[v]) and batch["action"][row].item() == a
    # a batch that cannot say which states follow each other is stored, with a warning naming the missing key
    with pytest.warns(UserWarning, match=r"no 'step_count': its rows enter the graph without trajectory edges"):
        memory.store(batch.exclude("step_count"), lambda o: o[..., :2] * 100.0)
    assert graph.num_vertices == 60 and graph.num_edges(kind="trajectory") == 27
