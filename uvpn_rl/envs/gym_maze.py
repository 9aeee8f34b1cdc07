"""gymnasium adapters for single-env users: the Maze as ``uvpn_rl/PointMaze-v0`` and the street views of a real
city as ``uvpn_rl/StreetNav-v0``.

They run the same dynamics as :class:`~uvpn_rl.envs.maze.MazeEnv` / :class:`~uvpn_rl.envs.street.StreetEnv` (one
episode, numpy in and out). Through TorchRL: ``GymEnv("uvpn_rl.envs:uvpn_rl/PointMaze-v0")`` — the ``module:id``
form makes spawned workers import the registering module first.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict

from .maze import MazeEnv

__all__ = ["PointMazeGymEnv", "StreetGymEnv", "GYM_ID", "STREET_GYM_ID"]

GYM_ID = "uvpn_rl/PointMaze-v0"
STREET_GYM_ID = "uvpn_rl/StreetNav-v0"


class PointMazeGymEnv(gym.Env):
    """Goal-conditioned point maze with a ``Dict`` observation.

    State mode: ``{"observation": (2,), "goal": (2,)}``; pixel mode: ``{"pixels": (3, H, W), "goal_pixels": ...}``;
    ``both``: all four. ``info`` holds ``success``, ``position`` and ``goal_position``. Accepts every keyword
    of ``MazeEnv`` except ``batch_size``. ``reset(options={"position": ..., "goal_position": ...})`` sets them.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if "batch_size" in kwargs:
            raise ValueError("PointMazeGymEnv is a single env: batch_size is not accepted (use MazeEnv)")
        self._env = MazeEnv(batch_size=[1], **kwargs)
        self.render_mode = render_mode
        spaces = {}
        s = self._env.size
        if self._env.state_mode:
            spaces["observation"] = gym.spaces.Box(-s, s, (2,), np.float32)
            spaces["goal"] = gym.spaces.Box(-s, s, (2,), np.float32)
        if self._env.pixel_mode:
            n = self._env.image_size
            spaces["pixels"] = gym.spaces.Box(0, 255, (3, n, n), np.uint8)
            spaces["goal_pixels"] = gym.spaces.Box(0, 255, (3, n, n), np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        if self._env.action_mode == "discrete":
            self.action_space = gym.spaces.Discrete(self._env.num_directions)
        else:
            st = self._env.step_size
            self.action_space = gym.spaces.Box(-st, st, (2,), np.float32)
        self._td: TensorDict | None = None

    def _obs(self, td: TensorDict):
        obs = {k: td[k][0].numpy().copy() for k in self.observation_space.spaces}
        info = {"success": bool(td["success"][0, 0]), "position": td["position"][0].numpy().copy(),
                "goal_position": td["goal_position"][0].numpy().copy()}
        return obs, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(seed)
        given = TensorDict({}, batch_size=[1])
        for k in ("position", "goal_position"):
            if options and k in options:
                given[k] = torch.as_tensor(np.asarray(options[k], np.float32)).reshape(1, 2)
        self._td = self._env.reset(given)
        return self._obs(self._td)

    def step(self, action):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        if self._env.action_mode == "discrete":
            a = np.asarray(action)
            if a.shape != () or not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"action must be an integer scalar, got {action!r}")
            act = torch.tensor([int(a)])
        else:
            act = torch.as_tensor(np.asarray(action, np.float32)).reshape(1, 2)
        td = self._td.clone(False).set("action", act)
        nxt = self._env.step(td)["next"]
        self._td = nxt
        obs, info = self._obs(nxt)
        return obs, float(nxt["reward"][0, 0]), bool(nxt["terminated"][0, 0]), bool(nxt["truncated"][0, 0]), info

    def render(self):
        if self._td is None:
            return None
        img = self._env.render_points(self._td["position"])[0]
        return img.permute(1, 2, 0).numpy()


class StreetGymEnv(PointMazeGymEnv):
    """Goal-conditioned navigation between street views (``Dict`` observation: ``observation`` / ``goal`` in state
    mode, ``pixels`` / ``goal_pixels`` in pixel mode; ``Discrete(num_directions)`` headings). Accepts every keyword
    of :class:`~uvpn_rl.envs.street.StreetEnv` except ``batch_size``; the first positional argument is the city."""

    def __init__(self, city: str = "manhattan", render_mode: str | None = None, **kwargs: Any) -> None:
        if "batch_size" in kwargs:
            raise ValueError("StreetGymEnv is a single env: batch_size is not accepted (use StreetEnv)")
        from .street import StreetEnv

        self._env = StreetEnv(city, batch_size=[1], **kwargs)
        self.render_mode = render_mode
        spec = self._env.observation_spec
        spaces = {}
        for k in (self._env.obs_key, self._env.goal_key):
            leaf = spec[k]
            shape = tuple(leaf.shape[1:])
            if leaf.dtype == torch.uint8:
                spaces[k] = gym.spaces.Box(0, 255, shape, np.uint8)
            else:
                spaces[k] = gym.spaces.Box(-np.inf, np.inf, shape, np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Discrete(self._env.num_directions)
        self._td = None

    def render(self):
        if self._td is None or self._env.obs_mode != "pixels":
            return None
        return self._td["pixels"][0].permute(1, 2, 0).numpy()


def register() -> None:
    if GYM_ID not in gym.registry:
        gym.register(id=GYM_ID, entry_point="uvpn_rl.envs.gym_maze:PointMazeGymEnv")
    if STREET_GYM_ID not in gym.registry:
        gym.register(id=STREET_GYM_ID, entry_point="uvpn_rl.envs.gym_maze:StreetGymEnv")
