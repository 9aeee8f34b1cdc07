"""The typed registry of search priorities: names, kernel codes and the heuristic each one needs."""

from __future__ import annotations

from .._config import Choice
from .kernels import P_ASTAR, P_BFS, P_DIJKSTRA, P_GREEDY


class Priority(Choice):
    """A search priority (see :mod:`uvpn_rl.graph.search`). A ``str`` enum: ``Priority.astar == "astar"``.

    Properties:
        code: the search kernel's priority code (``uvpn`` runs the greedy kernel, ``uvpn_star`` the A* one).
        heuristic: what the per-vertex heuristic is: ``None`` (bfs, dijkstra: none), ``"metric"`` (greedy,
            astar: the local-metric distance to the goal) or ``"value"`` (uvpn, uvpn_star: the learned value).
        needs_heuristic: ``heuristic is not None``.
    """

    # name = (value, kernel code, heuristic): the one table of priorities
    bfs = ("bfs", P_BFS, None)
    dijkstra = ("dijkstra", P_DIJKSTRA, None)
    greedy = ("greedy", P_GREEDY, "metric")
    astar = ("astar", P_ASTAR, "metric")
    uvpn = ("uvpn", P_GREEDY, "value")
    uvpn_star = ("uvpn_star", P_ASTAR, "value")

    def __new__(cls, value: str, code: int, heuristic: str | None):
        obj = str.__new__(cls, value)
        obj._value_ = value
        obj._code = int(code)
        obj._heuristic = heuristic
        return obj

    @property
    def code(self) -> int:
        return self._code

    @property
    def heuristic(self) -> str | None:
        return self._heuristic

    @property
    def needs_heuristic(self) -> bool:
        return self.heuristic is not None


PRIORITIES = tuple(p.value for p in Priority)
