"""Evaluation of a run's parts on fixed, seeded start/goal pairs: ``evaluate(parts)``.

* success rate (and steps) of: the planner + low-level policy, UVPN's policy alone, GRED's policy alone, and the
  inverse model pointed at the goal (SPTM-style);
* value accuracy: Pearson r and mean relative error of ``V`` against the env's exact geodesic oracle on
  held-out pairs (the Maze: free-space geodesic; streets: shortest path along the streets in metres;
  dm-control: the task's reference time to the goal in seconds, :mod:`uvpn_rl.envs.dmc_reference`, from
  configurations at rest; there the old figure against hop counts on the training graph, which measures fit and
  not accuracy, is kept as ``value_pearson_r_graph_hops``). ``V`` is in local-metric steps, the geodesic
  in arena units, so the relative error uses the least-squares scale ``s = <V, d> / <V, V>``:
  ``mean |s V - d| / d`` over pairs with ``d`` above one step;
* planning cost per priority on the evaluation pairs: nodes expanded / generated per step of the returned path,
  and the path length relative to Dijkstra's;
* success against the step budget (paper Fig. 7): ``success_at_<k>_<policy>`` for ``k`` in :data:`SUCCESS_AT`,
  the share of episodes that reached the goal within ``min(k, eval.max_steps)`` steps;
* graph quality: ``graph/wall_crossing_edges``, the share of enabled metric edges whose straight segment between
  the two vertices' true positions crosses a wall (:func:`wall_crossing_share`; NaN off the Maze), and
  ``graph/metric_edges``, their number, both measured on the graph as it is when ``evaluate`` is called.

Evaluation does not change the run's graph: edges pruned by the planner during evaluation are restored.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from tensordict import TensorDict

from .._stats import pearson, steps_array, success_curve
from ..envs.factory import EnvKind, make_env
from ..envs.geodesic import wall_crossing_share
from ..graph import Priority
from ..planners import Baseline, make_baseline_policy

if TYPE_CHECKING:  # pragma: no cover
    from .parts import Parts

__all__ = ["evaluate", "progress_metrics", "maze_eval_pairs", "dmc_eval_pairs", "check_evaluable", "run_episodes",
           "planning_cost", "wall_crossing_share",
           "graph_wall_stats", "success_curve", "success_at_k", "SUCCESS_AT"]

#: Step budgets of the flat ``success_at_<k>_<policy>`` figures (each capped to ``eval.max_steps``).
SUCCESS_AT = (25, 50, 100)


def graph_wall_stats(parts: "Parts", walls=None) -> dict:
    """``{"graph/wall_crossing_edges": share, "graph/metric_edges": count}`` of :func:`wall_crossing_share` on the
    run's graph; cheap (no env is built). ``walls`` defaults to the config's maze layout (pass the env's
    ``walls`` when they changed during the run); the share is NaN off the Maze or without vertex positions."""
    graph = parts.graph
    if parts.cfg.env.kind != EnvKind.maze:
        count = graph.num_edges(include_disabled=False, kind="metric") if graph.num_vertices else 0
        return {"graph/wall_crossing_edges": float("nan"), "graph/metric_edges": count}
    if walls is None:
        from ..envs.layout import load_layout

        walls = load_layout(parts.cfg.env.layout).walls_tensor()
    share, count = wall_crossing_share(graph, walls)
    return {"graph/wall_crossing_edges": share, "graph/metric_edges": count}


def success_at_k(episode_steps: dict, max_steps: int, ks=SUCCESS_AT) -> dict:
    """``{"success_at_<k>_<policy>": share}`` for each policy of ``episode_steps`` (policy -> per-episode
    first-arrival steps, ``None`` for a failure) and each ``k`` of ``ks``: the share of episodes that reached the
    goal within ``min(k, max_steps)`` steps (the key keeps ``k``, so the keys do not depend on the config; for
    ``k >= max_steps`` the figure equals ``success_<policy>``). NaN for a policy without episodes."""
    out = {}
    for name, steps in episode_steps.items():
        a = steps_array(steps if steps is not None else [])
        for k in ks:
            kk = min(int(k), int(max_steps))
            out[f"success_at_{k}_{name}"] = float((np.isfinite(a) & (a <= kk)).mean()) if a.size else float("nan")
    return out


def maze_eval_pairs(env, n: int, kind: str, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` seeded (start, goal) position pairs at least five moves apart (geodesic >= 5 ``env.step_size``);
    ``kind="hard"`` keeps pairs whose geodesic is >= 1.3x the straight line (for ``c_maze``: across the wall),
    topped up with random pairs if too few. Works for every env with ``geodesic_oracle`` and ``sample_free``."""
    g = torch.Generator().manual_seed(seed)
    oracle = env.geodesic_oracle()
    cand_s, cand_g = env.sample_free(20 * n, generator=g, clearance=0.02), env.sample_free(20 * n, generator=g,
                                                                                        clearance=0.02)
    geo = oracle.distance(cand_s.double().numpy(), cand_g.double().numpy())
    euclid = (cand_s - cand_g).norm(dim=-1).double().numpy()
    ok = np.isfinite(geo) & (geo >= 5 * float(env.step_size) - 1e-9)
    if kind == "hard":
        hard = ok & (geo >= 1.3 * euclid)
        order = np.concatenate([np.nonzero(hard)[0], np.nonzero(ok & ~hard)[0]])
    else:
        order = np.nonzero(ok)[0]
    if len(order) < n:
        raise ValueError(f"only {len(order)} of eval.num_pairs={n} start/goal pairs at least five moves apart "
                         f"(geodesic >= 5 x env.step_size={float(env.step_size)}) were found among {20 * n} draws in "
                         f"this env (layout or map too small for the step?): lower env.step_size or eval.num_pairs")
    idx = torch.as_tensor(order[:n])
    return cand_s[idx], cand_g[idx]


#: dm-control evaluation pairs need at least this many env steps of the reference (the start is not within reach).
DMC_MIN_STEPS = 5


def dmc_eval_pairs(env, n: int, seed: int, max_steps: int, min_steps: int = DMC_MIN_STEPS
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` seeded (start, goal) configuration pairs ``[n, 2]`` (joint positions, both at rest) of a
    :class:`~uvpn_rl.envs.dmc.GoalDMControlEnv` that require navigation: the task's reference
    (:meth:`~uvpn_rl.envs.dmc.GoalDMControlEnv.reference_steps`) needs at least ``min_steps`` env steps, and at most
    ``max_steps`` (a pair nobody can solve within the episode measures nothing). Drawn as the env draws its goals,
    from their own generator (``seed``: held out from training's goals)."""
    rng = np.random.default_rng(seed)
    kept_s, kept_g, drawn = [], [], 0
    for _ in range(10):  # rounds of 20 n candidates (short episodes keep few of them)
        starts, goals = env.sample_configurations(20 * n, rng), env.sample_configurations(20 * n, rng)
        steps = env.reference_steps(starts, goals)
        ok = (steps >= min_steps) & (steps <= max_steps)
        kept_s.append(starts[ok])
        kept_g.append(goals[ok])
        drawn += 20 * n
        if sum(len(k) for k in kept_s) >= n:
            break
    starts, goals = np.concatenate(kept_s)[:n], np.concatenate(kept_g)[:n]
    if len(starts) < n:
        raise ValueError(f"only {len(starts)} of {drawn} drawn dm-control pairs need between {min_steps} and "
                         f"{max_steps} env steps (eval.max_steps) to reach the goal: raise eval.max_steps or "
                         f"env.action_repeat")
    return torch.as_tensor(starts), torch.as_tensor(goals)


def check_evaluable(cfg) -> None:
    """Fail at start, not after training, when the final evaluation could not run: the seeded start/goal pairs are
    drawn once here (:func:`maze_eval_pairs` on envs with a geodesic oracle, :func:`dmc_eval_pairs` on dm-control;
    both raise naming the values)."""
    if cfg.env.kind.has_oracle:
        env = make_env(dataclasses.replace(cfg.env, num_envs=cfg.eval.num_pairs,
                                           max_steps=max(cfg.env.max_steps, cfg.eval.max_steps)), seed=cfg.eval.seed)
        draw = lambda: maze_eval_pairs(env, cfg.eval.num_pairs, cfg.eval.pairs, cfg.eval.seed)  # noqa: E731
    elif cfg.env.kind == EnvKind.dmc:
        env = make_env(dataclasses.replace(cfg.env, num_envs=1), seed=cfg.eval.seed)
        draw = lambda: dmc_eval_pairs(env, cfg.eval.num_pairs, cfg.eval.seed, cfg.eval.max_steps)  # noqa: E731
    else:
        return
    try:
        draw()
    finally:
        env.close()


def run_episodes(env, policy, reset_td: TensorDict | None, max_steps: int) -> dict:
    """Run one episode per batch row with ``policy``; success = reached the goal within ``max_steps``.

    Returns ``success`` (share), ``steps`` (mean first-arrival step of the successes), ``success_mask`` (bool
    ``[n]``) and ``episode_steps`` (float ``[n]``: each episode's first-arrival step, NaN if it never arrived)."""
    td = env.reset(reset_td)
    n = td.batch_size.numel()
    success = torch.zeros(n, dtype=torch.bool)
    steps = torch.full((n,), float(max_steps))
    for t in range(max_steps):
        td = policy(td)
        td = env.step(td)
        nxt = td.get("next")
        s = nxt.get("success").reshape(n)
        new = s & ~success
        steps[new] = t + 1
        success |= s
        if success.all():
            break
        td = nxt.clone(False)
    return {"success": float(success.float().mean()),
            "steps": float(steps[success].mean()) if success.any() else float("nan"),
            "success_mask": success,
            "episode_steps": torch.where(success, steps, torch.full_like(steps, float("nan")))}


def _eval_env(parts: "Parts", n: int):
    c = parts.cfg
    env_cfg = dataclasses.replace(c.env, num_envs=n, max_steps=max(c.env.max_steps, c.eval.max_steps))
    if c.env.kind.has_oracle:
        return make_env(env_cfg, seed=c.eval.seed)
    from torchrl.envs import SerialEnv

    from ..envs.factory import EnvFactory

    env = SerialEnv(n, EnvFactory(env_cfg))
    env.set_seed(c.eval.seed)
    return env


def evaluate(parts: "Parts", run_dir: str | Path | None = None, details: dict | None = None) -> dict:
    """Evaluate ``parts`` (see the module doc); with ``run_dir`` the figures are written there.

    Returns flat summary figures only (no key starts with ``"_"``). ``details``, a dict, is filled with the raw
    data behind them: ``episode_steps`` (policy -> list of per-episode first-arrival steps, ``None`` for an
    episode that never reached the goal; the paper's Fig. 7), ``max_steps`` (``eval.max_steps``), ``value_v``
    (scaled predicted distances) and ``value_truth`` (their ground truth)."""
    c, spec, nets, graph = parts.cfg, parts.spec, parts.nets, parts.graph
    n = c.eval.num_pairs
    out: dict = {}
    if graph.num_vertices < 2:
        return out
    snapshot = graph.state_dict()
    episode_steps: dict = {}
    np_state = np.random.get_state() if c.env.kind == EnvKind.gym else None  # the training's stream, kept as it was
    try:
        env = _eval_env(parts, n)
        is_maze, has_oracle = c.env.kind == EnvKind.maze, c.env.kind.has_oracle
        # graph quality before the evaluation's own pruning (which is undone anyway)
        out.update(graph_wall_stats(parts, env.walls if is_maze else None))
        reset_td = None
        is_dmc, is_gym = c.env.kind == EnvKind.dmc, c.env.kind == EnvKind.gym
        gym_oracle = None
        if has_oracle:
            starts, goals = maze_eval_pairs(env, n, c.eval.pairs, c.eval.seed)
            reset_td = TensorDict(position=starts, goal_position=goals, batch_size=[n])
        elif is_dmc:  # seeded, held-out pairs that need navigation (the task's reference time)
            ref_env = _dmc_reference_env(parts)
            starts, goals = dmc_eval_pairs(ref_env, n, c.eval.seed, c.eval.max_steps)
            reset_td = TensorDict(init_qpos=starts, desired_goal_qpos=goals, batch_size=[n])
            out["eval_reference_steps_mean"] = float(ref_env.reference_steps(starts, goals).mean())
        elif is_gym:  # the env's own evaluation tasks, in turn (OGBench: 5), else its own seeded goals
            probe = make_env(c.env, seed=c.eval.seed)
            if probe.num_tasks:
                reset_td = TensorDict(task_id=torch.arange(n) % probe.num_tasks + 1, batch_size=[n])
            if probe.is_ogbench_maze and probe.observation_spec["observation"].shape[-1] == 2:
                gym_oracle = probe  # observations are positions: V can be scored against the maze's geodesic
            else:
                probe.close()
        planner_policy = parts.plan_following(n)
        keys = dict(observation_key=spec.obs_key, goal_key=spec.goal_key)
        policies = {"planner": planner_policy}
        trains = _method(parts).evaluated()  # each policy the method reports, with the loss entry training it
        for b in Baseline:
            if b not in trains:
                continue
            entry = parts.losses.get(trains[b]) if trains[b] is not None else None
            if trains[b] is not None and (entry is None or entry.steps == 0):  # not built (the latent model without
                continue  # algo.model_steps), or never trained (algo.gred_steps=0; a closing fit adds steps only to a
                #           loss that has some, UVPNTrainer.fit): no figure for that network
            policies[b.label] = make_baseline_policy(b, advantage=nets.advantage, goal_policy=nets.goal_policy,
                                                     inverse=nets.inverse, model=nets.model,
                                                     num_actions=spec.num_actions, **keys)
        for name, pol in policies.items():
            if reset_td is None:
                env.set_seed(c.eval.seed)  # same start/goal draws for every policy
            if is_gym:  # the benchmark draws its start / goal noise from numpy's global generator
                np.random.seed(c.eval.seed)
            res = run_episodes(env, pol, reset_td.clone() if reset_td is not None else None, c.eval.max_steps)
            out[f"success_{name}"] = res["success"]
            out[f"steps_{name}"] = res["steps"]
            if reset_td is not None and "task_id" in reset_td.keys():  # the benchmark's figure per task
                for k in reset_td["task_id"].unique().tolist():
                    rows = reset_td["task_id"] == k
                    out[f"success_{name}_task{k}"] = float(res["success_mask"][rows].float().mean())
            episode_steps[name] = [None if not np.isfinite(v) else int(v) for v in res["episode_steps"].tolist()]
            if name == "planner":
                out["planner_edges_pruned"] = planner_policy.total_pruned
                out["planner_plans_reused"] = planner_policy.plans_reused
                out["planner_plans_made"] = planner_policy.plans_made
                made = max(planner_policy.plans_made + planner_policy.plans_reused, 1)
                out["planner_expanded_per_call"] = planner_policy.total_expanded / made
        out.update(success_at_k(episode_steps, c.eval.max_steps))
        graph.load_state_dict(snapshot)  # undo the evaluation's pruning before measuring the rest
        # value accuracy
        value = _value_accuracy(parts, env if has_oracle else (ref_env if is_dmc else gym_oracle))
        out.update({k: v for k, v in value.items() if not k.startswith("_")})
        # planning cost per priority on the evaluation pairs
        if has_oracle:
            s_obs, g_obs = _obs_at(parts, env, starts), _obs_at(parts, env, goals)
        elif is_dmc:
            s_obs, g_obs = ref_env.observation_at(starts, spec.obs_key), ref_env.observation_at(goals, spec.obs_key)
        else:
            idx, info = parts.memory.path_sampler.sample(graph, n)
            s_obs = graph.vertex_data(spec.obs_key, idx)
            g_obs = graph.vertex_data(spec.obs_key, info["goal_index"])
        cost = planning_cost(parts, s_obs, g_obs, c.eval.priorities, c.eval.heuristic_weights)
        out.update(cost)
        if c.env.kind == EnvKind.street:  # the paper's Fig. 2: opposite corners, the map, the embedding
            from .street_study import street_study

            out.update(street_study(parts, env, run_dir))
        if run_dir is not None:
            from . import plots as P

            P.write_all(parts, Path(run_dir), env if is_maze else None, value, cost, s_obs, g_obs,
                        episode_steps=episode_steps, max_steps=c.eval.max_steps,
                        truth_label={EnvKind.street: "street distance (m)",
                                     EnvKind.dmc: "reference time to the goal (s)"}.get(c.env.kind))
        if details is not None:
            details.update(episode_steps=episode_steps, max_steps=int(c.eval.max_steps),
                           value_v=value["_v"] * value["value_scale"], value_truth=value["_truth"])
        env.close()
        if is_dmc:
            ref_env.close()
        if gym_oracle is not None:
            gym_oracle.close()
    finally:
        graph.load_state_dict(snapshot)
        if np_state is not None:
            np.random.set_state(np_state)
    return {k: v for k, v in out.items() if not k.startswith("_")}


def _method(parts: "Parts"):
    """The run's method (``parts.method``, or the one ``algo.name`` names for parts built without it)."""
    if parts.method is not None:
        return parts.method
    from .methods import get_method

    return get_method(parts.cfg.algo)


def _dmc_reference_env(parts: "Parts"):
    """One dm-control env of the run's task (pairs, observations at rest, the reference)."""
    return make_env(dataclasses.replace(parts.cfg.env, num_envs=1), seed=parts.cfg.eval.seed)


def _obs_at(parts: "Parts", env, positions: torch.Tensor) -> torch.Tensor:
    if hasattr(env, "observation_at"):  # envs whose observations are not their positions (streets)
        return env.observation_at(positions, parts.spec.obs_key)
    return env.render_points(positions) if parts.spec.pixels else positions


@torch.no_grad()
def _graph_hops_r(parts: "Parts") -> float:
    """Pearson r of ``V`` against hop counts between graph vertices on the training graph itself (the figure
    dm-control reported as ``value_pearson_r`` before it had a reference: it measures fit, not accuracy)."""
    c, value, graph = parts.cfg, parts.nets.value, parts.graph
    idx, info = parts.memory.path_sampler.sample(graph, c.eval.value_pairs)
    key = parts.spec.obs_key
    v = value.distance(graph.vertex_data(key, idx), graph.vertex_data(key, info["goal_index"])).double().numpy()
    truth = info["target_hops"].double().numpy()
    ok = np.isfinite(truth)
    return pearson(v[ok], truth[ok])


@torch.no_grad()
def _value_accuracy(parts: "Parts", oracle_env) -> dict:
    c, value, graph = parts.cfg, parts.nets.value, parts.graph
    extra = {}
    if oracle_env is not None and c.env.kind == EnvKind.dmc:  # the task's reference time, configurations at rest
        rng = np.random.default_rng(c.eval.seed + 1)
        m = c.eval.value_pairs
        p, q = oracle_env.sample_configurations(m, rng), oracle_env.sample_configurations(m, rng)
        truth = oracle_env.reference_time(p, q)
        key = parts.spec.obs_key
        v = value.distance(oracle_env.observation_at(p, key), oracle_env.observation_at(q, key)).double().numpy()
        unit = oracle_env.step_duration  # one env step of simulated time
        extra["value_pearson_r_graph_hops"] = _graph_hops_r(parts)
    elif oracle_env is not None and c.env.kind == EnvKind.gym:  # an OGBench maze: positions are observations
        rng = np.random.default_rng(c.eval.seed + 1)
        m = c.eval.value_pairs
        p, q = oracle_env.sample_free(m, rng), oracle_env.sample_free(m, rng)
        truth = oracle_env.geodesic_oracle().distance(p, q)
        v = value.distance(torch.as_tensor(p, dtype=torch.float32),
                           torch.as_tensor(q, dtype=torch.float32)).double().numpy()
        unit = parts.spec.step_size
    elif oracle_env is not None:
        gen = torch.Generator().manual_seed(c.eval.seed + 1)
        m = c.eval.value_pairs
        p, q = oracle_env.sample_free(m, generator=gen), oracle_env.sample_free(m, generator=gen)
        truth = oracle_env.geodesic_oracle().distance(p.double().numpy(), q.double().numpy())
        v = value.distance(_obs_at(parts, oracle_env, p), _obs_at(parts, oracle_env, q)).double().numpy()
        unit = parts.spec.step_size
    else:  # no ground truth: against hop counts on the graph (fit, not accuracy)
        idx, info = parts.memory.path_sampler.sample(graph, c.eval.value_pairs)
        key = parts.spec.obs_key
        v = value.distance(graph.vertex_data(key, idx), graph.vertex_data(key, info["goal_index"])).double().numpy()
        truth = info["target_hops"].double().numpy()
        unit = 1.0
    ok = np.isfinite(truth)
    v, truth = v[ok], truth[ok]
    scale = float((v * truth).sum() / max((v * v).sum(), 1e-12))
    far = truth > unit
    rel = float(np.mean(np.abs(scale * v[far] - truth[far]) / truth[far])) if far.any() else float("nan")
    return {"value_pearson_r": pearson(v, truth), "value_rel_error": rel, "value_scale": scale,
            "_v": v, "_truth": truth, **extra}


@torch.no_grad()
def planning_cost(parts: "Parts", start_obs: torch.Tensor, goal_obs: torch.Tensor, priorities,
                  heuristic_weights=()) -> dict:
    """Nodes expanded / generated per path step and length relative to Dijkstra, per priority; and for UVPN* at
    each of ``heuristic_weights`` (``D + w V``, keys ``<figure>_uvpn_star_w<w>``) when the priorities include it."""
    base = parts.planner("dijkstra")
    s, g = base.localize(start_obs), base.localize(goal_obs)
    ref = base.plan_indices(s, g, goal_obs)
    out = {}
    runs = [(p, Priority.parse(p, "priority").value, None) for p in priorities]
    if any(name == Priority.uvpn_star.value for _, name, _ in runs):
        runs += [(Priority.uvpn_star, f"{Priority.uvpn_star.value}_w{w:g}", float(w)) for w in heuristic_weights]
    for prio, name, weight in runs:
        planner = parts.planner(prio)
        if weight is not None:
            planner.heuristic_weight = weight
        res = planner.plan_indices(s, g, goal_obs)
        ok = res["reachable"] & ref["reachable"] & (ref["path_hops"] > 0)
        hops = res["path_hops"].clamp_min(1).double()
        if ok.any():
            out[f"expanded_per_step_{name}"] = float((res["nodes_expanded"][ok] / hops[ok]).mean())
            out[f"generated_per_step_{name}"] = float((res["nodes_generated"][ok] / hops[ok]).mean())
            out[f"plan_length_ratio_{name}"] = float((res["path_length"][ok] / ref["path_length"][ok]).mean())
        else:
            out[f"expanded_per_step_{name}"] = out[f"generated_per_step_{name}"] = float("nan")
            out[f"plan_length_ratio_{name}"] = float("nan")
        out[f"reachable_{name}"] = float(res["reachable"].double().mean())
    return out


@torch.no_grad()
def progress_metrics(parts: "Parts") -> dict:
    """The cheap part of an evaluation, for every iteration (no rollouts): the share of metric edges crossing a
    wall (maze) and the planning cost per priority between the seeded evaluation pairs (maze: their
    observations; elsewhere: pairs of graph vertices). Uses the oracle for measurement only, never for training."""
    c, graph = parts.cfg, parts.graph
    if graph.num_vertices < 2:
        return {}
    out = graph_wall_stats(parts)
    n = c.eval.num_pairs
    if c.env.kind.has_oracle:
        env = make_env(dataclasses.replace(c.env, num_envs=1), seed=c.eval.seed)
        starts, goals = maze_eval_pairs(env, n, c.eval.pairs, c.eval.seed)
        s_obs, g_obs = _obs_at(parts, env, starts), _obs_at(parts, env, goals)
        env.close()
    else:
        gen_state = torch.get_rng_state()  # measurement must not shift the training's random stream
        idx, info = parts.memory.path_sampler.sample(graph, n)
        torch.set_rng_state(gen_state)
        s_obs = graph.vertex_data(parts.spec.obs_key, idx)
        g_obs = graph.vertex_data(parts.spec.obs_key, info["goal_index"])
    out.update(planning_cost(parts, s_obs, g_obs, c.eval.priorities))
    return out
