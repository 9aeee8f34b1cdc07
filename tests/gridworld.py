"""A small deterministic grid world with a wall, exact BFS distances and rollouts, for learning tests.

Cells are indexed 0..N-1 over free cells. Observations are float32: concatenated one-hot row and column
(``H + W`` dims) by default, or normalised (row, col) coordinates. Actions: 0 up, 1 down, 2 left, 3 right;
a move into a wall or the border leaves the agent in place.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])


class GridWorld:
    def __init__(self, height: int = 9, width: int = 9, wall_col: int = 4, wall_rows: int = 7,
                 obs: str = "onehot"):
        self.H, self.W = height, width
        walls = np.zeros((height, width), dtype=bool)
        walls[:wall_rows, wall_col] = True  # a wall with a gap at the bottom: a C-shaped maze
        self.walls = walls
        self.cells = np.argwhere(~walls)  # [N, 2]
        self.N = len(self.cells)
        self.index = -np.ones((height, width), dtype=np.int64)
        self.index[self.cells[:, 0], self.cells[:, 1]] = np.arange(self.N)
        self.num_actions = 4
        nxt = np.zeros((self.N, 4), dtype=np.int64)
        for i, (r, c) in enumerate(self.cells):
            for a, (dr, dc) in enumerate(MOVES):
                rr, cc = r + dr, c + dc
                ok = 0 <= rr < height and 0 <= cc < width and not walls[rr, cc]
                nxt[i, a] = self.index[rr, cc] if ok else i
        self.next = nxt
        rows = np.repeat(np.arange(self.N), 4)
        adj = csr_matrix((np.ones(rows.size), (rows, nxt.reshape(-1))), shape=(self.N, self.N))
        adj.setdiag(0)
        adj.eliminate_zeros()
        self.dist = shortest_path(adj, unweighted=True, directed=False)  # exact BFS lengths [N, N]
        self.obs_kind = obs
        self.features = torch.as_tensor(self._features(np.arange(self.N)), dtype=torch.float32)
        self.obs_dim = self.features.shape[-1]
        self.dist_t = torch.as_tensor(self.dist, dtype=torch.float32)
        self.next_t = torch.as_tensor(nxt)
        # optimal[s, g, a]: action a lies on a shortest path from s to g
        d_next = self.dist[nxt]  # [N, 4, N]: dist(next(s, a), g)
        self.optimal = torch.as_tensor(d_next.transpose(0, 2, 1) == (self.dist[:, :, None] - 1))

    def _features(self, idx: np.ndarray) -> np.ndarray:
        r, c = self.cells[idx, 0], self.cells[idx, 1]
        if self.obs_kind == "onehot":
            return np.concatenate([np.eye(self.H)[r], np.eye(self.W)[c]], axis=-1)
        return np.stack([r / (self.H - 1), c / (self.W - 1)], -1)

    def obs(self, idx: torch.Tensor) -> torch.Tensor:
        return self.features[idx]

    def random_transitions(self, n: int, generator: torch.Generator):
        s = torch.randint(self.N, (n,), generator=generator)
        a = torch.randint(4, (n,), generator=generator)
        return s, a, self.next_t[s, a]

    def shortest_path(self, s: int, g: int) -> list[int]:
        """One shortest path (list of cells, s first, g last) by descending the exact distance."""
        path = [s]
        while path[-1] != g:
            cur = path[-1]
            cands = [int(self.next[cur, a]) for a in range(4)
                     if self.dist[self.next[cur, a], g] == self.dist[cur, g] - 1]
            path.append(cands[0])
        return path

    def rollout_success(self, act, starts: torch.Tensor, goals: torch.Tensor, max_steps: int) -> float:
        """Runs ``act(obs, goal_obs) -> actions [B]`` from ``starts`` to ``goals``; fraction that reach the goal."""
        cur = starts.clone()
        done = cur == goals
        for _ in range(max_steps):
            a = act(self.obs(cur), self.obs(goals))
            cur = torch.where(done, cur, self.next_t[cur, a])
            done = done | (cur == goals)
        return done.float().mean().item()
