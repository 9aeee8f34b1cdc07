"""Any goal-conditioned gymnasium env as a uvpn_rl domain: :class:`GoalGymEnv`.

A thin TorchRL :class:`~torchrl.envs.EnvBase` over one gymnasium env that caches the goal of each reset and writes
the keys every uvpn_rl env writes (``observation``, ``goal``, ``position``, ``goal_position``, ``success``,
``step_count``, reward ``success - 1``, ``done`` / ``terminated`` / ``truncated``), so that the trainer, the planners
and the evaluation use it as they use the shipped envs.

Where the goal comes from (``goal_key``): the reset ``info`` (OGBench: ``info["goal"]``, an observation of the
goal), or a key of a dict observation that holds a goal observation of the observation's shape. Success comes from
the step ``info`` (``success_key``, else ``"is_success"``). An env that gives neither a goal nor a success flag is
refused with an error that names what it does give.

Actions follow the env's ``Box`` action space: ``action_mode="continuous"`` passes actions through, clipped to the
bounds (OGBench's point mazes do not clip); ``action_mode="discrete"`` (what the trainer's heads emit) is a table
of ``num_directions`` unit directions in the first two action dimensions, scaled to the bounds, so that every
action the agent takes is one the env's own spec allows.

OGBench's mazes (``pointmaze-{medium,large,giant}-v0`` and the dataset names ``pointmaze-*-navigate-v0``,
``pointmaze-*-stitch-v0``; the ``[ogbench]`` extra) get more: ``reset`` with a ``"task_id"`` entry (1..5) runs the
benchmark's evaluation task (its start and goal noise drawn from numpy's global generator, as the benchmark
does); any other reset draws a start and a goal uniformly over the free cells with the env's own seeded generator
(the benchmark's ``±1`` noise within the cell), so online training and its goals never touch the global RNG;
``"init_position"`` / ``"desired_goal_position"`` entries request positions. :meth:`GoalGymEnv.geodesic_oracle`
gives the shortest-path distance between positions through the maze's free cells (evaluation only).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

__all__ = ["GoalGymEnv", "ogbench_env_name", "RESET_TASK_ID", "RESET_INIT_POSITION",
           "RESET_GOAL_POSITION"]

#: Reset-time request keys (tensordict entries or keyword arguments of ``reset``).
RESET_TASK_ID = "task_id"
RESET_INIT_POSITION = "init_position"
RESET_GOAL_POSITION = "desired_goal_position"

_OGBENCH_PREFIXES = ("pointmaze-", "antmaze-", "humanoidmaze-", "antsoccer-")
_DATASET_KINDS = ("navigate", "stitch", "explore", "teleport", "arena")


def ogbench_env_name(name: str) -> str:
    """The OGBench env id of a dataset name (``pointmaze-large-navigate-v0`` -> ``pointmaze-large-v0``); an env id
    is returned as is."""
    parts = name.split("-")
    if len(parts) >= 4 and parts[-2] in _DATASET_KINDS:
        return "-".join(parts[:-2] + parts[-1:])
    return name


def _is_ogbench(name: str) -> bool:
    return isinstance(name, str) and name.startswith(_OGBENCH_PREFIXES)


def _make_gymnasium(name: str):
    if _is_ogbench(name):
        try:
            import ogbench  # noqa: F401  (registers its envs with gymnasium)
        except ImportError as e:
            raise ImportError(f"env.name={name!r} is an OGBench env: pip install 'uvpn_rl[ogbench]'") from e
    import gymnasium

    try:
        return gymnasium.make(ogbench_env_name(name) if _is_ogbench(name) else name)
    except gymnasium.error.Error as e:
        raise ValueError(f"env.name={name!r}: gymnasium cannot make it ({e})") from e


class GoalGymEnv(EnvBase):
    """A goal-conditioned gymnasium env as a TorchRL env with uvpn_rl's keys (see the module doc).

    Args:
        env: a gymnasium env id (OGBench names included) or a built ``gymnasium.Env``.
        action_mode: ``"discrete"`` (a table of ``num_directions`` directions) or ``"continuous"`` (the env's
            ``Box``, clipped to its bounds).
        num_directions: size of the discrete table (unit directions ``2 pi k / n`` in the first two action dims,
            scaled to the bounds).
        max_steps: steps before ``truncated`` (default: the env spec's ``max_episode_steps``, else 1000).
        goal_key: where the goal observation is (reset info key or dict-observation key).
        success_key: the step info key of the success flag (``"is_success"`` is tried too).
        position_dims: the observation dims that make ``position`` (the maze's ``x, y``).
        step_size: length of one move in position units (default: OGBench point mazes 0.2, the move of a unit
            action; else 1.0), the unit in which the evaluation reports geodesics.
        seed: seeds the env and the generator of training starts and goals.
    """

    def __init__(self, env: Any = "pointmaze-medium-v0", *, action_mode: str = "discrete", num_directions: int = 8,
                 max_steps: int | None = None, goal_key: str = "goal", success_key: str = "success",
                 position_dims: Sequence[int] = (0, 1), step_size: float | None = None, seed: int | None = None,
                 device: Any = "cpu") -> None:
        if action_mode not in ("discrete", "continuous"):
            raise ValueError(f"action_mode must be 'discrete' or 'continuous', got {action_mode!r}")
        if isinstance(num_directions, bool) or not isinstance(num_directions, int) or num_directions < 2:
            raise ValueError(f"num_directions must be an int >= 2, got {num_directions!r}")
        if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1):
            raise ValueError(f"max_steps must be None or an int >= 1, got {max_steps!r}")
        if step_size is not None and not (math.isfinite(step_size) and step_size > 0):
            raise ValueError(f"step_size must be None or a finite number > 0, got {step_size!r}")
        super().__init__(device=device, batch_size=torch.Size([]))
        self.name = env if isinstance(env, str) else getattr(getattr(env, "spec", None), "id", type(env).__name__)
        self._env = _make_gymnasium(env) if isinstance(env, str) else env
        self._u = self._env.unwrapped
        self.is_ogbench_maze = all(hasattr(self._u, a) for a in ("maze_map", "task_infos", "ij_to_xy", "set_xy"))
        self.discrete = action_mode == "discrete"
        self.goal_key, self.success_key = str(goal_key), str(success_key)
        self.position_dims = [int(d) for d in position_dims]
        spec_steps = getattr(getattr(self._env, "spec", None), "max_episode_steps", None)
        self.max_steps = int(max_steps) if max_steps is not None else int(spec_steps or 1000)
        if step_size is None:
            step_size = 0.2 if self.is_ogbench_maze and self.name.startswith("pointmaze") else 1.0
        self.step_size = float(step_size)
        self._n_dirs = int(num_directions)
        self._check_spaces()
        self._table = self.action_table if self.discrete else None
        self._make_specs()
        self._t = 0
        self._goal_obs = np.zeros(self._obs_dim, np.float32)
        self.set_seed(seed)

    # ------------------------------------------------------------------ setup
    def _check_spaces(self) -> None:
        import gymnasium.spaces as S

        obs_space, act_space = self._env.observation_space, self._env.action_space
        self._dict_obs = isinstance(obs_space, S.Dict)
        if self._dict_obs:
            if "observation" not in obs_space.spaces:
                raise ValueError(f"env {self.name!r}: a dict observation needs an 'observation' key, it has "
                                 f"{sorted(obs_space.spaces)}")
            obs_space = obs_space["observation"]
        if not isinstance(obs_space, S.Box) or len(obs_space.shape) != 1:
            raise ValueError(f"env {self.name!r}: the observation must be a flat Box, got {obs_space}")
        if not isinstance(act_space, S.Box) or len(act_space.shape) != 1:
            raise ValueError(f"env {self.name!r}: the action space must be a flat Box, got {act_space} (discrete "
                             f"gymnasium envs need no direction table: wrap them with torchrl's GymEnv)")
        if self.discrete and act_space.shape[0] < 2:
            raise ValueError(f"env {self.name!r}: a discrete direction table needs >= 2 action dims, the env has "
                             f"{act_space.shape[0]}")
        self._obs_dim = int(obs_space.shape[0])
        bad = [d for d in self.position_dims if not 0 <= d < self._obs_dim]
        if bad or len(self.position_dims) != 2:
            raise ValueError(f"position_dims={self.position_dims} must be 2 dims of the {self._obs_dim}-dim "
                             f"observation")
        self._low = np.asarray(act_space.low, np.float64)
        self._high = np.asarray(act_space.high, np.float64)
        if not (np.all(np.isfinite(self._low)) and np.all(np.isfinite(self._high))):
            raise ValueError(f"env {self.name!r}: the action bounds must be finite, got {act_space}")

    def _make_specs(self) -> None:
        dev, d = self.device, self._obs_dim
        self.observation_spec = Composite(
            observation=Unbounded(shape=(d,), dtype=torch.float32, device=dev),
            goal=Unbounded(shape=(d,), dtype=torch.float32, device=dev),
            position=Unbounded(shape=(2,), dtype=torch.float32, device=dev),
            goal_position=Unbounded(shape=(2,), dtype=torch.float32, device=dev),
            success=Categorical(2, shape=(1,), dtype=torch.bool, device=dev),
            step_count=Bounded(0, self.max_steps, shape=(1,), dtype=torch.int64, device=dev),
            shape=())
        if self.discrete:
            self.action_spec = Categorical(len(self.action_table), shape=(), dtype=torch.int64, device=dev)
        else:
            self.action_spec = Bounded(torch.as_tensor(self._low, dtype=torch.float32),
                                       torch.as_tensor(self._high, dtype=torch.float32),
                                       shape=self._low.shape, dtype=torch.float32, device=dev)
        self.reward_spec = Bounded(-1.0, 0.0, shape=(1,), dtype=torch.float32, device=dev)
        flag = lambda: Categorical(2, shape=(1,), dtype=torch.bool, device=dev)  # noqa: E731
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), shape=())

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The env's action bounds ``(low, high)``, float64 ``[action_dim]`` each."""
        return self._low.copy(), self._high.copy()

    @property
    def action_table(self) -> np.ndarray:
        """The discrete actions ``[n, action_dim]``: unit directions in the first two dims, scaled to the bounds
        (a ``[-1, 1]`` box: unit vectors), the other dims at the middle of their range."""
        if self._low.shape[0] < 2:
            raise ValueError(f"env {self.name!r}: a direction table needs >= 2 action dims, the env has "
                             f"{self._low.shape[0]}")
        n = self._n_dirs
        ang = 2 * math.pi * np.arange(n) / n
        mid, half = (self._high + self._low) / 2, (self._high - self._low) / 2
        table = np.tile(mid, (n, 1))
        unit = np.stack([np.cos(ang), np.sin(ang)], -1)
        unit[np.abs(unit) < 1e-12] = 0.0
        table[:, :2] = mid[:2] + unit * half[:2]
        return table

    def _set_seed(self, seed: int | None) -> None:
        ss = np.random.SeedSequence(seed)
        self._rng = np.random.default_rng(ss)
        self._env_seed = int(ss.generate_state(1)[0])
        self._seeded = False  # gymnasium takes the seed at the next reset

    # ------------------------------------------------------------------ maze helpers
    def free_cells(self) -> np.ndarray:
        """OGBench mazes: the ``(i, j)`` of every free cell ``[n, 2]``."""
        self._need_maze("free_cells")
        return np.argwhere(np.asarray(self._u.maze_map) == 0)

    @property
    def num_tasks(self) -> int:
        """The env's fixed evaluation tasks (OGBench: 5; other envs: 0)."""
        return len(self._u.task_infos) if self.is_ogbench_maze else 0

    def _need_maze(self, what: str) -> None:
        if not self.is_ogbench_maze:
            raise ValueError(f"{what} needs an OGBench maze env, got {self.name!r}")

    def _cell_noise(self) -> np.ndarray:
        u = self._u
        return self._rng.uniform(-u._noise, u._noise, size=2) * u._maze_unit / 4

    def sample_free(self, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """OGBench mazes: ``n`` positions ``[n, 2]`` drawn as the benchmark draws its starts (a uniform free cell,
        ``±noise`` within it)."""
        rng = self._rng if rng is None else rng
        cells = self.free_cells()
        u = self._u
        ij = cells[rng.integers(len(cells), size=int(n))]
        xy = np.stack([ij[:, 1] * u._maze_unit - u._offset_x, ij[:, 0] * u._maze_unit - u._offset_y], -1)
        return xy + rng.uniform(-u._noise, u._noise, size=xy.shape) * u._maze_unit / 4

    def geodesic_oracle(self):
        """OGBench mazes: a :class:`~uvpn_rl.envs.geodesic.GridGeodesic` over the free space of the maze (walls
        grown by the agent's radius), in position units (evaluation only)."""
        self._need_maze("geodesic_oracle")
        if getattr(self, "_oracle", None) is None:
            from .geodesic import GridGeodesic

            self._oracle = _ShiftedOracle(GridGeodesic(self.maze_layout(), resolution=0.25), self._layout_shift)
        return self._oracle

    def maze_layout(self):
        """OGBench mazes: the maze as a :class:`~uvpn_rl.envs.layout.Layout` (a wall per wall cell, grown by the
        point's radius 0.7), centred: position ``p`` of the env is ``p - shift`` in it."""
        self._need_maze("maze_layout")
        from .layout import Layout

        u, m = self._u, np.asarray(self._u.maze_map)
        unit, grow = float(u._maze_unit), 0.7
        x0, y0 = -u._offset_x - unit / 2, -u._offset_y - unit / 2
        x1, y1 = x0 + m.shape[1] * unit, y0 + m.shape[0] * unit
        cx, cy, size = (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0) / 2
        self._layout_shift = np.array([cx, cy])
        walls = []
        for i, j in np.argwhere(m == 1):
            wx, wy = j * unit - u._offset_x - cx, i * unit - u._offset_y - cy
            h = unit / 2 + grow
            walls.append([max(wx - h, -size), max(wy - h, -size), min(wx + h, size), min(wy + h, size)])
        return Layout(walls=tuple(tuple(w) for w in walls), size=size, name=self.name)

    # ------------------------------------------------------------------ EnvBase API
    def _request(self, td: TensorDictBase | None, kwargs: dict, key: str):
        if kwargs.get(key) is not None:
            return kwargs[key]
        if td is not None and key in td.keys():
            return td.get(key)
        return None

    def _obs_of(self, ob) -> np.ndarray:
        return np.asarray(ob["observation"] if self._dict_obs else ob, np.float32).reshape(-1)

    def _position(self, obs: np.ndarray) -> np.ndarray:
        return obs[self.position_dims].astype(np.float32)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        task = self._request(tensordict, kwargs, RESET_TASK_ID)
        init = self._request(tensordict, kwargs, RESET_INIT_POSITION)
        goal = self._request(tensordict, kwargs, RESET_GOAL_POSITION)
        if task is not None:
            task = int(torch.as_tensor(task).reshape(-1)[0])
            if not 1 <= task <= self.num_tasks:
                raise ValueError(f"{RESET_TASK_ID}={task}: env {self.name!r} has tasks 1..{self.num_tasks}")
        if init is not None or goal is not None:
            self._need_maze(f"reset with {RESET_INIT_POSITION!r} / {RESET_GOAL_POSITION!r}")
        init = None if init is None else self._check_xy(init, RESET_INIT_POSITION)
        goal = None if goal is None else self._check_xy(goal, RESET_GOAL_POSITION)
        seed = None if self._seeded else self._env_seed
        self._seeded = True
        if task is not None:
            ob, info = self._env.reset(seed=seed, options={"task_id": task})
        elif self.is_ogbench_maze:
            state = np.random.get_state()  # the env draws its noise from numpy's global generator: keep it as it was
            try:
                cells = self.free_cells()
                a, b = cells[self._rng.integers(len(cells), size=2)]
                ob, info = self._env.reset(seed=seed, options={"task_info": {"init_ij": tuple(a), "goal_ij": tuple(b)}})
            finally:
                np.random.set_state(state)
            u = self._u
            goal = np.asarray(u.ij_to_xy(tuple(b))) + self._cell_noise() if goal is None else goal
            init = np.asarray(u.ij_to_xy(tuple(a))) + self._cell_noise() if init is None else init
        else:
            ob, info = self._env.reset(seed=seed)
        if self.is_ogbench_maze and (init is not None or goal is not None):
            u = self._u
            if goal is not None:  # the goal observation as the env makes it: the agent put there
                u.set_goal(goal_xy=np.asarray(goal, np.float64))
                u.set_xy(np.asarray(goal, np.float64))
                info = dict(info, **{self.goal_key: u.get_ob()})
            u.set_xy(np.asarray(init if init is not None else self._position(self._obs_of(ob)), np.float64))
            ob = u.get_ob()
        self._goal_obs = self._goal_from(ob, info)
        self._t = 0
        obs = self._obs_of(ob)
        return TensorDict(self._observe(obs, self._success_now(obs)), batch_size=[], device=self.device)

    def _check_xy(self, xy, key: str) -> np.ndarray:
        a = np.asarray(torch.as_tensor(xy).detach().cpu(), np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"{key} must be 2 finite numbers, got {a.tolist()}")
        return a

    def _goal_from(self, ob, info: dict) -> np.ndarray:
        if self._dict_obs and self.goal_key in ob:
            g = ob[self.goal_key]
        elif self.goal_key in info:
            g = info[self.goal_key]
        else:
            got = sorted(ob) if self._dict_obs else []
            raise ValueError(f"env {self.name!r} gives no goal: its reset info has keys {sorted(info)}"
                             + (f" and its observation {got}" if self._dict_obs else "")
                             + f", none of them goal_key={self.goal_key!r}; a goal-conditioned env must give the goal "
                               f"observation at reset (pass goal_key)")
        g = np.asarray(g, np.float32).reshape(-1)
        if g.shape != (self._obs_dim,):
            raise ValueError(f"env {self.name!r}: the goal {self.goal_key!r} has shape {list(g.shape)}, the "
                             f"observation [{self._obs_dim}]: uvpn_rl's goals are observations")
        return g

    def _success_now(self, obs: np.ndarray) -> bool:
        if self.is_ogbench_maze:
            return bool(self._u.compute_success())
        return False

    def _observe(self, obs: np.ndarray, success: bool) -> dict:
        dev = self.device
        return {"observation": torch.from_numpy(obs.copy()).to(dev),
                "goal": torch.from_numpy(self._goal_obs.copy()).to(dev),
                "position": torch.from_numpy(self._position(obs)).to(dev),
                "goal_position": torch.from_numpy(self._position(self._goal_obs)).to(dev),
                "success": torch.tensor([success], device=dev),
                "step_count": torch.tensor([self._t], dtype=torch.int64, device=dev),
                "done": torch.zeros(1, dtype=torch.bool, device=dev),
                "terminated": torch.zeros(1, dtype=torch.bool, device=dev),
                "truncated": torch.zeros(1, dtype=torch.bool, device=dev)}

    def control(self, action: torch.Tensor) -> np.ndarray:
        """The env action of a uvpn_rl action: a table row (discrete) or the action clipped to the bounds."""
        if self.discrete:
            if action.numel() != 1:
                raise ValueError(f"action must be a scalar index, got shape {tuple(action.shape)}")
            a = int(action.reshape(()).item())
            if not 0 <= a < self._n_dirs:
                raise ValueError(f"action index {a} is out of range [0, {self._n_dirs - 1}]")
            return self._table[a].astype(np.float32)
        a = action.detach().to("cpu", torch.float64).numpy().reshape(-1)
        if a.shape != self._low.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"continuous action must be {self._low.shape[0]} finite numbers, got {action.tolist()}")
        return np.clip(a, self._low, self._high).astype(np.float32)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        ob, _, terminated, truncated, info = self._env.step(self.control(tensordict.get("action")))
        if self.success_key in info:
            success = bool(info[self.success_key])
        elif "is_success" in info:
            success = bool(info["is_success"])
        else:
            raise ValueError(f"env {self.name!r} gives no success flag: its step info has keys {sorted(info)}, "
                             f"neither success_key={self.success_key!r} nor 'is_success'")
        self._t += 1
        obs = self._obs_of(ob)
        out = self._observe(obs, success)
        truncated = (not success) and (bool(truncated) or self._t >= self.max_steps)
        done = success or bool(terminated) or truncated
        dev = self.device
        out.update(reward=torch.tensor([float(success) - 1.0], dtype=torch.float32, device=dev),
                   done=torch.tensor([done], device=dev),
                   terminated=torch.tensor([success or bool(terminated)], device=dev),
                   truncated=torch.tensor([truncated], device=dev))
        return TensorDict(out, batch_size=[], device=dev)

    def close(self, *, raise_if_closed: bool = True) -> None:
        env = self.__dict__.get("_env")
        if env is not None:
            env.close()
        super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        mode = f"{self._n_dirs} directions" if self.discrete else "continuous"
        return f"{type(self).__name__}({self.name}, {mode}, max_steps={self.max_steps})"


class _ShiftedOracle:
    """A geodesic oracle of a centred layout, taking env positions."""

    def __init__(self, oracle, shift: np.ndarray) -> None:
        self.oracle, self.shift = oracle, np.asarray(shift, np.float64)

    def distance(self, p, q):
        p = np.asarray(p, np.float64).reshape(-1, 2) - self.shift
        q = np.asarray(q, np.float64).reshape(-1, 2) - self.shift
        d = self.oracle.distance(p, q)
        return d.numpy() if isinstance(d, torch.Tensor) else np.asarray(d)

