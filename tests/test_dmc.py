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
