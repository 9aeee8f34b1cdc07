"""The adaptation experiment (paper section 4, figures 4 and 6) as a library function.

An agent that mastered ``c_maze`` is started on pairs whose shortest ``c_maze`` route crosses the vertical
separation of ``four_rooms`` (top-left room -> bottom-left room). A few steps into the episode the *same* env is
switched to ``four_rooms``; the agent runs on with the plan-following policy, which re-plans every step and repairs
its memory by one of three mechanisms (``mode``): ``"prune_evict"`` (remove the edges the low level fails to
traverse, and the vertices failed from several places), ``"prune"`` (edges only: the paper's mechanism) or
``"none"`` (the stale memory keeps sending it into the new wall).

    from uvpn_rl.experiments.adaptation import run_adaptation
    res = run_adaptation(trainer.parts, mode="prune", num_episodes=20, switch_step=5, max_steps=150)
    res["success"], res["edges_pruned_total"], res["false_prunes"], res["log"][k]["success_rate"]

By default each episode runs alone on its own copy of the memory (the paper's single-agent protocol: what one
episode prunes never helps another); ``shared_memory=True`` runs them side by side on one shared copy. The run's
memory itself is never modified, so every mode starts from the same memory. The pieces can also be given directly
(``graph``, ``embed``, ``low_level``, ...), e.g. a hand-built graph with an oracle low level.
"""

from __future__ import annotations

import copy
import dataclasses
import warnings
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from tensordict import TensorDict

from .._config import as_config
from ..envs.factory import EnvConfig, EnvKind, make_env
from ..envs.geodesic import segment_blocked
from ..envs.geometry import inside_walls
from ..envs.layout import load_layout
from ..planners import PlannerConfig, make_plan_following, make_planner

__all__ = ["run_adaptation", "adaptation_pairs", "plot_adaptation", "SUMMARY_KEYS", "MODES"]

#: Flat summary numbers returned by :func:`run_adaptation` (besides the raw logs).
SUMMARY_KEYS = ("mode", "shared_memory", "success", "success_after_switch", "success_before_switch", "steps_mean",
                "steps_after_switch_mean", "edges_pruned_total", "false_prunes", "false_prune_rate",
                "vertices_evicted", "plans_cross_new_walls", "nodes_expanded_per_step", "plans_made", "plans_reused",
                "geodesic_before_mean", "geodesic_after_mean", "num_episodes", "switch_step", "max_steps")

#: Default sampling boxes ``(x0, y0, x1, y1)``: starts in the top-left room, goals in the bottom-left room.
START_BOX = (-0.95, 0.5, -0.3, 0.95)
GOAL_BOX = (-0.95, -0.95, -0.3, -0.5)


def _uniform_in(box: Sequence[float], m: int, gen: torch.Generator) -> torch.Tensor:
    x0, y0, x1, y1 = (float(v) for v in box)
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"a sampling box must be [x0, y0, x1, y1] with x0 < x1 and y0 < y1, got {list(box)}")
    u = torch.rand(m, 2, generator=gen)
    return torch.stack([x0 + u[:, 0] * (x1 - x0), y0 + u[:, 1] * (y1 - y0)], -1)


def adaptation_pairs(n: int, seed: int = 0, *, before: Any = "c_maze", after: Any = "four_rooms",
                     start_box: Sequence[float] = START_BOX, goal_box: Sequence[float] = GOAL_BOX,
                     detour: float = 0.01, clearance: float = 0.03, keep_away: float = 0.0,
                     ) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """``n`` seeded (start, goal) positions ``[n, 2]`` whose ``before`` route is cut by the ``after`` walls.

    A pair is kept when both points are free in both layouts (with ``clearance``), the geodesic oracle of
    ``after`` still connects them, and its geodesic is at least ``detour`` longer than in ``before`` (so the
    shortest route in ``before`` crosses the new walls). Starts are at least ``keep_away`` (straight-line) from
    every new wall, so that an agent cannot be inside one when it appears (set it to the distance the agent can
    travel before the switch). Returns ``(starts, goals, info)`` with the geodesics.
    """
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"number of pairs must be an int >= 1, got {n!r}")
    from ..envs.maze import MazeEnv

    lay_b, lay_a = load_layout(before), load_layout(after)
    env_b, env_a = MazeEnv(lay_b, batch_size=[1]), MazeEnv(lay_a, batch_size=[1])
    gen = torch.Generator().manual_seed(int(seed))
    old = set(lay_b.walls)
    new_walls = torch.tensor([w for w in lay_a.walls if w not in old], dtype=torch.float32).reshape(-1, 4)
    starts, goals = [], []
    got = 0
    for _ in range(50):
        m = 64 * n
        s, g = _uniform_in(start_box, m, gen), _uniform_in(goal_box, m, gen)
        keep = torch.ones(len(s), dtype=torch.bool)
        for e in (env_b, env_a):
            keep &= e.in_free_space(s) & e.in_free_space(g)
            keep &= ~inside_walls(s, e.walls, margin=clearance) & ~inside_walls(g, e.walls, margin=clearance)
        s, g = s[keep], g[keep]
        if keep_away > 0 and len(new_walls):
            s_ = s[:, None, :]
            d = torch.stack([(new_walls[:, 0] - s_[..., 0]).clamp_min(0) + (s_[..., 0] - new_walls[:, 2]).clamp_min(0),
                             (new_walls[:, 1] - s_[..., 1]).clamp_min(0) + (s_[..., 1] - new_walls[:, 3]).clamp_min(0)],
                            -1).norm(dim=-1).amin(-1)
            s, g = s[d > keep_away], g[d > keep_away]
        if len(s) == 0:
            continue
        d_b = env_b.geodesic_oracle().distance(s.double().numpy(), g.double().numpy())
        d_a = env_a.geodesic_oracle().distance(s.double().numpy(), g.double().numpy())
        ok = torch.as_tensor(np.isfinite(d_a) & np.isfinite(d_b) & (d_a >= d_b + detour))
        starts.append(s[ok])
        goals.append(g[ok])
        got += int(ok.sum())
        if got >= n:
            break
    if got < n:
        raise ValueError(f"found only {got} start/goal pairs in start_box={list(start_box)}, goal_box="
                         f"{list(goal_box)} whose {lay_b.name!r} route is cut by {lay_a.name!r} (asked {n})")
    s, g = torch.cat(starts)[:n], torch.cat(goals)[:n]
    d_b = env_b.geodesic_oracle().distance(s.double().numpy(), g.double().numpy())
    d_a = env_a.geodesic_oracle().distance(s.double().numpy(), g.double().numpy())
    return s, g, {"geodesic_before": np.asarray(d_b, np.float64), "geodesic_after": np.asarray(d_a, np.float64)}


def _copy_graph(graph, num_masks: int):
    """A deep copy of ``graph`` with at least ``num_masks`` visited-edge masks (masks start cleared)."""
    g = copy.deepcopy(graph)
    if g.num_masks < num_masks:
        g.set_num_masks(num_masks)
    return g


def _vertex_positions(graph, vertex_key) -> np.ndarray | None:
    """Ground-truth 2-D positions of the vertex slots (from ``"position"``, else 2-D state observations)."""
    for key in ("position", vertex_key):
        if not graph.has_vertex_key(key):
            continue
        x = graph.vertex_data(key)
        if x.ndim == 2 and x.shape[1] == 2 and x.is_floating_point():
            return x.detach().cpu().numpy().astype(np.float64)
    return None


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if x.size else float("nan")


#: The repair mechanisms compared by :func:`run_adaptation` (``mode=``).
MODES = ("prune_evict", "prune", "none")


def _mode_overrides(mode: str, pc: PlannerConfig) -> dict:
    """The plan-following arguments of a mode: prune + evict, prune only (the paper's mechanism), neither."""
    if mode == "prune_evict":
        if pc.evict_after < 1:
            raise ValueError("mode='prune_evict' needs planner.evict_after >= 1 (vertices evicted after that many "
                             f"failed sources), got {pc.evict_after}; use mode='prune' for pruning alone")
        return {"prune": True, "evict_after": pc.evict_after}
    if mode == "prune":
        return {"prune": True, "evict_after": 0}
    if mode == "none":
        return {"prune": False, "evict_after": 0}
    raise ValueError(f"unknown adaptation mode {mode!r}; expected one of {list(MODES)}")


def _walls_array(layout) -> np.ndarray:
    return np.asarray(layout.walls, np.float64).reshape(-1, 4)


@torch.no_grad()
def run_adaptation(parts=None, *, mode: str = "prune_evict", shared_memory: bool = False, num_episodes: int = 20,
                   switch_step: int = 5, max_steps: int = 150, prune: bool | None = None, seed: int = 0,
                   record_plans_of: int = 0, before: Any = "c_maze", after: Any = "four_rooms",
                   starts: torch.Tensor | None = None, goals: torch.Tensor | None = None,
                   graph=None, embed=None, value=None, low_level=None, planner: Any = None, env: Any = None,
                   observation_key: str = "observation", goal_key: str = "goal") -> dict:
    """Run the wall-insertion protocol once; returns summary numbers and the raw per-step log.

    Args:
        parts: the :class:`~uvpn_rl.trainers.Parts` of a run trained on ``before`` (``trainer.parts``). They
            supply the graph, the local metric (``embed``), the value net, the low level
            (``cfg.planner.low_level``: inverse model or advantage head), the planner config and the env config;
            any of those given explicitly wins. Without parts, ``graph``, ``embed`` and ``low_level`` are
            required.
        mode: the repair mechanism (:data:`MODES`): ``"prune_evict"`` prunes failed edges and evicts vertices
            failed from ``planner.evict_after`` sources; ``"prune"`` prunes only (the paper's mechanism,
            ``evict_after=0``); ``"none"`` neither (the stale memory is kept).
        shared_memory: ``False`` (default, the paper's single-agent protocol): each episode runs alone on its
            own copy of the memory, so what one episode prunes never helps another, and it ends when the agent
            arrives. ``True``: all episodes run side by side (one env batch, one visited-edge mask each) on one
            shared copy, arrived ones still stepping: a pruned edge is gone for every episode.
        num_episodes: number of episodes (start/goal pairs).
        switch_step: the env switches to ``after`` before this step (0 <= switch_step < max_steps).
        max_steps: steps per episode.
        prune: deprecated alias of ``mode`` (``True``: ``"prune_evict"``, ``False``: ``"none"``).
        seed: seed of the start/goal pairs (see :func:`adaptation_pairs`) when ``starts``/``goals`` are not given.
        record_plans_of: the episode whose planned path (vertex positions) is recorded at every step.
        planner: a :class:`~uvpn_rl.planners.PlannerConfig` or mapping (priority, fail_steps, reach_radius, ...);
            its ``prune`` and ``evict_after`` are set by ``mode``.
        env: an :class:`~uvpn_rl.envs.factory.EnvConfig` or mapping (must be a maze); layout, batch and
            ``max_steps`` are set here.

    Returns a dict with the :data:`SUMMARY_KEYS` numbers (``false_prunes``: prunes whose edge, the straight
    segment between its vertices' true positions, crosses no wall of the layout in force at that step, ``None``
    without vertex positions; ``false_prune_rate``: their fraction of all prunes) and: ``"log"`` (one dict per
    step: ``step``, ``layout``, ``success_rate`` (cumulative), ``active`` (episodes not yet arrived),
    ``edges_pruned``, ``edges_pruned_total``, ``false_prunes``, ``plan_length_mean``, ``plan_hops_mean``,
    ``reachable``, ``nodes_expanded_mean``, ``plans_reused``), ``"plans"`` (per step, the recorded episode's
    planned path as ``[[x, y], ...]`` or ``None``), ``"trajectory"`` (that episode's positions; after it arrives
    in the single-agent protocol, its last position), ``"pruned_edges"`` (``{"step", "src", "dst", "false",
    "episode"}`` with positions; ``episode`` is ``None`` with shared memory), ``"starts"``, ``"goals"``,
    ``"walls_before"``, ``"walls_after"``, ``"success_steps"`` (first arrival step per episode, ``None`` if
    never), ``"edges_pruned_per_episode"`` and ``"edges_pruned_after_arrival"`` (by episodes already at their
    goal: shared memory only).
    """
    # ------------------------------------------------------------------ check the arguments
    if prune is not None:
        warnings.warn("run_adaptation(prune=...) is deprecated: use mode='prune_evict' | 'prune' | 'none'",
                      DeprecationWarning, stacklevel=3)
        mode = "prune_evict" if prune else "none"
    if mode not in MODES:
        raise ValueError(f"unknown adaptation mode {mode!r}; expected one of {list(MODES)}")
    if not isinstance(shared_memory, bool):
        raise ValueError(f"shared_memory must be a bool, got {shared_memory!r}")
    for name, v in (("num_episodes", num_episodes), ("max_steps", max_steps)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be an int >= 1, got {v!r}")
    if isinstance(switch_step, bool) or not isinstance(switch_step, int) or not 0 <= switch_step < max_steps:
        raise ValueError(f"switch_step must be an int in [0, max_steps={max_steps}), got {switch_step!r}")
    if isinstance(record_plans_of, bool) or not isinstance(record_plans_of, int) \
            or not 0 <= record_plans_of < num_episodes:
        raise ValueError(f"record_plans_of must be an episode index in [0, {num_episodes}), got {record_plans_of!r}")
    if parts is not None:
        graph = parts.graph if graph is None else graph
        embed = parts.nets.metric if embed is None else embed
        value = parts.nets.value if value is None else value
        low_level = parts.low_level() if low_level is None else low_level
        planner = parts.cfg.planner if planner is None else planner
        env = parts.cfg.env if env is None else env
        observation_key, goal_key = parts.spec.obs_key, parts.spec.goal_key
    missing = [k for k, v in (("graph", graph), ("embed", embed), ("low_level", low_level)) if v is None]
    if missing:
        raise ValueError(f"run_adaptation needs a run's parts or the pieces {missing}")
    pc: PlannerConfig = as_config(planner if planner is not None else {}, PlannerConfig)
    ec: EnvConfig = as_config(env if env is not None else {}, EnvConfig)
    if ec.kind != EnvKind.maze:
        raise ValueError(f"the adaptation experiment needs the Maze (env.kind='maze'), got env.kind={ec.kind!r}")
    if graph.num_vertices < 2:
        raise ValueError(f"the graph has {graph.num_vertices} vertices: train the agent first")
    overrides = _mode_overrides(mode, pc)
    n = num_episodes
    lay_b, lay_a = load_layout(before), load_layout(after)
    # ------------------------------------------------------------------ start/goal pairs
    if (starts is None) != (goals is None):
        raise ValueError("give both starts and goals, or neither")
    if starts is None:
        starts, goals, geo = adaptation_pairs(n, seed, before=lay_b, after=lay_a,
                                              keep_away=(switch_step + 1) * ec.step_size + 0.01)
    else:
        starts = torch.as_tensor(starts, dtype=torch.float32)
        goals = torch.as_tensor(goals, dtype=torch.float32)
        if starts.shape != (n, 2) or goals.shape != (n, 2):
            raise ValueError(f"starts and goals must have shape [{n}, 2], got {list(starts.shape)} and "
                             f"{list(goals.shape)}")
        from ..envs.geodesic import GeodesicOracle

        geo = {"geodesic_before": GeodesicOracle.for_layout(lay_b).distance(starts.double().numpy(),
                                                                             goals.double().numpy()),
               "geodesic_after": GeodesicOracle.for_layout(lay_a).distance(starts.double().numpy(),
                                                                            goals.double().numpy())}
    pos_v = _vertex_positions(graph, observation_key)  # slots do not move: the copies share these positions
    walls_b, walls_a = _walls_array(lay_b), _walls_array(lay_a)
    # the walls that appear at the switch, shrunk by 0.02 so an edge clipping a corner does not count as crossing
    old_walls = set(lay_b.walls)
    new_walls = np.array([w for w in lay_a.walls if w not in old_walls], np.float64).reshape(-1, 4)
    new_walls = new_walls + np.array([0.02, 0.02, -0.02, -0.02])
    new_walls = new_walls[(new_walls[:, 0] < new_walls[:, 2]) & (new_walls[:, 1] < new_walls[:, 3])]
    # ------------------------------------------------------------------ per-step, per-episode records
    T = max_steps
    false_per_step = np.zeros(T, np.int64)  # the policy does not say which row pruned which edge: per step only
    rec = {"edges_pruned": np.zeros((T, n), np.int64),
           "plan_length": np.full((T, n), np.nan), "plan_hops": np.zeros((T, n), np.float64),
           "reachable": np.zeros((T, n), bool), "nodes_expanded": np.zeros((T, n), np.float64),
           "plan_reused": np.zeros((T, n), np.int64)}
    first = np.full(n, -1, np.int64)
    plans: list = [None] * T
    trajectory: list = [starts[record_plans_of].tolist()]
    pruned_edges: list[dict] = []
    crossing: list[bool] = []
    counters = {"plans_made": 0, "plans_reused": 0, "total_expanded": 0, "vertices_evicted": 0}

    def run_batch(rows: list[int], stop_at_arrival: bool) -> None:
        """Episodes ``rows`` side by side on one fresh copy of the memory; fills the records at their columns."""
        m = len(rows)
        cols = np.asarray(rows)
        g = _copy_graph(graph, m)
        gp = make_planner(pc, g, embed, value=value, observation_key=observation_key, goal_key=goal_key)
        policy = make_plan_following(pc, gp, low_level, num_envs=m, **overrides)
        maze = make_env(dataclasses.replace(ec, layout=lay_b.to_dict(), num_envs=m, max_steps=max_steps, seed=seed))
        td = maze.reset(TensorDict(position=starts[cols], goal_position=goals[cols], batch_size=[m]))
        success = torch.zeros(m, dtype=torch.bool)
        r_rec = rows.index(record_plans_of) if record_plans_of in rows else None
        for t in range(T):
            if stop_at_arrival and bool(success.all()):
                break  # the episode is over
            if t == switch_step:
                maze.set_layout(lay_a)  # the same envs, mid-episode: effective at this step
            active = ~success
            td = policy(td)
            walls_t = walls_a if t >= switch_step else walls_b
            rec["edges_pruned"][t, cols] = td["edges_pruned"].numpy()
            if pos_v is not None and policy.last_pruned:  # the edges pruned at this step
                uw = np.asarray(policy.last_pruned, np.int64)
                false = ~segment_blocked(pos_v[uw[:, 0]], pos_v[uw[:, 1]], walls_t)
                for (u, w), f in zip(uw, false):
                    pruned_edges.append({"step": t, "src": pos_v[u].tolist(), "dst": pos_v[w].tolist(),
                                         "false": bool(f), "episode": rows[0] if m == 1 else None})
                false_per_step[t] += int(false.sum())
            rec["plan_length"][t, cols] = td["plan_length"].numpy()
            rec["plan_hops"][t, cols] = td["plan_hops"].numpy()
            rec["reachable"][t, cols] = td["reachable"].numpy()
            rec["nodes_expanded"][t, cols] = td["nodes_expanded"].numpy()
            rec["plan_reused"][t, cols] = td["plan_reused"].numpy()
            if r_rec is not None:
                path = policy.current_plan(r_rec)
                plans[t] = pos_v[path].tolist() if (path is not None and pos_v is not None) else None
            if t == switch_step and pos_v is not None and len(new_walls):  # plans in force at the switch
                for b in range(m):
                    p = policy.current_plan(b)
                    if p is not None and len(p) > 1 and bool(active[b]):
                        crossing.append(bool(segment_blocked(pos_v[p[:-1]], pos_v[p[1:]], new_walls).any()))
            td = maze.step(td)
            nxt = td.get("next")
            arrived = nxt.get("success").reshape(m) & ~success
            first[cols[arrived.numpy()]] = t + 1
            success |= arrived
            if r_rec is not None:
                trajectory.append(nxt["position"][r_rec].tolist())
            td = nxt.clone(False)
        if r_rec is not None:  # an episode that ended early stays where it arrived
            trajectory.extend([trajectory[-1]] * (T + 1 - len(trajectory)))
        for k in ("plans_made", "plans_reused", "total_expanded", "vertices_evicted"):
            counters[k] += int(getattr(policy, k))
        maze.close()

    # ------------------------------------------------------------------ the episodes
    if shared_memory:
        run_batch(list(range(n)), stop_at_arrival=False)
    else:
        for b in range(n):
            run_batch([b], stop_at_arrival=True)
    # ------------------------------------------------------------------ the per-step log
    steps = first
    ok = steps >= 0
    log = []
    total_pruned = total_false = 0
    for t in range(T):
        act = ~(ok & (steps <= t))  # not arrived before this step
        reach = rec["reachable"][t] & act
        n_pruned, n_false = int(rec["edges_pruned"][t].sum()), int(false_per_step[t])
        total_pruned += n_pruned
        total_false += n_false
        log.append({
            "step": t, "layout": lay_a.name if t >= switch_step else lay_b.name,
            "edges_pruned": n_pruned, "edges_pruned_total": total_pruned,
            "false_prunes": n_false if pos_v is not None else None,
            "plan_length_mean": _mean(rec["plan_length"][t][reach]),
            "plan_hops_mean": _mean(rec["plan_hops"][t][reach]),
            "reachable": _mean(rec["reachable"][t][act].astype(np.float64)),
            "nodes_expanded_mean": _mean(rec["nodes_expanded"][t][act]),
            "plans_reused": int(rec["plan_reused"][t].sum()),
            "active": int(act.sum()),
            "success_rate": float((ok & (steps <= t + 1)).mean()),
        })
    # ------------------------------------------------------------------ summary
    before_sw = ok & (steps <= switch_step)
    after_pool = ~before_sw
    after_ok = ok & after_pool
    calls = counters["plans_made"] + counters["plans_reused"]
    # prunes by episodes that had already arrived (shared memory only: a single-agent episode ends on arrival)
    post = ok[None, :] & (np.arange(T)[:, None] >= steps[None, :])
    false_prunes = int(total_false) if pos_v is not None else None
    out = {
        "mode": mode, "shared_memory": bool(shared_memory),
        "success": float(ok.mean()),
        "success_before_switch": float(before_sw.mean()),
        "success_after_switch": float(after_ok.sum() / max(after_pool.sum(), 1)),
        "steps_mean": _mean(steps[ok].astype(np.float64)),
        "steps_after_switch_mean": _mean((steps[after_ok] - switch_step).astype(np.float64)),
        "edges_pruned_total": int(total_pruned),
        "edges_pruned_after_arrival": int(rec["edges_pruned"][post].sum()),
        "false_prunes": false_prunes,
        "false_prune_rate": (false_prunes / total_pruned if total_pruned else 0.0) if pos_v is not None
        else float("nan"),
        "vertices_evicted": counters["vertices_evicted"],
        # fraction of the plans in force at the switch (nan: no new wall)
        "plans_cross_new_walls": float(np.mean(crossing)) if crossing else float("nan"),
        "nodes_expanded_per_step": counters["total_expanded"] / max(calls, 1),
        "plans_made": counters["plans_made"], "plans_reused": counters["plans_reused"],
        "geodesic_before_mean": float(np.mean(geo["geodesic_before"])),
        "geodesic_after_mean": float(np.mean(geo["geodesic_after"])),
        "num_episodes": n, "switch_step": switch_step, "max_steps": max_steps, "prune": mode != "none",
        "evict_after": int(overrides["evict_after"]), "fail_steps": pc.fail_steps, "reach_radius": pc.reach_radius,
        "log": log, "plans": plans, "trajectory": trajectory, "pruned_edges": pruned_edges,
        "starts": starts.tolist(), "goals": goals.tolist(),
        "walls_before": [list(w) for w in lay_b.walls], "walls_after": [list(w) for w in lay_a.walls],
        "success_steps": [int(s) if o else None for s, o in zip(steps, ok)],
        "edges_pruned_per_episode": [int(x) for x in rec["edges_pruned"].sum(0)],
        "size": float(lay_b.size), "record_plans_of": record_plans_of,
    }
    return out


# ---------------------------------------------------------------------------------------------------- figure
_MODE_COLORS = {"prune_evict": "tab:blue", "prune": "tab:green", "none": "tab:red"}


def _run_label(res: Mapping) -> str:
    if "mode" not in res:
        return "pruning on" if res.get("prune", True) else "pruning off"
    return f"{res['mode']} ({'shared memory' if res.get('shared_memory') else 'single agent'})"


def plot_adaptation(with_pruning: Mapping, without_pruning: Mapping | None = None, path="adaptation.png", *,
                    after_offset: int = 4, num_after: int = 4) -> str:
    """Paper Fig. 4 from :func:`run_adaptation` results, plus the success curves; writes a PNG to ``path``.

    ``with_pruning``: the run drawn in the top panels (e.g. mode ``"prune"``, single-agent protocol). Left: the
    recorded episode's plan just before the switch over the old layout. Middle: its plans at ``num_after`` steps
    from ``after_offset`` steps after the switch over the new layout (new walls in red). Right: the edges pruned
    (false prunes, which cross no wall, dashed), coloured by step. Bottom: cumulative success vs step of that run
    and of ``without_pruning``: one other result, or a mapping ``{label: result}`` of several (e.g. every mode and
    protocol; colour by mode, dashed for shared memory).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Rectangle

    r = with_pruning
    s = float(r["size"])
    sw = int(r["switch_step"])
    b = int(r["record_plans_of"])
    old = {tuple(w) for w in r["walls_before"]}
    new = [w for w in r["walls_after"] if tuple(w) not in old]

    fig = plt.figure(figsize=(15, 9))
    gs = fig.add_gridspec(2, 3, height_ratios=[1.25, 1])
    axes = [fig.add_subplot(gs[0, i]) for i in range(3)]

    def arena(ax, walls, red=()):
        ax.add_patch(Rectangle((-s, -s), 2 * s, 2 * s, fill=False, lw=1.5, color="k"))
        for x0, y0, x1, y1 in walls:
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.35"))
        for x0, y0, x1, y1 in red:
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:red", alpha=0.85))
        ax.plot(*r["starts"][b], "o", c="tab:green", ms=9, label="start", zorder=5)
        ax.plot(*r["goals"][b], "*", c="gold", mec="k", ms=15, label="goal", zorder=5)
        ax.set(xlim=(-s - 0.03, s + 0.03), ylim=(-s - 0.03, s + 0.03), aspect="equal", xticks=[], yticks=[])

    def draw_plan(ax, t, color, label):
        p = r["plans"][t] if 0 <= t < len(r["plans"]) else None
        if p:
            p = np.asarray(p)
            ax.plot(p[:, 0], p[:, 1], "-o", c=color, ms=2.5, lw=2, label=label)
            ax.plot(*r["trajectory"][t], "s", c=color, mec="k", ms=7)

    # left: the plan before the switch over the c_maze
    ax = axes[0]
    arena(ax, [w for w in r["walls_before"]])
    draw_plan(ax, sw - 1 if sw > 0 else 0, "tab:blue", f"plan at step {max(sw - 1, 0)}")
    ax.set_title(f"before: plan on the memory ({len(old)} wall{'s' if len(old) != 1 else ''})")
    ax.legend(loc="lower right", fontsize=8)
    # middle: plans at a few steps after the switch over four_rooms, the new blocks in red
    ax = axes[1]
    arena(ax, [w for w in r["walls_before"]], red=new)
    first_t = sw + after_offset
    traj = np.asarray(r["trajectory"])
    ax.plot(traj[:, 0], traj[:, 1], "-", c="0.5", lw=1, alpha=0.8, label="agent path")
    arrive = r["success_steps"][b]
    last = (arrive - 1) if arrive is not None else len(r["plans"]) - 1
    span = max(last - first_t, 0)
    ts = sorted({min(first_t + round(k * span / max(num_after - 1, 1)), last) for k in range(num_after)})
    cmap = plt.get_cmap("viridis")
    for k, t in enumerate(ts):
        draw_plan(ax, t, cmap(k / max(len(ts) - 1, 1)), f"plan at step {t}")
    ax.set_title("after the separation is inserted (red): re-plans")
    ax.legend(loc="lower right", fontsize=7)
    # right: pruned edges coloured by step
    ax = axes[2]
    arena(ax, [w for w in r["walls_before"]], red=new)
    pe = r["pruned_edges"]
    if pe:
        seg = np.array([[e["src"], e["dst"]] for e in pe])
        st = np.array([e["step"] for e in pe], np.float64)
        false = np.array([bool(e.get("false", False)) for e in pe])
        lc = LineCollection(seg, cmap="plasma", linewidths=2.5,
                            linestyles=["--" if f else "-" for f in false])
        lc.set_array(st)
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, fraction=0.046, pad=0.02, label="step pruned")
    n_false = sum(bool(e.get("false", False)) for e in pe)
    ax.set_title(f"edges pruned (all episodes): {len(pe)}, {n_false} false (dashed)")
    # bottom: success vs step
    ax = fig.add_subplot(gs[1, :])
    if without_pruning is None:
        others = {}
    elif "log" in without_pruning:  # a single result
        others = {_run_label(without_pruning): without_pruning}
    else:
        others = dict(without_pruning)
    runs = [(_run_label(r), r)] + [(k, v) for k, v in others.items() if v is not r]
    for k, (name, res) in enumerate(runs):
        c = _MODE_COLORS.get(res.get("mode"), "tab:green" if res.get("prune", True) else "tab:red")
        ls = "--" if res.get("shared_memory") else "-"
        if res["walls_before"] == res["walls_after"]:  # a control without a switch
            c, ls = "0.4", ":"
        x = [row["step"] + 1 for row in res["log"]]
        ax.plot(x, [row["success_rate"] for row in res["log"]], c=c, ls=ls, lw=3 if k == 0 else 1.8,
                label=f"{name}: {res['success']:.0%} within {res['max_steps']} steps, "
                      f"{res['edges_pruned_total']} pruned")
    ax2 = ax.twinx()
    ax2.bar([row["step"] + 1 for row in r["log"]], [row["edges_pruned"] for row in r["log"]], color="tab:gray",
            alpha=0.35, width=1.0, label=f"edges pruned per step ({_run_label(r)})")
    ax2.set_ylabel("edges pruned per step")
    ax.axvline(sw + 0.5, c="k", ls="--", lw=1)
    ax.text(sw + 1, 0.2, "separation inserted", va="center", rotation=90, fontsize=9)
    ax.set(xlabel="step", ylabel="cumulative success rate", ylim=(-0.02, 1.02), xlim=(0, r["max_steps"] + 1),
           title=f"success within the episode ({r['num_episodes']} episodes)")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)
