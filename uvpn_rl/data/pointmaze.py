"""Point-maze datasets written by OGBench's published recipe, in its npz layout.

The recipe needs no trained model: at every step the agent heads for the maze's BFS oracle subgoal toward its
current goal (``env.unwrapped.get_oracle_subgoal``), the unit direction plus Gaussian noise ``sigma = 0.5``,
clipped to ``[-1, 1]``; a new goal (a uniform free cell, with the benchmark's ``±1`` noise) is drawn each time
the goal is reached (within the env's goal tolerance). Episodes start at a uniform free cell.

=========  ==========  ==============  ==========================================
kind       episodes    steps/episode   what it tests
=========  ==========  ==============  ==========================================
navigate   1000 (500)  1001 (2001)     long goal-reaching walks (giant in brackets)
stitch     5000        201             short pieces that must be stitched
=========  ==========  ==============  ==========================================

The file holds ``observations`` ``[N, 2]`` float32, ``actions`` ``[N, 2]`` float32 and ``terminals`` ``[N]``
float32 (1 at the last step of each episode; that step's action has no next observation), as OGBench's files do,
so :func:`~uvpn_rl.data.goal_dataset.load_goal_dataset` reads an official file and a generated one alike. A
``-val`` twin with a tenth of the episodes (its own seed) is written beside it. A regenerated set matches the
official one in distribution, not byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["DatasetRecipe", "recipe_for", "generate_pointmaze", "write_pointmaze"]


@dataclass(frozen=True)
class DatasetRecipe:
    """How many episodes of how many steps, and the action noise."""

    num_episodes: int
    episode_length: int  # observations per episode (transitions: one fewer)
    noise: float = 0.5


def recipe_for(dataset: str) -> DatasetRecipe:
    """The recipe of an OGBench point-maze dataset name (``pointmaze-<maze>-<navigate|stitch>-v0``)."""
    parts = dataset.split("-")
    if len(parts) != 4 or parts[0] != "pointmaze" or parts[2] not in ("navigate", "stitch"):
        raise ValueError(f"dataset {dataset!r}: expected pointmaze-<medium|large|giant|...>-<navigate|stitch>-v0")
    if parts[2] == "stitch":
        return DatasetRecipe(5000, 201)
    return DatasetRecipe(500, 2001) if parts[1] == "giant" else DatasetRecipe(1000, 1001)


def _random_cell_xy(u, cells: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    i, j = cells[rng.integers(len(cells))]
    xy = np.asarray(u.ij_to_xy((int(i), int(j))), np.float64)
    return xy + rng.uniform(-u._noise, u._noise, size=2) * u._maze_unit / 4


def generate_pointmaze(dataset: str, *, num_episodes: int | None = None, episode_length: int | None = None,
                       noise: float | None = None, seed: int = 0, progress: bool = False) -> dict[str, np.ndarray]:
    """The arrays of one dataset by the recipe (``num_episodes`` / ``episode_length`` / ``noise`` override the
    recipe's, e.g. for a small test set). Seeded by ``seed`` alone (the env's global-numpy draws are not used)."""
    from ..envs.gym_goal import _make_gymnasium

    r = recipe_for(dataset)
    n_ep = r.num_episodes if num_episodes is None else int(num_episodes)
    length = r.episode_length if episode_length is None else int(episode_length)
    sigma = r.noise if noise is None else float(noise)
    if n_ep < 1 or length < 2 or not sigma >= 0:
        raise ValueError(f"need num_episodes >= 1, episode_length >= 2 and noise >= 0, got {n_ep}, {length}, {sigma}")
    env = _make_gymnasium(dataset)
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    cells = np.argwhere(np.asarray(u.maze_map) == 0)
    tol = float(u._goal_tol)
    obs = np.zeros((n_ep * length, 2), np.float32)
    act = np.zeros((n_ep * length, 2), np.float32)
    term = np.zeros(n_ep * length, np.float32)
    state = np.random.get_state()
    try:
        from tqdm import tqdm

        for e in tqdm(range(n_ep), disable=not progress, desc=dataset):
            np.random.seed(int(rng.integers(2**31)))  # the env's own reset draws (overridden below)
            env.reset(seed=int(rng.integers(2**31)) if e == 0 else None)
            u.set_xy(_random_cell_xy(u, cells, rng))
            goal = _random_cell_xy(u, cells, rng)
            u.set_goal(goal_xy=goal)
            for t in range(length):
                k = e * length + t
                xy = np.asarray(u.get_xy(), np.float64)
                obs[k] = u.get_ob()
                while np.linalg.norm(xy - goal) <= tol:  # reached: the next goal
                    goal = _random_cell_xy(u, cells, rng)
                    u.set_goal(goal_xy=goal)
                sub, _ = u.get_oracle_subgoal(xy, goal)
                d = np.asarray(sub, np.float64) - xy
                if u.xy_to_ij(xy) == u.xy_to_ij(goal):  # in the goal's cell: the goal itself
                    d = goal - xy
                d = d / max(np.linalg.norm(d), 1e-6)
                a = np.clip(d + sigma * rng.standard_normal(2), -1.0, 1.0)
                act[k] = a
                if t + 1 < length:
                    env.step(a.astype(np.float32))
            term[(e + 1) * length - 1] = 1.0
    finally:
        np.random.set_state(state)
        env.close()
    return {"observations": obs, "actions": act, "terminals": term}


def write_pointmaze(dataset: str, out_dir: str | Path, *, seed: int = 0, val: bool = True, **kwargs) -> Path:
    """Generate ``dataset`` and write ``out_dir/<dataset>.npz`` (and its ``-val`` twin with a tenth of the
    episodes, seed ``seed + 1``); returns the training file's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{dataset}.npz"
    np.savez_compressed(path, **generate_pointmaze(dataset, seed=seed, **kwargs))
    if val:
        n = kwargs.pop("num_episodes", None) or recipe_for(dataset).num_episodes
        np.savez_compressed(out / f"{dataset}-val.npz",
                            **generate_pointmaze(dataset, seed=seed + 1, num_episodes=max(1, n // 10), **kwargs))
    return path
