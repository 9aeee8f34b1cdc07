"""The think-act-learn trainer (paper sections 2, 3.1, 4), constructible from plain Python.

    trainer = UVPNTrainer({"env": {...}, "iterations": 8, "run_dir": "runs/x"})
    summary = trainer.train()

The trainer is a loop over its :class:`~uvpn_rl.trainers.parts.Parts` (``make_parts(cfg)``, or parts you built).
One iteration, top to bottom (:meth:`UVPNTrainer.train` and :meth:`UVPNTrainer.learn`):

1. *think*, then *act*: at the iteration's reset point the latest weights (and graph snapshot) go to the
   collector's workers, every env is reset and every worker RNG seeded from the iteration; then collect one batch
   with the configured TorchRL collector (the learned goal-conditioned policy with epsilon-uniform exploration,
   uniform at the first batch; a share of the episodes follows plans on the graph snapshot);
2. store the transitions in the trajectory replay buffer and insert them into the episodic memory graph
   (density eviction keeps it at constant size; trajectory edges carry the actions);
3. *learn*: train the local metric; refresh the cached embeddings and rebuild the metric edges;
4. distil the value ``V`` from graph shortest paths (Eq. 1);
5. train the UVPN advantage + inverse term (Eq. 3-4, relabelled goals), the stand-alone inverse model and GRED;
6. evaluate (every ``eval.every`` iterations and at the end), log, checkpoint (versioned, see
   :mod:`~uvpn_rl.trainers.checkpoint`).

Resume is exact: everything that shapes the future is in the checkpoint (networks, optimisers, target networks,
the graph with its edge records, the replays, counters, history, the learner's torch / numpy / python RNGs, the
collection policy's epoch), and the collectors' state is rebuilt at the reset point from the iteration's seed. A run
killed at any moment and resumed writes the same ``summary.json`` as the uninterrupted run (timings aside) with
the deterministic collectors (``single``, ``multi_sync``, synchronous Ray); ``multi_async`` is not deterministic
even uninterrupted (batches come from whichever worker is ready first).
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from .._timing import Timer
from ..collectors import check_workers, make_collector, reseed, shutdown
from ..envs.factory import EnvFactory
from . import checkpoint as ckpt
from .config import SUMMARY_KEYS, LrDecay, TrainConfig, load_config
from .evaluation import check_evaluable, evaluate, progress_metrics
from .methods import get_method
from .parts import Parts, make_logger, make_parts

__all__ = ["UVPNTrainer", "SUMMARY_KEYS", "print_summary", "config_changes", "RESUME_FREE"]



@dataclasses.dataclass
class Counters:
    """The loop's counters (checkpointed)."""

    iteration: int = 0
    env_frames: int = 0
    optim_steps: int = 0
    elapsed: float = 0.0
    max_episode: int = -1  # largest trajectory id stored (each batch's ids are renumbered from the next one)
    data_transitions: int = 0  # transitions of data.path in the replay (0: none loaded yet)
    data_cursor: int = 0  # dataset rows offered to the graph so far (it cycles through them)


class UVPNTrainer:
    """Think-act-learn on an episodic memory graph.

    Args:
        cfg: a :class:`TrainConfig` or a mapping of its keys.
        parts: the run's parts (default ``make_parts(cfg)``, built after seeding).
    """

    def __init__(self, cfg: Any = None, parts: Parts | None = None) -> None:
        self.cfg: TrainConfig = load_config(cfg)
        c = self.cfg
        self.run_dir = Path(c.run_dir or "outputs/run")
        if c.resume and not isinstance(c.resume, bool):
            self.run_dir = Path(str(c.resume))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        c.run_dir = str(self.run_dir)  # where the parts keep their files (the memory-mapped pixel replay)
        if c.threads:
            torch.set_num_threads(c.threads)
        random.seed(c.seed)
        np.random.seed(c.seed)
        torch.manual_seed(c.seed)
        check_evaluable(c)  # the final evaluation's pairs exist (raises naming the values before any training)
        self.parts = make_parts(c) if parts is None else parts
        self.method = self.parts.method if self.parts.method is not None else get_method(c.algo)
        self.counters = Counters()
        self.history: list[dict] = []  # progress measurements per iteration (checkpointed)
        self.checkpoint_failures = 0  # saves that failed (warned) in this process
        self.timer = Timer()
        self.logger = make_logger(c.logger, self.run_dir)
        self._data_rows: TensorDictBase | None = None  # the dataset rows the graph is offered (data.path)
        if c.resume:
            self.load(self.run_dir, check_config=True)

    # --------------------------------------------------------------------------------------------- the loop
    def train(self) -> dict:
        """Run the remaining iterations, evaluate, write ``summary.json`` and the plots; returns the summary."""
        c, n = self.cfg, self.counters
        (self.run_dir / "config.json").write_text(json.dumps(dataclasses.asdict(c), indent=2, default=str))
        # no collector when no iteration is left (a finished run resumed to be evaluated again): torchrl's weight-sync
        # scheme of a collector that never ran can hang the interpreter's exit in its finaliser
        if c.data.path is not None and n.data_transitions == 0:
            self.load_data()
        collector = self._collector() if n.iteration < c.iterations and c.data.collect else None
        from tqdm import tqdm

        bar = tqdm(total=c.iterations, initial=n.iteration, disable=not c.progress, desc="think-act-learn")
        t_start = time.perf_counter() - n.elapsed
        batches = iter(collector) if collector is not None else iter(())
        try:
            while n.iteration < c.iterations:
                with self.timer("iteration"):
                    with self.timer("collect"):
                        try:
                            self.method.on_iteration_start(self)
                            batch = None
                            if collector is not None:
                                self._reset_point(collector)
                                batch = next(batches)  # 1. act
                        except Exception as e:  # a dead worker: say which, not torchrl's timeout
                            check_workers(collector, cause=e)
                            raise
                    metrics = self.learn(batch)  # 2-5. store, learn
                    n.iteration += 1
                    n.elapsed = time.perf_counter() - t_start
                    with self.timer("progress_eval"):  # 6. cheap measurements every iteration (Fig. 3 curve)
                        progress = progress_metrics(self.parts)
                    metrics.update({f"eval/{k}": v for k, v in progress.items()})
                    self.history.append({"iteration": n.iteration, "env_frames": n.env_frames, **progress})
                    if c.eval.every and n.iteration % c.eval.every == 0 and n.iteration < c.iterations:
                        metrics.update({f"eval/{k}": v for k, v in self.evaluate(plots=False).items()})  # 6.
                metrics.update(self.timer.pop())
                metrics.update({"time/elapsed_s": n.elapsed, "train/env_frames": n.env_frames,
                                "train/graph_size": self.parts.graph.num_vertices})
                self._log(metrics, n.iteration)
                if (c.checkpoint_every and n.iteration % c.checkpoint_every == 0) or n.iteration == c.iterations:
                    self._save_or_warn()
                bar.set_postfix(frames=n.env_frames, graph=self.parts.graph.num_vertices,
                                v_loss=f"{metrics.get('train/value/loss_value', float('nan')):.3f}", refresh=False)
                bar.update(1)
                if c.stop_after and c.stop_after <= n.iteration < c.iterations:
                    return {"stopped_at": n.iteration}
        finally:
            bar.close()
            if collector is not None:
                shutdown(collector)
        summary = self.evaluate(plots=c.plots)
        if c.data.path is not None:
            summary["data_transitions"] = n.data_transitions
        summary.update(graph_size=self.parts.graph.num_vertices, env_frames=n.env_frames,
                       wall_time_s=time.perf_counter() - t_start, iterations=n.iteration, optim_steps=n.optim_steps)
        wall = [h.get("graph/wall_crossing_edges", float("nan")) for h in self.history]
        summary.update(wall_crossing_edges_first=wall[0] if wall else float("nan"),
                       wall_crossing_edges_last=wall[-1] if wall else float("nan"),
                       blocked_pairs=self.parts.graph.num_blocked_pairs,
                       tight_loop=bool(c.graph.persistent_pruning and c.algo.planner_collect_fraction > 0))
        for k in SUMMARY_KEYS:  # always present (NaN when the graph was too small to evaluate)
            summary.setdefault(k, float("nan"))
        self._log({f"eval/{k}": v for k, v in summary.items()}, n.iteration)
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True))
        (self.run_dir / "eval_history.json").write_text(json.dumps(self.history, indent=1))
        if c.plots and self.history:
            from .plots import plot_planning_cost_curve

            plot_planning_cost_curve(self.history, self.run_dir / "planning_cost_curve.png")
        print_summary(summary)
        return summary

    def _reset_point(self, collector) -> None:
        """Where every iteration starts: the policy's new epoch and the latest weights pushed to the workers (6.
        *think*: this batch is collected by the updated policy), then every env reset and every worker RNG seeded
        from the iteration (:func:`~uvpn_rl.collectors.reseed`)."""
        check_workers(collector)  # before the weight push, which would wait a minute for a dead worker's answer
        self.parts.collect_policy.start_epoch()
        collector.update_policy_weights_()
        reseed(collector, self._collector_seed(self.counters.iteration))

    def _collector_seed(self, iteration: int) -> int:
        """Seed of the envs and workers at the start of ``iteration``: ``collector.seed`` (default: the run's seed)
        plus ``1000 x iteration``."""
        c = self.cfg
        return (c.collector.seed if c.collector.seed is not None else c.seed) + 1000 * iteration

    def _collector(self):
        """The collector for the remaining iterations: exactly ``iterations - done`` batches.

        Each iteration starts from a reset point (:func:`~uvpn_rl.collectors.reseed`): every env reset, envs and
        worker RNGs seeded from :meth:`_collector_seed`. An episode never spans two iterations, and what an
        iteration collects depends only on that seed and the checkpointed state, so a run resumed from a checkpoint
        continues as the uninterrupted run would (deterministic kinds: single, multi_sync, synchronous Ray).
        Building the collector leaves this process's RNGs as they were."""
        c, n = self.cfg, self.counters
        seed = self._collector_seed(n.iteration)
        remaining = (c.iterations - n.iteration) * c.collector.frames_per_batch
        cfg = dataclasses.replace(c.collector, seed=seed, total_frames=max(remaining, c.collector.frames_per_batch))
        rng = (np.random.get_state(), random.getstate())
        with torch.random.fork_rng(devices=[]):
            collector = make_collector(cfg, EnvFactory(c.env, seed=seed), self.parts.collect_policy)
        if c.threads:  # TorchRL's multi-process collectors set this process's threads (collector.main_threads)
            torch.set_num_threads(c.threads)
        np.random.set_state(rng[0])
        random.setstate(rng[1])
        return collector

    # ------------------------------------------------------------------------------------------- datasets
    def load_data(self) -> int:
        """Put every transition of ``data.path`` into the replay (checked against the env first: a bad dataset
        stores nothing); the graph is offered its episodes ``graph.insert_per_iteration`` rows per iteration
        (:meth:`learn`). Returns the number of transitions."""
        data = self._dataset()
        n = self.counters
        n.data_transitions = self.parts.memory.store_dataset(data)
        n.max_episode = max(n.max_episode, int(data["episode"].max()))
        self._data_rows = self._strided(data)  # read once: the graph's rows come from the same load
        return n.data_transitions

    def _dataset(self) -> TensorDictBase:
        from ..data import load_goal_dataset
        from ..envs.factory import make_env

        env = make_env(self.cfg.env)
        try:
            return load_goal_dataset(self.cfg.data.path, env)
        finally:
            env.close()

    def data_rows(self) -> TensorDictBase:
        """The dataset rows the graph is offered, in the order it is offered them: every ``data.graph_stride``-th
        step of each episode (steps renumbered ``step // stride``, so that the trajectory edges link them), the
        episodes in a seeded random order."""
        if self._data_rows is None:  # a resumed run: the replay came from the checkpoint, the rows from the file
            self._data_rows = self._strided(self._dataset())
        return self._data_rows

    def _strided(self, data: TensorDictBase) -> TensorDictBase:
        k = self.cfg.data.graph_stride
        rows = data[data["step_count"].reshape(-1) % k == 0]
        gen = torch.Generator().manual_seed(self.cfg.seed)
        perm = torch.randperm(int(rows["episode"].max()) + 1, generator=gen)
        order = np.lexsort((rows["step_count"].reshape(-1).numpy(), perm[rows["episode"]].numpy()))
        rows = rows[torch.as_tensor(order)]
        rows["step_count"] = rows["step_count"] // k
        return rows

    def _offer_data(self) -> None:
        """The next ``graph.insert_per_iteration`` dataset rows offered to the graph (cycling)."""
        rows, n = self.data_rows(), self.counters
        m = min(self.parts.memory.insert_per_iteration, rows.numel())
        idx = (n.data_cursor + torch.arange(m)) % rows.numel()
        chunk = rows[idx]
        self.parts.memory.insert_vertices(chunk, self.parts.nets.metric.embed, chunk["episode"], chunk["step_count"])
        n.data_cursor += m

    def learn(self, batch: TensorDictBase | None) -> dict:
        """Steps 2-5 of one iteration on a collected batch (``None``: learning from ``data.path`` alone); returns
        the iteration's training metrics."""
        p, n, t = self.parts, self.counters, self.timer
        metrics: dict = {}
        graph = p.graph
        pruned0, restored0 = graph.pruned_events, graph.restored_events
        reports = {"reports_failed": 0, "reports_reached": 0, "walks_restored": 0}
        with t("store"):  # 2. replay buffer + graph insertion; the plan followers' traversal reports
            if self.cfg.data.path is not None:
                self._offer_data()
            if batch is not None:
                # reports first: they name vertices of the snapshot the batch was collected on, which storing the
                # batch may evict
                reports = p.memory.apply_reports(batch)
                # the batch's trajectory ids renumbered from the next free one: the same in every run of one seed
                # (a multi-process collector's own ids depend on which worker ends an episode first) and after a
                # resume
                frames, max_episode = p.memory.store(batch, p.nets.metric.embed, episode_offset=n.max_episode + 1)
                n.env_frames += frames
                n.max_episode = max(n.max_episode, max_episode)
        last = n.iteration + 1 == self.cfg.iterations
        a = self.cfg.algo
        for phase, names in self.phases():
            with t(phase):
                for name in names:  # 3-5. the method's entries (the last iteration adds their closing fits)
                    entry = p.losses[name]
                    extra = entry.final_steps if last else 0
                    metrics.update(self.fit(name, extra, a.final_lr_decay if extra else LrDecay.constant,
                                            a.final_lr if extra else None))
                    if entry.after_fit is not None:  # e.g. the metric's: embeddings + metric edges
                        metrics.update(entry.after_fit())
        p.policy.epsilon = self.cfg.algo.explore_epsilon
        p.collect_policy.mirror.capture(graph)  # think: the next batch follows plans on this graph
        metrics.update({"train/graph_edges": graph.num_edges(),
                        "train/graph/pruned_edges": graph.pruned_events - pruned0,
                        "train/graph/restored_edges": graph.restored_events - restored0,
                        "train/graph/blocked_pairs": graph.num_blocked_pairs,
                        "train/graph/reports_failed": reports["reports_failed"],
                        "train/graph/reports_reached": reports["reports_reached"],
                        "train/graph/walks_restored": reports["walks_restored"],
                        "train/graph/shortcuts_filtered": graph.shortcuts_filtered})
        if batch is not None and "plan_row" in batch.keys():
            metrics["train/collect/plan_share"] = float(batch["plan_row"].float().mean())
        self.method.after_learn(self, metrics)
        return metrics

    def phases(self) -> list[tuple[str, list[str]]]:
        """The learn phase's order: ``(timing phase, entry names)`` in the order of the method's loss entries
        (consecutive entries of one phase together)."""
        out: list[tuple[str, list[str]]] = []
        for name, entry in self.parts.losses.items():
            if out and out[-1][0] == entry.phase:
                out[-1][1].append(name)
            else:
                out.append((entry.phase, [name]))
        return out

    def fit(self, name: str, extra_steps: int = 0, decay: LrDecay | str = LrDecay.constant,
            lr: float | None = None) -> dict:
        """``steps`` (+ ``extra_steps``) optimiser steps of one loss entry; returns the mean of its outputs as
        ``train/<name>/<key>``. ``lr`` (None: the optimiser's own) is the learning rate of these steps;
        ``decay="cosine"`` lowers it to 0 along a half cosine over them. The optimiser's learning rate is set back
        after them."""
        if lr is not None and not (math.isfinite(lr) and lr > 0):
            raise ValueError(f"fit: lr must be a finite number > 0 or None, got {lr}")
        entry = self.parts.losses.get(name)
        if entry is None:  # a loss this run does not have (the latent model without algo.model_steps)
            return {}
        steps = entry.steps + (int(extra_steps) if entry.steps > 0 else 0)
        if steps <= 0 or not self.parts.memory.ready:
            return {}
        cosine = LrDecay.parse(decay, "decay") is LrDecay.cosine
        groups = entry.optimizer.param_groups
        lr0 = [gr["lr"] for gr in groups]
        base = lr0 if lr is None else [float(lr)] * len(groups)
        for gr, b in zip(groups, base):
            gr["lr"] = b
        sums: dict[str, float] = {}
        for k in range(steps):
            if cosine:
                for gr, b in zip(groups, base):
                    gr["lr"] = b * 0.5 * (1.0 + math.cos(math.pi * k / steps))
            out = entry.loss(entry.batch())
            total = sum(v for key, v in out.items() if key.startswith("loss_"))
            entry.optimizer.zero_grad(set_to_none=True)
            total.backward()
            entry.optimizer.step()
            if entry.after_step is not None:
                entry.after_step()
            for key, v in out.items():
                if v.numel() == 1:
                    sums[key] = sums.get(key, 0.0) + float(v.detach())
        for gr, b in zip(groups, lr0):
            gr["lr"] = b
        self.counters.optim_steps += steps
        return {f"train/{name}/{k}": v / steps for k, v in sums.items()}

    def evaluate(self, plots: bool = False) -> dict:
        """Success rates, value accuracy and planning cost (see :func:`uvpn_rl.trainers.evaluation.evaluate`)."""
        summary = evaluate(self.parts, run_dir=self.run_dir if plots else None)
        self.method.after_evaluation(self, summary)
        return summary

    def _log(self, metrics: dict, step: int) -> None:
        for k, v in metrics.items():
            if isinstance(v, (int, float)) and math.isfinite(v):
                self.logger.log_scalar(k, float(v), step=step)

    # ------------------------------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        p = self.parts
        return {
            "nets": {k: e.loss.state_dict() for k, e in p.losses.items()},
            "optims": {k: e.optimizer.state_dict() for k, e in p.losses.items()},
            **p.memory.state_dict(),
            "policy": p.collect_policy.state_dict(),  # the learned policy, the networks and the graph mirror
            "counters": dataclasses.asdict(self.counters),
            "history": list(self.history),
            "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()},
            "config": dataclasses.asdict(self.cfg),
        }

    def load_state_dict(self, sd: dict) -> None:
        p = self.parts
        self.method.upgrade_checkpoint(sd)  # what checkpoints of earlier releases lack
        for k, e in p.losses.items():
            if k not in sd["nets"]:
                raise ValueError(f"the checkpoint has no {k!r} network (written by a run without it): this run's "
                                 f"config builds it (e.g. algo.model_steps > 0 for 'model'); resume with the config "
                                 f"the checkpoint was written with")
            e.loss.load_state_dict(sd["nets"][k])
            e.optimizer.load_state_dict(sd["optims"][k])
        p.memory.load_state_dict(sd)
        policy = dict(sd["policy"])
        policy.setdefault("epoch", torch.zeros((), dtype=torch.int64))  # checkpoints of earlier releases
        p.collect_policy.load_state_dict(policy)
        self.counters = Counters(**sd["counters"])
        self.history = list(sd.get("history", []))
        torch.set_rng_state(sd["rng"]["torch"])
        np.random.set_state(sd["rng"]["numpy"])
        random.setstate(sd["rng"]["python"])

    def save(self, run_dir: str | Path) -> Path:
        """Write the state as checkpoint version ``iteration`` under ``run_dir/checkpoints`` (the newest
        ``checkpoint_keep`` versions are kept; see :mod:`uvpn_rl.trainers.checkpoint`). A failed write raises
        :class:`~uvpn_rl.trainers.checkpoint.CheckpointSaveError` and leaves the previous version intact."""
        return ckpt.save(self.state_dict(), run_dir, self.counters.iteration, keep=self.cfg.checkpoint_keep)

    def _save_or_warn(self) -> None:
        """Checkpoint during training: a failed save (e.g. no space left) is warned about, naming the intact
        version, and training goes on; the next save tries again."""
        try:
            with self.timer("checkpoint"):
                self.save(self.run_dir)
        except ckpt.CheckpointSaveError as e:
            self.checkpoint_failures += 1
            warnings.warn(str(e), RuntimeWarning, stacklevel=2)

    def load(self, run_dir: str | Path, check_config: bool = False) -> None:
        """Resume from the newest good checkpoint of ``run_dir`` (a corrupt one is skipped with a warning naming
        it); none at all raises ``FileNotFoundError`` naming the directory. With ``check_config`` (``resume=``), a
        config that differs from the checkpoint's in what shapes the run raises first (see :func:`config_changes`);
        nothing is loaded then."""
        sd = ckpt.load(run_dir)
        if check_config and "config" in sd:
            changed = config_changes(sd["config"], dataclasses.asdict(self.cfg), dataclasses.asdict(type(self.cfg)()))
            if changed:
                raise ValueError(f"resume={run_dir}: the config differs from the run's checkpoint in what shapes the "
                                 f"run: {'; '.join(changed)}. Resume with the run's config (its config.json), or "
                                 f"start a new run directory")
        self.load_state_dict(sd)
        saved = sd.get("config", {})
        done, was = self.counters.iteration, saved.get("iterations")
        final = [e for e in self.parts.losses.values() if e.final_steps]  # the checkpoint's (its config is this one)
        if final and was is not None and done >= was and self.cfg.iterations > done:
            fits = ", ".join(f"{e.final_key or 'final steps'}={e.final_steps}" for e in final)
            warnings.warn(f"resume: the run finished its {was} iterations with a closing fit ({fits}); going on to "
                          f"{self.cfg.iterations} iterations keeps that fit and does another in the new last "
                          f"iteration, so it will not reproduce a run started with iterations={self.cfg.iterations}",
                          RuntimeWarning, stacklevel=2)


#: Config keys a resumed run may change: how long it runs, where and how it reports, how it is evaluated and
#: checkpointed, and how many processes collect (the latter ends exactness, not correctness: warned).
RESUME_FREE = ("iterations", "resume", "run_dir", "progress", "plots", "threads", "stop_after", "checkpoint_every",
               "checkpoint_keep", "objective", "eval.", "logger.", "collector.")
_RESUME_WARN = ("collector.kind", "collector.num_workers", "collector.ray_sync", "collector.frames_per_batch")


def config_changes(saved: dict, current: dict, defaults: dict | None = None) -> list[str]:
    """``"key: saved -> current"`` for each config value that differs between a checkpoint and a resumed run
    and is not in :data:`RESUME_FREE` (a different planner low level, say, would load one network's weights into
    another's role). Changed collector kinds or sizes are warned about: the run goes on, but no longer reproduces
    the uninterrupted one exactly. A key the saved config lacks (added to the schema after the checkpoint was
    written) counts as holding its value in ``defaults`` (the schema's defaults), so old runs stay resumable."""
    out: list[str] = []

    def walk(a, b, d, prefix=""):
        for k in sorted(set(a) | set(b)):
            key = f"{prefix}{k}"
            x, y = a.get(k, d.get(k)), b.get(k)
            if isinstance(x, dict) and isinstance(y, dict):
                walk(x, y, d.get(k) if isinstance(d.get(k), dict) else {}, key + ".")
            elif str(x) != str(y):
                if key in _RESUME_WARN:
                    warnings.warn(f"resume: {key} {x!r} -> {y!r}: the resumed run will not reproduce the "
                                  f"uninterrupted one exactly", RuntimeWarning, stacklevel=4)
                elif not any(key == f or (f.endswith(".") and key.startswith(f)) for f in RESUME_FREE):
                    out.append(f"{key}: {x!r} -> {y!r}")

    walk(saved, current, defaults or {})
    return out


def print_summary(summary: dict) -> None:
    """The final evaluation as a two-column table."""
    width = max(len(k) for k in summary)
    print("\n" + "=" * (width + 16))
    for k in sorted(summary):
        v = summary[k]
        print(f"{k:<{width}}  {v:>12.4f}" if isinstance(v, float) else f"{k:<{width}}  {v!s:>12}")
    print("=" * (width + 16))
