"""The think-act-learn trainer (paper sections 2, 3.1, 4), constructible from plain Python.

    trainer = UVPNTrainer({"env": {...}, "iterations": 8, "run_dir": "runs/x"})
    summary = trainer.train()

One iteration, top to bottom (:meth:`UVPNTrainer.iteration`):

1. *act*: collect one batch with the configured TorchRL collector (the learned goal-conditioned policy with
   epsilon-uniform exploration; uniform at the first batch);
2. store the transitions in the trajectory replay buffer and insert them into the episodic memory graph
   (density eviction keeps it at constant size; trajectory edges carry the actions);
3. *learn*: train the local metric; refresh the cached embeddings and rebuild the metric edges;
4. distil the value ``V`` from graph shortest paths (Eq. 1);
5. train the UVPN advantage + inverse term (Eq. 3-4, relabelled goals), the stand-alone inverse model and GRED;
6. push the new weights to the collector's workers (*think*: the next batch is collected by the updated policy);
7. evaluate (every ``eval.every`` iterations and at the end), log, checkpoint.
"""

from __future__ import annotations

import json
import math
import random
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from ..envs.collectors import make_collector, shutdown
from ..envs.factory import EnvFactory, make_env
from ..graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler, NoveltyWriter
from ..modules import AdvantageHead, DistanceValue, GoalPolicy, InverseModel, LocalMetric, make_encoder
from ..objectives import GREDLoss, InverseModelLoss, LocalMetricLoss, UVPNLoss, ValueDistillationLoss
from ..planners import ExploringPlanPolicy, GoalReachingPolicy, GraphPlanner, PlanFollowingPolicy
from . import checkpoint as ckpt
from .config import TrainConfig, load_config

__all__ = ["UVPNTrainer"]

#: Keys ``summary.json`` always holds (with ``expanded_per_step_<p>`` / ``generated_per_step_<p>`` per priority).
SUMMARY_KEYS = ("value_pearson_r", "value_rel_error", "success_planner", "success_uvpn_policy",
                "success_gred_policy", "success_inverse_only", "graph_size", "env_frames", "wall_time_s")


class UVPNTrainer:
    """Think-act-learn on an episodic memory graph. ``cfg``: a :class:`TrainConfig` or a mapping of its keys."""

    def __init__(self, cfg: Any = None) -> None:
        self.cfg: TrainConfig = load_config(cfg)
        c = self.cfg
        self.run_dir = Path(c.run_dir or "outputs/run")
        if c.resume and not isinstance(c.resume, bool):
            self.run_dir = Path(str(c.resume))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if c.threads:
            torch.set_num_threads(c.threads)
        self._seed_everything(c.seed)
        # --- the environment's shapes and keys
        probe = make_env(c.env)
        self.pixels = c.env.obs_mode == "pixels"
        self.obs_key = "pixels" if self.pixels else "observation"
        self.goal_key = "goal_pixels" if self.pixels else "goal"
        self.obs_shape = tuple(probe.observation_spec[self.obs_key].shape[len(probe.batch_size):])
        self.num_actions = int(probe.action_spec.space.n)
        self.step_size = float(getattr(probe, "step_size", 1.0))
        probe.close()
        # --- networks, losses, optimisers
        a = c.algo
        kind = a.encoder if self.pixels else "mlp"
        enc = (lambda out: make_encoder(kind, self.obs_shape, out, hidden=(a.hidden, a.hidden))) if kind == "mlp" \
            else (lambda out: make_encoder(kind, self.obs_shape, out))
        nxt = ("next", self.obs_key)
        self.metric = LocalMetric(enc(a.metric_dim), observation_key=self.obs_key, other_key=nxt)
        self.value = DistanceValue(enc(a.latent_dim), observation_key=self.obs_key, goal_key=self.goal_key)
        self.advantage = AdvantageHead(enc(a.feature_dim), self.num_actions, feature_dim=a.feature_dim,
                                       observation_key=self.obs_key, goal_key=self.goal_key)
        self.inverse = InverseModel(enc(a.feature_dim), self.num_actions, feature_dim=a.feature_dim,
                                    observation_key=self.obs_key, next_observation_key=nxt)
        self.goal_policy = GoalPolicy(enc(a.feature_dim), self.num_actions, feature_dim=a.feature_dim,
                                      observation_key=self.obs_key, goal_key=self.goal_key)
        keys = dict(observation=self.obs_key, next_observation=nxt)
        self.losses = {
            "metric": LocalMetricLoss(self.metric, objective=a.metric_objective),
            "value": ValueDistillationLoss(self.value),
            "uvpn": UVPNLoss(self.advantage, self.value, beta=a.beta, advantage_clip=a.advantage_clip,
                             min_step_cost=a.min_step_cost, target_value_network=a.target_value, relabel_goals=True),
            "inverse": InverseModelLoss(self.inverse),
            "gred": GREDLoss(self.goal_policy, self.inverse, relabel=a.gred_relabel),
        }
        self.losses["metric"].set_keys(**keys)
        self.losses["value"].set_keys(observation=self.obs_key, goal=self.goal_key)
        self.losses["uvpn"].set_keys(goal=self.goal_key, **keys)
        self.losses["inverse"].set_keys(**keys)
        self.losses["gred"].set_keys(**keys)
        nets = {"metric": self.metric, "value": self.value, "uvpn": self.advantage, "inverse": self.inverse,
                "gred": self.goal_policy}
        self.optims = {k: torch.optim.Adam(nets[k].parameters(), lr=a.lr) for k in nets}
        self.target_updater = None
        if a.target_value:
            from torchrl.objectives import SoftUpdate

            self.target_updater = SoftUpdate(self.losses["uvpn"], tau=a.target_tau)
        # --- memory: trajectory replay buffer and the episodic memory graph
        g = c.graph
        self.graph = EpisodicMemoryGraph(g.capacity, max_degree=g.max_degree, trajectory_degree=g.trajectory_degree,
                                         r_max=g.r_max, r_min=g.r_min, fail_threshold=g.fail_threshold,
                                         num_masks=max(c.eval.num_pairs, c.env.num_envs, 1), density_p=g.density_p)
        writer = DensityEvictionWriter(p=g.density_p) if g.writer == "density" else NoveltyWriter(g.r_min)
        self.graph_rb = TensorDictReplayBuffer(storage=self.graph, writer=writer,
                                               sampler=GoalPairSampler(min_distance=g.min_target_distance),
                                               batch_size=a.batch_size)
        self.path_sampler = GoalPairSampler(min_distance=max(g.min_target_distance, 1e-6), return_path=True)
        self.replay = TensorDictReplayBuffer(storage=LazyTensorStorage(200_000), batch_size=a.batch_size)
        # --- the acting policy (synced to the collector's workers) and counters
        head = self.advantage if a.name == "uvpn" else self.goal_policy
        self.policy = GoalReachingPolicy(head, self.num_actions, beta=a.beta, sample=True, epsilon=1.0,
                                         observation_key=self.obs_key, goal_key=self.goal_key)  # uniform at first
        self.plan_policy = ExploringPlanPolicy(self.num_actions, epsilon=a.explore_epsilon,
                                               observation_key=self.obs_key, goal_key=self.goal_key)
        self.collect_policy = self.plan_policy if a.collect == "planner" else self.policy
        self.iteration = 0
        self.episode_base = 0  # added to the collector's trajectory ids (a resumed collector restarts them at 0)
        self.max_episode = -1
        self.env_frames = 0
        self.optim_steps = 0
        self.elapsed = 0.0
        self.logger = self._make_logger()
        if c.resume:
            self.load(self.run_dir)

    # ------------------------------------------------------------------------------------------ setup helpers
    @staticmethod
    def _seed_everything(seed: int) -> None:
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

    def _make_logger(self):
        from torchrl.record.loggers import get_logger

        lc = self.cfg.logger
        kwargs = {"project": lc.project} if lc.backend == "wandb" else {}
        try:
            return get_logger(lc.backend, logger_name=str(self.run_dir), experiment_name=lc.exp_name, **kwargs)
        except ImportError as e:
            raise ImportError(f"logger.backend={lc.backend!r} needs its package: pip install 'uvpn_rl[{lc.backend}]'"
                              f" ({e})") from e

    def _log(self, metrics: dict, step: int) -> None:
        for k, v in metrics.items():
            if isinstance(v, (int, float)) and math.isfinite(v):
                self.logger.log_scalar(k, float(v), step=step)

    # --------------------------------------------------------------------------------------------- the loop
    def train(self) -> dict:
        """Run the remaining iterations, evaluate, write ``summary.json`` and the plots; returns the summary."""
        c = self.cfg
        (self.run_dir / "config.json").write_text(json.dumps(_jsonable(c), indent=2, default=str))
        # Workers' env seeds are derived from (seed, iteration), so a resumed run does not replay old episodes.
        seed = c.seed + 1000 * self.iteration
        self.episode_base = self.max_episode + 1  # new ids for this collector's trajectories
        collector = make_collector({**_jsonable(c.collector), "seed": seed, "total_frames": -1},
                                   EnvFactory(c.env, seed=seed), self.collect_policy)
        from tqdm import tqdm

        bar = tqdm(total=c.iterations, initial=self.iteration, disable=not c.progress, desc="think-act-learn")
        t_start = time.perf_counter() - self.elapsed
        batches = iter(collector)
        try:
            while self.iteration < c.iterations:
                t0 = time.perf_counter()
                batch = next(batches)  # 1. act
                metrics = {"time/collect_s": time.perf_counter() - t0}
                metrics.update(self.iteration_step(batch))  # 2-5. store, learn
                collector.update_policy_weights_()  # 6. think: workers act with the new weights next
                self.iteration += 1
                self.elapsed = time.perf_counter() - t_start
                if c.eval.every and self.iteration % c.eval.every == 0 and self.iteration < c.iterations:
                    metrics.update({f"eval/{k}": v for k, v in self.evaluate(plots=False).items()})  # 7.
                metrics.update({"time/iteration_s": time.perf_counter() - t0, "time/elapsed_s": self.elapsed,
                                "train/env_frames": self.env_frames, "train/graph_size": self.graph.num_vertices})
                self._log(metrics, self.iteration)
                if (c.checkpoint_every and self.iteration % c.checkpoint_every == 0) or self.iteration == c.iterations:
                    self.save(self.run_dir)
                bar.set_postfix(frames=self.env_frames, graph=self.graph.num_vertices,
                                v_loss=f"{metrics.get('train/value/loss_value', float('nan')):.3f}", refresh=False)
                bar.update(1)
                if c.stop_after and self.iteration >= c.stop_after and self.iteration < c.iterations:
                    return {"stopped_at": self.iteration}
        finally:
            bar.close()
            shutdown(collector)
        summary = self.evaluate(plots=c.plots)
        summary.update(graph_size=self.graph.num_vertices, env_frames=self.env_frames,
                       wall_time_s=time.perf_counter() - t_start, iterations=self.iteration,
                       optim_steps=self.optim_steps)
        for k in SUMMARY_KEYS:  # always present (NaN when the graph was too small to evaluate)
            summary.setdefault(k, float("nan"))
        self._log({f"eval/{k}": v for k, v in summary.items()}, self.iteration)
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True))
        print_summary(summary)
        return summary

    def iteration_step(self, batch: TensorDict) -> dict:
        """Steps 2-5 of one iteration on a collected batch; returns the iteration's training metrics."""
        a = self.cfg.algo
        metrics = {}
        t = time.perf_counter()
        self.store(batch)  # 2. replay buffer + graph insertion
        metrics["time/store_s"] = time.perf_counter() - t
        t = time.perf_counter()
        metrics.update(self._fit("metric", a.metric_steps, self.replay.sample))  # 3. local metric
        self.refresh_graph()  # 3. embeddings + metric edges
        metrics["time/metric_s"] = time.perf_counter() - t
        t = time.perf_counter()
        metrics.update(self._fit("value", a.value_steps, self._value_batch))  # 4. value distillation
        metrics["time/value_s"] = time.perf_counter() - t
        t = time.perf_counter()
        metrics.update(self._fit("uvpn", a.uvpn_steps, self.replay.sample))  # 5. advantage + inverse term
        metrics.update(self._fit("inverse", a.inverse_steps, self.replay.sample))
        metrics.update(self._fit("gred", a.gred_steps, self._path_batch))
        metrics["time/policy_s"] = time.perf_counter() - t
        self.policy.epsilon = a.explore_epsilon
        if a.collect == "planner":  # think: the next batch is collected by following plans on this graph
            if self.plan_policy.policy is None:
                self.plan_policy.policy = self.plan_following(self.cfg.env.num_envs)
            self.plan_policy.policy.reset_state()  # new vertices and edges: drop cached plans
            self.plan_policy.policy.planner.refresh()  # the value net changed: re-embed the vertices
        metrics["train/graph_edges"] = int((self.graph._arrays["nbr"] >= 0).sum())
        return metrics

    # ------------------------------------------------------------------------------------------ the pieces
    def store(self, batch: TensorDict) -> None:
        """Flatten a collected batch into transitions; extend the replay buffer; insert vertices into the graph."""
        flat = batch.reshape(-1)
        self.env_frames += flat.numel()
        nxt = ("next", self.obs_key)
        keys = [self.obs_key, "action", nxt, "position", ("next", "position")]
        trans = flat.select(*keys, strict=False)
        self.replay.extend(trans)
        n = min(flat.numel(), self.cfg.graph.insert_per_iteration)
        rows = flat[-n:] if n < flat.numel() else flat
        with torch.no_grad():
            emb = self.metric.embed(rows[self.obs_key])
        episode = rows.get(("collector", "traj_ids"), None)
        step = rows.get("step_count", None)
        vertices = TensorDict({self.obs_key: rows[self.obs_key], "embedding": emb.float(),
                               "action": rows["action"].long()}, batch_size=[rows.numel()])
        if "position" in rows.keys():
            vertices["position"] = rows["position"]
        if episode is not None and step is not None:
            vertices["episode"] = episode.reshape(-1).long() + self.episode_base
            vertices["step"] = step.reshape(-1).long()
            self.max_episode = max(self.max_episode, int(vertices["episode"].max()))
        self.graph_rb.extend(vertices)

    def refresh_graph(self) -> None:
        """Re-embed every vertex with the retrained local metric and rebuild the metric edges."""
        if self.graph.num_vertices == 0:
            return
        live = self.graph.live_indices()
        obs = self.graph._storage.get(self.obs_key)[live]
        with torch.no_grad():
            emb = torch.cat([self.metric.embed(obs[i:i + 4096]) for i in range(0, obs.shape[0], 4096)])
        self.graph.rebuild_metric_edges(embeddings=emb.float())

    def _value_batch(self) -> TensorDict:
        td = self.graph_rb.sample()
        goal_obs = self.graph._storage.get(self.obs_key)[td["goal_index"]]
        return TensorDict({self.obs_key: td[self.obs_key], self.goal_key: goal_obs,
                           "target_length": td["target_length"].float()}, batch_size=td.batch_size)

    def _path_batch(self) -> TensorDict:
        idx, info = self.path_sampler.sample(self.graph, self.cfg.algo.gred_paths)
        path = info["path"]
        if self.cfg.algo.gred_spacing > 0:
            path = self._thin_paths(path, self.cfg.algo.gred_spacing)
        obs = self.graph._storage.get(self.obs_key)[path.clamp_min(0)]
        return TensorDict({"path_observations": obs, "path_mask": path >= 0}, batch_size=[path.shape[0]])

    def _thin_paths(self, path: torch.Tensor, spacing: float) -> torch.Tensor:
        """Keep the vertices of each path where its length crosses a multiple of ``spacing`` (and both ends), so
        that the inverse-model teacher of GRED sees successive vertices about one step apart."""
        out = torch.full_like(path, -1)
        for r, row in enumerate(path.numpy()):
            p = row[row >= 0]
            if len(p) < 2:
                out[r, : len(p)] = torch.as_tensor(p)
                continue
            cum = np.concatenate([[0.0], np.cumsum(self.graph.path_edge_weights(p))])
            keep = np.flatnonzero(np.diff(np.floor(cum / spacing), prepend=-1.0) > 0)
            if keep[-1] != len(p) - 1:
                keep = np.append(keep, len(p) - 1)
            out[r, : len(keep)] = torch.as_tensor(p[keep])
        return out

    def _fit(self, name: str, steps: int, sample: Callable[[], TensorDict]) -> dict:
        """``steps`` Adam steps of one loss; returns the mean of its outputs as ``train/<name>/<key>``."""
        if steps <= 0 or len(self.replay) < 2 or self.graph.num_vertices < 2:
            return {}
        loss_module, opt = self.losses[name], self.optims[name]
        sums: dict[str, float] = {}
        for _ in range(steps):
            out = loss_module(sample())
            total = sum(v for k, v in out.items() if k.startswith("loss_"))
            opt.zero_grad(set_to_none=True)
            total.backward()
            opt.step()
            if name == "uvpn" and self.target_updater is not None:
                self.target_updater.step()
            for k, v in out.items():
                if v.numel() == 1:
                    sums[k] = sums.get(k, 0.0) + float(v.detach())
        self.optim_steps += steps
        return {f"train/{name}/{k}": v / steps for k, v in sums.items()}

    # ------------------------------------------------------------------------------------------ evaluation
    def planner(self, priority: str | None = None) -> GraphPlanner:
        """A :class:`GraphPlanner` on the trainer's graph and networks."""
        p = self.cfg.planner
        return GraphPlanner(self.graph, self.metric, value=self.value, priority=priority or p.priority,
                            heuristic_weight=p.heuristic_weight, observation_key=self.obs_key,
                            goal_key=self.goal_key, vertex_observation_key=self.obs_key)

    def plan_following(self, num_envs: int) -> PlanFollowingPolicy:
        """A :class:`PlanFollowingPolicy` on the trainer's graph, planner config and low-level network."""
        p = self.cfg.planner
        low = self.inverse if p.low_level == "inverse" else self.advantage
        return PlanFollowingPolicy(self.planner(), low, num_envs=num_envs, fail_steps=p.fail_steps,
                                   reach_radius=p.reach_radius, horizon=p.horizon, stall_steps=p.stall_steps,
                                   prune=p.prune, prune_radius=p.prune_radius, evict_after=p.evict_after,
                                   soft_prune=p.soft_prune,
                                   cache_plans=p.cache_plans, mark_visited=p.mark_visited)

    def evaluate(self, plots: bool = False) -> dict:
        """Success rates, value accuracy and planning cost (see :mod:`uvpn_rl.trainers.evaluation`)."""
        from .evaluation import evaluate

        return evaluate(self, plots=plots)

    # ------------------------------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "nets": {k: m.state_dict() for k, m in self.losses.items()},
            "optims": {k: o.state_dict() for k, o in self.optims.items()},
            "graph": self.graph.state_dict(), "graph_writer": self.graph_rb.writer.state_dict(),
            "replay": self.replay.state_dict(),
            "policy": self.policy.state_dict(),
            "counters": {"iteration": self.iteration, "env_frames": self.env_frames, "max_episode": self.max_episode,
                         "optim_steps": self.optim_steps, "elapsed": self.elapsed},
            "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()},
            "config": _jsonable(self.cfg),
        }

    def load_state_dict(self, sd: dict) -> None:
        for k, m in self.losses.items():
            m.load_state_dict(sd["nets"][k])
        for k, o in self.optims.items():
            o.load_state_dict(sd["optims"][k])
        self.graph.load_state_dict(sd["graph"])
        self.graph_rb.writer.load_state_dict(sd["graph_writer"])
        self.replay.load_state_dict(sd["replay"])
        self.policy.load_state_dict(sd["policy"])
        cnt = sd["counters"]
        self.iteration, self.env_frames = int(cnt["iteration"]), int(cnt["env_frames"])
        self.optim_steps, self.elapsed = int(cnt["optim_steps"]), float(cnt["elapsed"])
        self.max_episode = int(cnt.get("max_episode", -1))
        if self.cfg.algo.collect == "planner" and self.iteration > 0:
            self.plan_policy.policy = self.plan_following(self.cfg.env.num_envs)
        torch.set_rng_state(sd["rng"]["torch"])
        np.random.set_state(sd["rng"]["numpy"])
        random.setstate(sd["rng"]["python"])

    def save(self, run_dir: str | Path) -> Path:
        """Atomically write ``run_dir/checkpoint.pt`` (the previous one is kept as ``checkpoint.pt.prev``)."""
        return ckpt.save_atomic(self.state_dict(), Path(run_dir) / ckpt.CHECKPOINT_NAME)

    def load(self, run_dir: str | Path) -> None:
        """Resume from ``run_dir/checkpoint.pt``; a missing or corrupt file raises with its path."""
        self.load_state_dict(ckpt.load(Path(run_dir) / ckpt.CHECKPOINT_NAME))


def _jsonable(cfg) -> Any:
    import dataclasses

    return dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else cfg


def print_summary(summary: dict) -> None:
    """The final evaluation as a two-column table."""
    width = max(len(k) for k in summary)
    print("\n" + "=" * (width + 16))
    for k in sorted(summary):
        v = summary[k]
        print(f"{k:<{width}}  {v:>12.4f}" if isinstance(v, float) else f"{k:<{width}}  {v!s:>12}")
    print("=" * (width + 16))
