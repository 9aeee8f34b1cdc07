"""The batched point-mass Maze: specs, swept collision, non-stationary walls, rendering, geodesics, gym."""

import heapq
import math
import time

import hypothesis.strategies as st
import numpy as np
import pytest
import torch
import yaml
from hypothesis import given, settings
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from uvpn_rl.envs import GeodesicOracle, Layout, MazeEnv, load_layout
from uvpn_rl.envs.geodesic import GridGeodesic, occupancy_grid, segment_blocked
from uvpn_rl.envs.layout import LAYOUT_DIR


@pytest.mark.parametrize("obs_mode", ["state", "pixels", "both"])
@pytest.mark.parametrize("action_mode", ["discrete", "continuous"])
@pytest.mark.parametrize("layout", ["open", "c_maze", "four_rooms"])
def test_check_env_specs(obs_mode, action_mode, layout):
    env = MazeEnv(layout, batch_size=[3], obs_mode=obs_mode, action_mode=action_mode, image_size=32)
    check_env_specs(env, seed=0)


def test_seeded_reproducible():
    rollouts = []
    for _ in range(2):
        env = MazeEnv("c_maze", batch_size=[8], seed=3)
        torch.manual_seed(0)
        rollouts.append(env.rollout(30, break_when_any_done=False))
    assert torch.equal(rollouts[0]["next", "position"], rollouts[1]["next", "position"])
    assert torch.equal(rollouts[0]["goal_position"], rollouts[1]["goal_position"])


@pytest.mark.parametrize("slide", [False, True])
@pytest.mark.parametrize("layout", ["c_maze", "four_rooms"])
def test_no_wall_crossing_large_steps(layout, slide):
    """10^5 random continuous moves per case, up to 3x the arena width: no path segment enters a wall.

    Without sliding a move is one segment; with sliding it is the stopped segment then the slide along the
    wall, both checked.
    """
    from uvpn_rl.envs.geometry import sweep

    g = torch.Generator().manual_seed(0)
    for step in (0.3, 1.5, 6.0):
        env = MazeEnv(layout, batch_size=[500], action_mode="continuous", step_size=step, max_steps=10_000,
                      slide=slide)
        walls = env.walls.double().numpy()
        td = env.reset()
        for _ in range(67):
            a = (torch.rand(500, 2, generator=g) * 2 - 1) * step
            out = env.step(td.set("action", a))["next"]
            old, new = td["position"], out["position"]
            mid = sweep(old, a, env.walls, env.size, slide=False)
            for p, q in ((old, mid), (mid, new)):
                assert not segment_blocked(p.double().numpy(), q.double().numpy(), walls).any()
            assert env.in_free_space(new).all()
            if not slide:
                assert torch.equal(mid, new)
            td = out


def test_sliding_along_a_wall():
    env = MazeEnv("c_maze", batch_size=[1], step_size=0.1, slide=True)
    td = env.reset(TensorDict(position=torch.tensor([[0.3, 0.05 + 1e-3]]), goal_position=torch.tensor([[0.9, 0.9]]),
                              batch_size=[1]))
    south_east = torch.tensor([7])  # (cos -45, sin -45): into the wall's top face
    for _ in range(4):
        td = env.step(td.set("action", south_east))["next"]
    x, y = td["position"][0].tolist()
    assert x > 0.5 and y < 0.05  # slid east along the face (top at y = 0.05), then down past the wall's end
    stuck = MazeEnv("c_maze", batch_size=[1], step_size=0.1, slide=False)
    td = stuck.reset(TensorDict(position=torch.tensor([[0.3, 0.05 + 1e-3]]), goal_position=torch.tensor([[0.9, 0.9]]),
                                batch_size=[1]))
    td = stuck.step(td.set("action", south_east))["next"]
    assert td["position"][0, 0] == pytest.approx(0.3, abs=2e-3)


def test_wall_inserted_mid_episode_blocks_open_path():
    east = torch.zeros(1, dtype=torch.long)  # direction 0 = +x
    start = TensorDict(position=torch.tensor([[-0.4, 0.7]]), goal_position=torch.tensor([[0.8, 0.7]]), batch_size=[1])
    env = MazeEnv("c_maze", batch_size=[1], step_size=0.1, max_steps=50)
    td = env.reset(start.clone())
    for _ in range(6):
        td = env.step(td.set("action", east))["next"]
    assert td["position"][0, 0] > 0.05  # crossed x = 0: open in c_maze
    td = env.reset(start.clone())
    for i in range(6):
        if i == 2:  # switch to four rooms while the episode runs
            env.set_layout("four_rooms")
        td = env.step(td.set("action", east))["next"]
    assert td["position"][0, 0] < -0.05 + 1e-3  # stopped at the new separation (x = -0.05)
    assert td["step_count"].item() == 6 and not td["done"].item()


def test_add_walls_and_robot_can_leave_a_wall_dropped_on_it():
    env = MazeEnv("open", batch_size=[1])
    td = env.reset(TensorDict(position=torch.tensor([[0.0, 0.0]]), goal_position=torch.tensor([[0.9, 0.9]]),
                              batch_size=[1]))
    env.add_walls([[-0.2, -0.2, 0.2, 0.2]])
    for _ in range(4):
        td = env.step(td.set("action", torch.zeros(1, dtype=torch.long)))["next"]
    assert td["position"][0, 0] > 0.2 and env.in_free_space(td["position"]).all()


def test_success_done_reward():
    env = MazeEnv("open", batch_size=[2], step_size=0.1, max_steps=3)
    td = env.reset(TensorDict(position=torch.tensor([[0.0, 0.0], [0.0, 0.0]]),
                              goal_position=torch.tensor([[0.2, 0.0], [-0.9, 0.9]]), batch_size=[2]))
    td = env.step(td.set("action", torch.zeros(2, dtype=torch.long)))["next"]
    assert td["success"][0] and td["done"][0] and td["terminated"][0] and td["reward"][0] == 0
    assert not td["done"][1] and td["reward"][1] == -1
    for _ in range(2):
        td = env.step(td.set("action", torch.zeros(2, dtype=torch.long)))["next"]
    assert td["truncated"][1] and td["done"][1] and not td["terminated"][1]


def test_pixels_show_robot_where_state_says():
    env = MazeEnv("four_rooms", batch_size=[64], obs_mode="both", image_size=64)
    td = env.rollout(5, break_when_any_done=False)["next"][:, -1]
    for img, pos in zip(td["pixels"], td["position"]):
        blue = (img[2] == 255) & (img[0] == 0) & (img[1] == 0)
        rows, cols = blue.nonzero(as_tuple=True)
        assert len(rows) > 0
        px = 2 / 64
        x = -1 + (cols.float().mean() + 0.5) * px
        y = 1 - (rows.float().mean() + 0.5) * px
        assert abs(x - pos[0]) <= px and abs(y - pos[1]) <= px
    goal_img = td["goal_pixels"][0]
    assert not torch.equal(goal_img, td["pixels"][0])


def _brute_force_grid(free: np.ndarray, res: float) -> np.ndarray:
    """All-pairs 8-connected grid distances by a plain heapq Dijkstra (no corner cutting)."""
    n = free.shape[0]
    cells = [(i, j) for i in range(n) for j in range(n)]
    out = np.full((n * n, n * n), np.inf)
    for si, sj in cells:
        if not free[si, sj]:
            continue
        dist = {(si, sj): 0.0}
        pq = [(0.0, si, sj)]
        while pq:
            d, i, j = heapq.heappop(pq)
            if d > dist[(i, j)]:
                continue
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    a, b = i + di, j + dj
                    if (di or dj) and 0 <= a < n and 0 <= b < n and free[a, b]:
                        if di and dj and not (free[i, b] and free[a, j]):
                            continue
                        nd = d + res * math.hypot(di, dj)
                        if nd < dist.get((a, b), np.inf):
                            dist[(a, b)] = nd
                            heapq.heappush(pq, (nd, a, b))
        for (i, j), d in dist.items():
            out[si * n + sj, i * n + j] = d
    return out


def test_grid_geodesic_equals_brute_force_on_small_grids():
    rng = np.random.default_rng(0)
    for _ in range(5):
        n, res = 6, 2.0 / 6
        walls = []
        for i, j in zip(*np.nonzero(rng.random((n, n)) < 0.25)):
            x0, y0 = -1 + j * res, -1 + i * res
            walls.append([x0, y0, x0 + res, y0 + res])
        layout = Layout(walls=tuple(map(tuple, walls)))
        grid = GridGeodesic(layout, resolution=res)
        free = occupancy_grid(layout, res)
        ref = _brute_force_grid(free, res)
        centers = grid.cell_center(np.arange(n * n))
        ok = free.reshape(-1)
        a, b = np.meshgrid(np.nonzero(ok)[0], np.nonzero(ok)[0], indexing="ij")
        d = grid.distance(centers[a.reshape(-1)], centers[b.reshape(-1)])
        np.testing.assert_allclose(d, np.maximum(ref[a.reshape(-1), b.reshape(-1)],
                                                 np.linalg.norm(centers[a.reshape(-1)] - centers[b.reshape(-1)],
                                                                axis=-1)), rtol=1e-5)


@pytest.mark.parametrize("layout", ["open", "c_maze", "four_rooms"])
def test_exact_geodesic_against_grid_and_euclid(layout):
    env = MazeEnv(layout, batch_size=[1], seed=1)
    p, q = (env.sample_free(400, clearance=0.03).double().numpy() for _ in range(2))
    exact = GeodesicOracle.for_layout(layout).distance(p, q)
    grid = GridGeodesic(layout, resolution=0.01).distance(p, q)
    euclid = np.linalg.norm(p - q, axis=-1)
    assert np.isfinite(exact).all()
    assert (exact >= euclid - 1e-9).all()
    cell = 0.01 * math.sqrt(2)
    assert (exact <= grid + 2 * cell).all()  # a grid path is a free path: never shorter than the geodesic
    assert (grid <= exact * (1 + (math.sqrt(2) - 1) / 2) + 2 * cell).all()  # octile bound (4-8% over)
    if layout == "open":
        np.testing.assert_allclose(exact, euclid)
    # symmetric, and the triangle inequality holds
    o = GeodesicOracle.for_layout(layout)
    r = env.sample_free(400, clearance=0.03).double().numpy()
    np.testing.assert_allclose(o.distance(q, p), exact)
    assert (o.distance(p, r) <= exact + o.distance(q, r) + 1e-9).all()


def test_c_maze_geodesic_known_value():
    d = GeodesicOracle.for_layout("c_maze").distance(np.array([-0.5, 0.5]), np.array([-0.5, -0.5]))
    # around the wall's end: (-0.5, 0.5) -> corner (0.5, 0.05) -> (0.5, -0.05) -> (-0.5, -0.5); the wall is 0.1 thick
    assert d == pytest.approx(2 * math.hypot(1.0, 0.45) + 0.1, rel=1e-5)
    assert MazeEnv("c_maze").geodesic_oracle().distance(torch.zeros(2) + 0.6, torch.zeros(2) - 0.6).item() > 1.6


def test_bad_input_errors():
    with pytest.raises(ValueError, match="unknown maze layout 'nope'"):
        MazeEnv("nope")
    with pytest.raises(ValueError, match=r"wall \[0.5, 0.5, 1.5, 0.6\] lies outside"):
        load_layout({"walls": [[0.5, 0.5, 1.5, 0.6]]})
    with pytest.raises(ValueError, match="x0 < x1"):
        load_layout([[0.5, 0.0, 0.1, 0.2]])
    with pytest.raises(ValueError, match="image_size must be an int >= 16.*8"):
        MazeEnv(image_size=8, obs_mode="pixels")
    env = MazeEnv("c_maze", batch_size=[2])
    with pytest.raises(ValueError, match=r"goal position \[0.0, 0.0\] \(batch element 0\) is inside a wall"):
        env.reset(TensorDict(goal_position=torch.tensor([[0.0, 0.0], [0.5, 0.5]]), batch_size=[2]))
    with pytest.raises(ValueError, match=r"start position \[0.5, 1.5\] \(batch element 1\) is outside the arena"):
        env.reset(TensorDict(position=torch.tensor([[0.5, 0.5], [0.5, 1.5]]), batch_size=[2]))
    td = env.reset()
    with pytest.raises(ValueError, match="action 9 is outside the action set"):
        env.step(td.clone().set("action", torch.tensor([0, 9])))
    with pytest.raises(ValueError, match="discrete action must have shape"):
        env.step(td.clone().set("action", torch.tensor([[0, 1], [1, 2]])))
    with pytest.raises(ValueError, match="unknown obs_mode 'rgb'"):
        MazeEnv(obs_mode="rgb")
    with pytest.raises(ValueError, match="not in free space"):
        GeodesicOracle.for_layout("c_maze").distance(np.array([0.0, 0.0]), np.array([0.5, 0.5]))


def test_gymnasium_adapter_check_env():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    for mode in ("state", "pixels"):
        env = gym.make("uvpn_rl/PointMaze-v0", obs_mode=mode, image_size=32)
        check_env(env.unwrapped, skip_render_check=True)
        obs, info = env.reset(seed=0, options={"goal_position": [0.5, 0.5]})
        assert np.allclose(info["goal_position"], [0.5, 0.5])


_LAYOUT_BYTES = (LAYOUT_DIR / "c_maze.yaml").read_bytes()
_YAML_LEAVES = st.none() | st.booleans() | st.integers(-10**30, 10**30) | st.floats() | st.text(max_size=8)
_YAML_VALUES = st.recursive(_YAML_LEAVES, lambda kids: st.lists(kids, max_size=5)
                            | st.dictionaries(st.text(max_size=6), kids, max_size=4), max_leaves=20)


@settings(max_examples=200, deadline=None)
@given(cut=st.integers(0, len(_LAYOUT_BYTES)), flips=st.lists(st.tuples(st.integers(0, len(_LAYOUT_BYTES) - 1),
                                                                        st.integers(0, 255)), max_size=6))
def test_fuzzed_layout_files_load_or_fail_naming_the_file(tmp_path_factory, cut, flips):
    data = bytearray(_LAYOUT_BYTES[:cut] if cut < len(_LAYOUT_BYTES) else _LAYOUT_BYTES)
    for i, b in flips:
        if i < len(data):
            data[i] = b
    _check_layout_file(tmp_path_factory.mktemp("layout") / "mutated.yaml", bytes(data))


@settings(max_examples=120, deadline=None)
@given(doc=st.dictionaries(st.sampled_from(["walls", "size", "name", "extra"]), _YAML_VALUES, max_size=4)
       | _YAML_VALUES)
def test_layout_files_of_any_yaml_structure_load_or_fail_naming_the_file(tmp_path_factory, doc):
    _check_layout_file(tmp_path_factory.mktemp("layout") / "doc.yaml", yaml.safe_dump(doc).encode())


def _check_layout_file(path, data: bytes):
    path.write_bytes(data)
    t0 = time.perf_counter()
    try:
        layout = load_layout(str(path))
    except ValueError as e:
        assert str(path) in str(e) and "\n" not in str(e).strip()
    else:
        assert isinstance(layout, Layout) and all(len(w) == 4 for w in layout.walls)
    assert time.perf_counter() - t0 < 5
