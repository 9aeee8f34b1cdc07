"""Goal-reaching datasets as TorchRL replay buffers: :class:`GoalDataset`, :func:`load_goal_dataset`.

In the style of ``torchrl.data.datasets`` (D4RL, Minari): the whole dataset in a storage of transitions, sampled
as any :class:`~torchrl.data.TensorDictReplayBuffer`. A file in OGBench's npz layout (``observations``,
``actions``, ``terminals``: 1 at the last step of each episode, whose action has no next observation) becomes the
transitions ``(o_t, a_t, o_{t+1})`` within each episode, with the keys the trainer's memory stores:
``observation``, ``action``, ``("next", "observation")``, ``position`` / ``("next", "position")`` (the env's
position dims), ``episode``, ``step_count``.

Checked against the env before anything is stored (:func:`check_dataset`): a key that is missing, an observation
whose width is not the env's, a non-float observation, an action whose width is not the env's action width, an
action outside the env's bounds, a non-finite value: each raises ``ValueError`` naming the key.

Actions: a continuous dataset action is kept as it is for an env with continuous actions; for an env with a
discrete direction table (what the trainer's heads emit) it becomes the index of the table row nearest in
direction (largest cosine), the move the agent would make to take that step (:func:`to_table_actions`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

from .._npz import read_npz

__all__ = ["GoalDataset", "load_goal_dataset", "check_dataset", "to_table_actions", "REQUIRED_KEYS"]

REQUIRED_KEYS = ("observations", "actions", "terminals")


def _read(path: str | Path) -> dict[str, np.ndarray]:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"dataset {str(p)!r} does not exist (generate one: python scripts/ogbench_data.py)")
    return read_npz(p, "dataset")


def check_dataset(arrays: dict, env, name: str = "dataset") -> None:
    """Refuse a dataset that does not fit ``env`` (a :class:`~uvpn_rl.envs.gym_goal.GoalGymEnv` or any env with
    uvpn_rl's observation key and a Box / direction-table action), naming the key."""
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"{name}: no key {missing[0]!r} (it has {sorted(arrays)}; expected {list(REQUIRED_KEYS)})")
    obs, act, term = arrays["observations"], arrays["actions"], arrays["terminals"]
    if obs.ndim < 1 or len(obs) < 2:
        raise ValueError(f"{name}: 'observations' has shape {list(obs.shape)}: a dataset needs at least 2 rows")
    d = int(env.observation_spec["observation"].shape[-1])
    if obs.ndim != 2 or obs.shape[1] != d:
        raise ValueError(f"{name}: 'observations' has shape {list(obs.shape)}, the env's observation is [{d}]")
    if not np.issubdtype(obs.dtype, np.floating):
        raise ValueError(f"{name}: 'observations' has dtype {obs.dtype}, the env's observation is float")
    bounds = getattr(env, "action_bounds", None)
    width = int(bounds[0].shape[0]) if bounds is not None else None
    if act.ndim != 2 or len(act) != len(obs) or (width is not None and act.shape[1] != width):
        raise ValueError(f"{name}: 'actions' has shape {list(act.shape)}, expected [{len(obs)}, {width}] (one "
                         f"action of the env's width per observation)")
    if not np.issubdtype(act.dtype, np.floating):
        raise ValueError(f"{name}: 'actions' has dtype {act.dtype}, the env's actions are float (a Box)")
    if term.shape != (len(obs),):
        raise ValueError(f"{name}: 'terminals' has shape {list(term.shape)}, expected [{len(obs)}]")
    for k, v in (("observations", obs), ("actions", act), ("terminals", term)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name}: {k!r} holds non-finite values (first at row "
                             f"{int(np.argwhere(~np.isfinite(v))[0, 0])})")
    if bounds is not None:
        bad = np.nonzero(((act < bounds[0] - 1e-6) | (act > bounds[1] + 1e-6)).any(-1))[0]
        if len(bad):
            raise ValueError(f"{name}: 'actions' row {int(bad[0])} = {act[bad[0]].tolist()} is outside the env's "
                             f"bounds [{bounds[0].tolist()}, {bounds[1].tolist()}]")
    if not set(np.unique(term).tolist()) <= {0.0, 1.0} or term[-1] != 1:
        raise ValueError(f"{name}: 'terminals' must be 0 / 1 with a 1 at the last row (episode ends)")
    if not (term[:-1] == 0).any():
        raise ValueError(f"{name}: 'terminals' leaves no transition (every row ends an episode)")


def to_table_actions(actions: np.ndarray, table: np.ndarray) -> np.ndarray:
    """int64 index ``[N]`` of the table row nearest in direction (largest cosine over the first two dims) to each
    action ``[N, A]``; a zero action gets row 0."""
    a = np.asarray(actions, np.float64)[:, :2]
    t = np.asarray(table, np.float64)[:, :2]
    t = t / np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-12)
    return np.argmax(a @ t.T, axis=-1).astype(np.int64)


def load_goal_dataset(path: str | Path, env, *, name: str | None = None) -> TensorDict:
    """The transitions of an npz dataset ``[N]`` (see the module doc), checked against ``env``."""
    arrays = _read(path)
    check_dataset(arrays, env, name or str(path))
    obs = arrays["observations"].astype(np.float32)
    term = arrays["terminals"].astype(bool)
    ends = np.nonzero(term)[0]
    episode = np.searchsorted(ends, np.arange(len(obs)))  # the episode of each row
    starts = np.concatenate([[0], ends[:-1] + 1])
    step = np.arange(len(obs)) - starts[episode]
    valid = ~term  # the last row of an episode has no next observation
    idx = np.nonzero(valid)[0]
    if getattr(env, "discrete", False):
        action = torch.from_numpy(to_table_actions(arrays["actions"][idx], env.action_table))
    else:
        action = torch.from_numpy(arrays["actions"][idx].astype(np.float32))
    dims = list(getattr(env, "position_dims", (0, 1)))
    o, o2 = torch.from_numpy(obs[idx]), torch.from_numpy(obs[idx + 1])
    n = len(idx)
    false = torch.zeros(n, 1, dtype=torch.bool)
    return TensorDict({
        "observation": o, "action": action, "position": o[:, dims],
        "episode": torch.from_numpy(episode[idx].astype(np.int64)),
        "step_count": torch.from_numpy(step[idx].astype(np.int64)).unsqueeze(-1),
        "next": {"observation": o2, "position": o2[:, dims], "done": false, "terminated": false.clone(),
                 "truncated": false.clone()},
    }, batch_size=[n])


class GoalDataset(TensorDictReplayBuffer):
    """A goal-reaching dataset as a TorchRL replay buffer of its transitions (uniform sampling).

    Args:
        path: an npz file in OGBench's layout (official or written by :mod:`uvpn_rl.data.pointmaze`).
        env: the env it was recorded in (checks, the action conversion, the position dims).
        batch_size: the buffer's default sample size.

    Example:
        >>> from uvpn_rl.envs.gym_goal import GoalGymEnv
        >>> env = GoalGymEnv("pointmaze-medium-navigate-v0")
        >>> data = GoalDataset("data/pointmaze-medium-navigate-v0.npz", env, batch_size=256)
        >>> batch = data.sample()  # observation, action, ("next", "observation"), position, episode, step_count
    """

    def __init__(self, path: str | Path, env: Any, *, batch_size: int | None = None) -> None:
        td = load_goal_dataset(path, env)
        super().__init__(storage=LazyTensorStorage(td.shape[0]), sampler=RandomSampler(), batch_size=batch_size)
        self.extend(td)
        self.path = str(path)
        self.num_episodes = int(td["episode"].max()) + 1 if td.numel() else 0
