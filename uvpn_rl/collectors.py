"""A collector factory: one config slice -> a TorchRL collector (single, multi-process or Ray).

Example (plain Python; a Hydra/OmegaConf ``collector`` node works the same way)::

    from functools import partial
    from uvpn_rl.collectors import CollectorConfig, make_collector, shutdown
    from uvpn_rl.envs.dmc import make_dmc_env

    if __name__ == "__main__":  # torchrl uses the spawn start method
        cfg = CollectorConfig(kind="multi_sync", num_workers=2, frames_per_batch=200, total_frames=2000)
        collector = make_collector(cfg, partial(make_dmc_env, "point_mass", seed=0))
        for batch in collector:  # [num_workers, frames_per_batch // num_workers] with kind="multi_sync"
            ...
        shutdown(collector)

``create_env_fn`` is shipped to the workers of the multi-process and Ray kinds with cloudpickle (torchrl wraps
it): a module-level callable, a :class:`functools.partial` of one, an :class:`~torchrl.envs.EnvCreator`, or a
lambda. Names defined in importable modules are pickled by reference, so the workers must be able to import them
(local Ray workers get the driver's ``sys.path``; cluster workers need the package installed).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import sys
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import torch
from torchrl.collectors import BaseCollector, Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.envs.utils import ExplorationType

from ._config import Choice, as_config, check

__all__ = ["CollectorConfig", "CollectorKind", "Exploration", "KINDS", "make_collector", "reseed", "shutdown",
           "CollectorWorkerError", "DETERMINISTIC_KINDS", "check_workers", "dead_workers"]


class CollectorKind(Choice):
    """The collectors :func:`make_collector` builds (``collector.kind``)."""

    single = "single"  # torchrl Collector, in-process
    multi_sync = "multi_sync"  # MultiSyncCollector: one batch gathers all workers
    multi_async = "multi_async"  # MultiAsyncCollector: each batch from one worker, first ready first served
    ray = "ray"  # torchrl.collectors.distributed.RayCollector: one remote Collector per worker


class Exploration(Choice):
    """TorchRL exploration types (``collector.exploration_type``)."""

    random = "random"
    deterministic = "deterministic"
    mode = "mode"
    mean = "mean"

    @property
    def torchrl(self) -> ExplorationType:
        return ExplorationType[self.value.upper()]


#: Accepted values of :attr:`CollectorConfig.kind`.
KINDS = CollectorKind.names()

# attribute set on collectors whose Ray runtime make_collector started (shutdown() stops it)
_OWNS_RAY = "_uvpn_owns_ray"


@dataclasses.dataclass
class CollectorConfig:
    """The ``collector`` config slice. Every field has a plain-Python default; a mapping with the same keys
    (e.g. an OmegaConf ``DictConfig`` node) is accepted by :func:`make_collector` too."""

    # which collector (:class:`CollectorKind`): single | multi_sync | multi_async | ray
    kind: CollectorKind = CollectorKind.multi_sync
    # number of env workers (processes or Ray actors); ignored (but must be >= 1) for kind="single".
    num_workers: int = 2
    # frames per yielded batch, summed over workers for "multi_sync" and synchronous "ray"; must then be
    # divisible by num_workers. For "multi_async" and asynchronous "ray" it is the size of one worker's batch.
    frames_per_batch: int = 1600
    # stop after at least this many frames; -1 or None: run until shut down. The trainer requires None here:
    # it collects exactly `iterations` batches (iterations x frames_per_batch frames) and says so at start.
    total_frames: int | None = None
    # reset an env after this many steps (None/-1: only the env's own done/truncated resets it).
    max_frames_per_traj: int | None = None
    # frames collected with a random policy before the given policy is used (None: none).
    init_random_frames: int | None = None
    # reset every env at the start of each batch.
    reset_at_each_iter: bool = False
    # split each batch into padded trajectories (torchrl.collectors.utils.split_trajectories).
    split_trajs: bool = False
    # exploration type used while collecting: "random", "deterministic", "mode" or "mean".
    exploration_type: Exploration = Exploration.random
    # device of the policy and env in every worker (None: their own devices) ...
    device: str | None = None
    # ... and of the stored batches (None: same as device).
    storing_device: str | None = None
    # seed for the workers' envs (collector.set_seed; each worker gets a distinct derived seed). None: unseeded
    # (the trainer: its run seed plus 1000 x the iteration, reseeded at the start of every iteration).
    seed: int | None = None
    # multi-process kinds: push weights to the workers at every batch (else call update_policy_weights_()).
    update_at_each_batch: bool = False
    # multi-process kinds: torch threads of the process that drives the collector (the learner). None: multi_sync
    # keeps the process's own (torch's default, or the trainer's `threads`), since its workers wait while a batch is
    # used; multi_async takes TorchRL's default, the cores minus the workers, since its workers collect meanwhile.
    # 0: the process's own; n: n. (TorchRL's default left the learner 1 of 2 cores; README, learner threads.)
    main_threads: int | None = None
    # Ray: None starts a local Ray instance with num_workers * ray_num_cpus CPUs (shutdown() stops it);
    # "auto" or "host:port" / "ray://host:port" connects to an existing cluster (shutdown() disconnects, the
    # cluster keeps running). If Ray is already initialised in this process, that runtime is used and left alone.
    ray_address: str | None = None
    # Ray: CPUs reserved per worker actor.
    ray_num_cpus: float = 1.0
    # Ray: GPUs reserved per worker actor (0: none).
    ray_num_gpus: float = 0.0
    # Ray: memory (bytes) reserved per worker actor (None: no reservation).
    ray_memory: int | None = None
    # Ray: object store size (bytes) of a local instance started here (None: Ray's default, ~30% of RAM).
    ray_object_store_memory: int | None = 256 * 1024**2
    # Ray: True gathers one batch from every worker per iteration (like multi_sync), False yields batches
    # from one worker at a time (like multi_async).
    ray_sync: bool = True

    def __post_init__(self) -> None:
        self.kind = CollectorKind.parse(self.kind, "collector.kind")
        self.exploration_type = Exploration.parse(self.exploration_type, "collector.exploration_type")
        check(self.num_workers >= 1, f"collector.num_workers={self.num_workers!r} must be an int >= 1.")
        check(self.frames_per_batch >= 1, f"collector.frames_per_batch={self.frames_per_batch!r} must be an int >= 1.")
        check(self.total_frames is None or self.total_frames >= 1 or self.total_frames == -1,
              f"collector.total_frames={self.total_frames!r} must be an int >= 1, or -1 / None (no limit).")
        check(not (self.splits_batches and self.frames_per_batch % self.num_workers),
              f"collector.frames_per_batch={self.frames_per_batch} is not divisible by num_workers={self.num_workers}"
              f" (kind={self.kind!r} splits each batch evenly across workers).")
        check(self.ray_num_cpus > 0, f"collector.ray_num_cpus={self.ray_num_cpus!r} must be > 0.")
        check(self.main_threads is None or self.main_threads >= 0,
              f"collector.main_threads={self.main_threads!r} must be an int >= 0 (0: this process's own), or None.")

    @property
    def splits_batches(self) -> bool:
        """Whether one batch gathers every worker (``multi_sync``, synchronous ``ray``): each collects
        ``frames_per_batch // num_workers`` of it."""
        return self.kind == "multi_sync" or (self.kind == "ray" and self.ray_sync)

    @property
    def frames_per_worker_batch(self) -> int:
        """Frames one worker collects per batch."""
        return self.frames_per_batch // self.num_workers if self.splits_batches else self.frames_per_batch

    @classmethod
    def from_mapping(cls, cfg: Mapping[str, Any]) -> "CollectorConfig":
        """Builds a config from a mapping (dict, OmegaConf DictConfig); unknown keys raise ValueError and
        wrong types TypeError, both naming the key (:func:`uvpn_rl._config.as_config`)."""
        return as_config(cfg, cls)


def _as_config(cfg: CollectorConfig | Mapping[str, Any]) -> CollectorConfig:
    if isinstance(cfg, CollectorConfig):
        cfg.__post_init__()  # fields may have been edited after construction
        return cfg
    if isinstance(cfg, Mapping) or hasattr(cfg, "keys"):
        return CollectorConfig.from_mapping(cfg)
    raise TypeError(f"cfg must be a CollectorConfig or a mapping, got {type(cfg).__name__}.")


_WARNED_RAY: set[str] = set()

#: What joining a Ray cluster means for its security (printed once per address by :func:`warn_ray_exposure`).
RAY_EXPOSURE = ("a Ray cluster runs whatever code reaches its ports and has no authentication by default: keep its "
                "head and workers on a private network (a firewall or VPN around them, `ray start --head "
                "--node-ip-address=<private address>`, never a public interface), and join only clusters you control")


def warn_ray_exposure(address: str) -> None:
    """Warn once per ``address`` (``collector.ray_address``) that a Ray cluster is unauthenticated by default."""
    if address in _WARNED_RAY:
        return
    _WARNED_RAY.add(address)
    warnings.warn(f"collector.ray_address={address!r}: {RAY_EXPOSURE}", UserWarning, stacklevel=3)


def _start_local_ray(cfg: CollectorConfig) -> bool:
    """Initialises Ray in this process if needed (starting a local instance, or connecting to
    ``cfg.ray_address``); returns True when it did, so that shutdown() undoes it."""
    import ray

    if ray.is_initialized():
        return False
    if cfg.ray_address is not None:
        warn_ray_exposure(cfg.ray_address)
        ray.init(address=cfg.ray_address, log_to_driver=False)
        return True  # shutdown() disconnects; the cluster keeps running
    # Local workers must import the same code as the driver (the project may be run from a checkout
    # without being installed): hand them the driver's import path.
    path = [p for p in sys.path if p and os.path.isdir(p)]
    env_vars = {"PYTHONPATH": os.pathsep.join(dict.fromkeys(path))}
    for var in ("MUJOCO_GL", "PYOPENGL_PLATFORM"):
        if var in os.environ:
            env_vars[var] = os.environ[var]
    ray.init(
        # "local" always starts a fresh instance: without it Ray would join a cluster that `ray start` left
        # on this machine (or RAY_ADDRESS), and then reject num_cpus.
        address="local",
        num_cpus=max(1, math.ceil(cfg.num_workers * cfg.ray_num_cpus)),
        num_gpus=math.ceil(cfg.num_workers * cfg.ray_num_gpus),
        object_store_memory=cfg.ray_object_store_memory,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": env_vars},
    )
    return True


def make_collector(
    cfg: CollectorConfig | Mapping[str, Any],
    create_env_fn: Callable[[], Any],
    policy: Callable | None = None,
    *,
    replay_buffer: Any = None,
) -> BaseCollector:
    """Builds the TorchRL collector described by ``cfg``.

    Args:
        cfg: a :class:`CollectorConfig` or a mapping with its field names.
        create_env_fn: a zero-argument env constructor (cloudpickle-able for the multi-process/Ray kinds).
        policy: a TensorDict policy (e.g. a ``TensorDictModule``); ``None`` -> a random policy drawn from
            the env's action spec (torchrl's ``RandomPolicy``, built inside each worker).
        replay_buffer: optional; the collector then writes into it and yields ``None``. For ``kind="ray"``
            it must be a Ray-served buffer (``ReplayBuffer(..., service_backend="ray")``).

    Returns:
        ``Collector`` (single), ``MultiSyncCollector`` with ``cat_results=0`` (multi_sync: the workers'
        batches concatenated along dim 0, i.e. ``[num_workers * B, T]`` for envs of batch size ``[B]`` and
        ``[frames_per_batch]`` for unbatched envs; ``("collector", "traj_ids")`` tells trajectories apart),
        ``MultiAsyncCollector`` (multi_async: one worker's ``[B, T]`` or ``[T]`` batch at a time) or
        ``RayCollector`` (ray; with ``ray_sync`` the workers' batches are stacked: ``[num_workers, ...]``).
        Multi-process kinds sync weights through
        ``SharedMemWeightSyncScheme(atomic=True)``: workers see new weights only after
        ``collector.update_policy_weights_()``. Release it with :func:`shutdown`.

    Raises:
        ValueError: unknown kind, num_workers < 1, inconsistent sizes, unknown mapping keys.
        TypeError: ``create_env_fn`` not callable, ``cfg`` of the wrong type.
        ImportError: ``kind="ray"`` without ray installed (``pip install uvpn_rl[distributed]``).
    """
    cfg = _as_config(cfg)
    if not callable(create_env_fn):
        raise TypeError(f"create_env_fn must be callable, got {type(create_env_fn).__name__}.")
    common: dict[str, Any] = dict(
        frames_per_batch=cfg.frames_per_batch,
        total_frames=-1 if cfg.total_frames is None else cfg.total_frames,
        max_frames_per_traj=cfg.max_frames_per_traj if cfg.max_frames_per_traj is not None else -1,
        init_random_frames=cfg.init_random_frames if cfg.init_random_frames is not None else -1,
        reset_at_each_iter=cfg.reset_at_each_iter,
        split_trajs=cfg.split_trajs,
        exploration_type=cfg.exploration_type.torchrl,
        device=cfg.device,
        storing_device=cfg.storing_device,
    )
    if cfg.kind == "ray":
        collector = _make_ray(cfg, create_env_fn, policy, replay_buffer, common)
    else:
        common.update(replay_buffer=replay_buffer, auto_register_policy_transforms=False)  # P7
        if cfg.kind == "single":
            collector = Collector(create_env_fn, policy, **common)
        else:
            from torchrl.weight_update import SharedMemWeightSyncScheme

            common.update(update_at_each_batch=cfg.update_at_each_batch)
            if cfg.main_threads is not None or cfg.kind == "multi_sync":  # else TorchRL: cores - workers
                common["num_threads"] = cfg.main_threads or torch.get_num_threads()
            if isinstance(policy, torch.nn.Module):  # P6: workers read weights only at update_policy_weights_()
                common["weight_sync_schemes"] = {"policy": SharedMemWeightSyncScheme(atomic=True)}
            envs = [create_env_fn] * cfg.num_workers
            if cfg.kind == "multi_sync":
                collector = MultiSyncCollector(envs, policy, cat_results=0, **common)
            else:
                collector = MultiAsyncCollector(envs, policy, **common)
    if cfg.seed is not None:
        collector.set_seed(cfg.seed)
    return collector


def _make_ray(cfg, create_env_fn, policy, replay_buffer, common) -> BaseCollector:
    try:
        import ray  # noqa: F401
        from torchrl.collectors.distributed import RayCollector
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError(
            "kind='ray' needs ray: install the optional extra `pip install uvpn_rl[distributed]`."
        ) from err
    owns_ray = _start_local_ray(cfg)
    try:
        remote = {"num_cpus": cfg.ray_num_cpus}
        if cfg.ray_num_gpus:
            remote["num_gpus"] = cfg.ray_num_gpus
        if cfg.ray_memory is not None:
            remote["memory"] = cfg.ray_memory
        kwargs: dict[str, Any] = dict(
            collector_class=Collector,
            collector_kwargs={"auto_register_policy_transforms": False},
            num_collectors=cfg.num_workers,
            sync=cfg.ray_sync,
            remote_configs=remote,
            replay_buffer=replay_buffer,
            **common,
        )
        envs = [create_env_fn] * cfg.num_workers
        if policy is None:
            # random policies built inside the workers: there are no weights to sync
            kwargs["weight_sync_schemes"] = {}
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="The policy is not an nn.Module")
                collector = RayCollector(envs, None, **kwargs)
            # nothing to send: mark the (empty) weight sync as set up, so iterating does not warn about it
            init = getattr(collector, "_lazy_initialize_weight_sync", None)
            if callable(init):
                init()
        else:
            collector = RayCollector(envs, policy, **kwargs)
            if isinstance(policy, torch.nn.Module):
                collector.update_policy_weights_(policy)  # initial push: workers start from these weights
    except BaseException:
        if owns_ray:
            import ray

            ray.shutdown()
        raise
    setattr(collector, _OWNS_RAY, owns_ray)
    return collector


#: Kinds whose batches are a function of the seeds and the policy weights alone: :func:`reseed` makes them start
#: over exactly. ``multi_async`` hands out whichever worker's batch is ready first, so its order (and with it what
#: the learner sees) depends on timing even in an uninterrupted run; so does asynchronous Ray.
DETERMINISTIC_KINDS = ("single", "multi_sync", "ray (ray_sync=true)")


def _seed_process(seed: int) -> None:
    """Seed torch, numpy and python RNGs of the calling process (run inside Ray worker actors)."""
    import random

    import numpy as np

    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def reseed(collector: BaseCollector, seed: int) -> None:
    """Start ``collector`` over from ``seed``: every env reseeded (worker ``i`` from a seed derived from ``seed``
    and ``i``), the torch / numpy RNGs of the worker processes and Ray actors seeded the same way, and every env
    reset. Call it between batches.

    What a deterministic collector (:data:`DETERMINISTIC_KINDS`) yields after ``reseed(c, s)`` then depends only
    on ``s`` and the policy's weights, not on what it collected before; the trainer calls it at the start of each
    iteration (a documented reset point), which is how a resumed run continues exactly. With ``kind="single"`` the
    policy runs in this process on its torch RNG, which is the caller's to restore.
    """
    remote = getattr(collector, "remote_collectors", None)
    if remote is not None:  # RayCollector: one Collector per actor
        import ray

        refs, s = [], int(seed)
        for i, actor in enumerate(remote):
            s = ray.get(actor.set_seed.remote(s))  # envs (Collector.set_seed returns the next free seed)
            refs.append(actor.__ray_call__.remote(lambda self, v: _seed_process(v), int(seed) + 7919 * (i + 1)))
        ray.get(refs)
        ray.get([actor.reset.remote() for actor in remote])
        return
    collector.set_seed(int(seed))  # multi-process kinds: envs and the workers' torch/numpy RNGs, then a reset
    if isinstance(collector, Collector):
        collector.reset()


class CollectorWorkerError(RuntimeError):
    """A collector worker (process or Ray actor) died or stopped answering; the message names it."""


_TORCHRL_FAILED = re.compile(r"worker (\d+) \(exit code (-?\d+)\)")  # torchrl's "At least one process failed: ..."


def _exit_reason(code: int | None) -> str:
    if code is None:
        return "no exit code"
    if code < 0:
        import signal as _signal

        try:
            return f"killed by signal {-code} ({_signal.Signals(-code).name})"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def dead_workers(collector: BaseCollector, timeout: float = 30.0) -> list[str]:
    """Descriptions of the collector's workers that are dead (``"worker 1 (pid 123): killed by signal 9
    (SIGKILL)"``); empty when all are alive or the collector has none. Ray actors are pinged (``timeout`` s)."""
    procs = getattr(collector, "procs", None)
    if procs:  # multi-process kinds
        out = []
        for i, p in enumerate(procs):
            try:
                if not p.is_alive():
                    out.append(f"worker {i} (pid {p.pid}): {_exit_reason(p.exitcode)}")
            except ValueError:  # closed by the collector's own shutdown after it saw a failure: a closed process
                #                 object has no pid or exit code left to read (both raise)
                out.append(f"worker {i}: stopped (the collector shut its workers down)")
        return out
    remote = getattr(collector, "remote_collectors", None)
    if remote:
        import ray

        out = []
        pings = [actor.__ray_call__.remote(lambda self: os.getpid()) for actor in remote]
        for i, ref in enumerate(pings):
            try:
                ray.get(ref, timeout=timeout)
            except ray.exceptions.GetTimeoutError:
                out.append(f"Ray worker {i}: no answer within {timeout:.0f} s")
            except Exception as e:  # noqa: BLE001 - RayActorError and friends: the actor is gone
                out.append(f"Ray worker {i}: {type(e).__name__}: {str(e).splitlines()[0][:200].rstrip('.')}")
        return out
    return []


def check_workers(collector: BaseCollector, cause: BaseException | None = None, timeout: float = 30.0) -> None:
    """Raise :class:`CollectorWorkerError` naming every dead worker of ``collector`` (chained to ``cause``, the
    error that made the caller look); return if all are alive."""
    dead = dead_workers(collector, timeout)
    if cause is not None and (isinstance(cause, (EOFError, BrokenPipeError, ConnectionResetError))
                              or "process failed" in str(cause)):
        dead = dead or [f"workers lost ({type(cause).__name__}: {cause})"]
        if "process failed" in str(cause):  # torchrl names the worker and its exit code: keep that first, and say
            #                                 what the code means when torchrl already closed that worker's process
            first = str(cause).splitlines()[0]
            described = {d.split()[1].rstrip(":") for d in dead if "stopped" not in d}
            named = [f"worker {i}: {_exit_reason(int(code))}" for i, code in _TORCHRL_FAILED.findall(first)
                     if i not in described]
            dead = [first] + named + [d for d in dead if "stopped" not in d]
    if dead:
        raise CollectorWorkerError(f"{type(collector).__name__}: collector {'; '.join(dead)}. The batch in progress "
                                   f"is lost; resume the run from its last checkpoint") from cause


def shutdown(collector: BaseCollector) -> None:
    """Shuts the collector down; for kind="ray" also stops the local Ray instance that :func:`make_collector`
    started (or disconnects from the cluster it connected to). A Ray runtime initialised by the caller is left
    running."""
    try:
        collector.shutdown()
    finally:
        if getattr(collector, _OWNS_RAY, False):
            import ray

            if ray.is_initialized():
                ray.shutdown()
            setattr(collector, _OWNS_RAY, False)
