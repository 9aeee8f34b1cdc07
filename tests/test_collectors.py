"""Collector factory: every kind collects consistent transitions under spawn; bad config is rejected.

Spawned collectors cost several seconds each on 2 cores, so each kind is started once. Frame rates are printed
(``pytest -s``); they are informative, not asserted.
"""

import os
import time
from functools import partial

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from uvpn_rl.collectors import CollectorConfig, make_collector, shutdown
from uvpn_rl.envs.dmc import make_dmc_env


class TickEnv(EnvBase):
    """Tiny deterministic env: ``observation`` counts the episode's steps (done after ``horizon``),
    ``reward`` = action, ``pid`` = the process that stepped it."""

    def __init__(self, horizon: int = 7):
        super().__init__(batch_size=torch.Size([]))
        self.horizon = horizon
        self.observation_spec = Composite(
            observation=Unbounded(shape=(1,), dtype=torch.float32), pid=Unbounded(shape=(1,), dtype=torch.int64)
        )
        self.action_spec = Categorical(3, shape=())
        self.reward_spec = Unbounded(shape=(1,))
        self._t = 0

    def _set_seed(self, seed):
        pass

    def _out(self, done: bool) -> dict:
        flag = torch.tensor([done])
        return dict(observation=torch.tensor([float(self._t)]), pid=torch.tensor([os.getpid()]), done=flag,
                    terminated=flag.clone())

    def _reset(self, tensordict=None, **kwargs):
        self._t = 0
        return TensorDict(self._out(False), batch_size=[])

    def _step(self, tensordict):
        self._t += 1
        out = self._out(self._t >= self.horizon)
        out["reward"] = tensordict["action"].float().reshape(1)
        return TensorDict(out, batch_size=[])


class FixedAction(nn.Module):
    """Always plays ``argmax(self.pref)``: a policy with weights, to observe weight syncing."""

    def __init__(self, n: int, action: int):
        super().__init__()
        self.pref = nn.Parameter(torch.nn.functional.one_hot(torch.tensor(action), n).float())

    def forward(self, observation):
        return self.pref.argmax().expand(observation.shape[:-1]).clone()


def _drain(collector):
    """Returns the batches and the time each arrived. Always shuts the collector down (and a Ray runtime
    that make_collector started), even on failure."""
    batches, times = [], []
    try:
        for batch in collector:
            batches.append(batch.clone())
            times.append(time.perf_counter())
    finally:
        shutdown(collector)
    return batches, times


def _rate(batches, times, start=0):
    """Frames per second after batch ``start`` arrived (start-up excluded)."""
    frames = sum(b.numel() for b in batches[start + 1:])
    return frames / max(times[-1] - times[start], 1e-9) if len(batches) > start + 1 else float("nan")


def _check_tick(batch):
    obs, nxt = batch["observation"], batch["next", "observation"]
    assert torch.equal(nxt, obs + 1)
    assert torch.equal(batch["next", "reward"].squeeze(-1), batch["action"].float())
    assert torch.equal(batch["next", "done"], nxt == 7)
    # after a done, the next frame of the same worker's stream (last dim = time) starts again at 0
    T = batch.shape[-1]
    done = batch["next", "done"].reshape(-1, T)[:, :-1]
    assert done.any() and (obs.reshape(-1, T)[:, 1:][done] == 0).all()


def test_config_validation_and_mappings():
    with pytest.raises(ValueError, match="'bogus'"):
        CollectorConfig(kind="bogus")
    with pytest.raises(ValueError, match="num_workers=0"):
        CollectorConfig(num_workers=0)
    with pytest.raises(ValueError, match="frames_per_batch=101"):
        CollectorConfig(kind="multi_sync", num_workers=2, frames_per_batch=101)
    with pytest.raises(ValueError, match="exploration_type"):
        CollectorConfig(exploration_type="greedy")
    with pytest.raises(ValueError, match="main_threads=-1"):
        CollectorConfig(main_threads=-1)
    with pytest.raises(ValueError, match="'workers'"):
        make_collector({"kind": "single", "workers": 2}, TickEnv)
    with pytest.raises(ValueError, match="'threads'"):
        make_collector({"kind": "threads"}, TickEnv)
    cfg = CollectorConfig(kind="single")
    cfg.num_workers = -3  # edited after construction: still checked
    with pytest.raises(ValueError, match="num_workers=-3"):
        make_collector(cfg, TickEnv)
    with pytest.raises(TypeError, match="int"):
        make_collector(3, TickEnv)
    with pytest.raises(TypeError, match="create_env_fn"):
        make_collector(CollectorConfig(kind="single"), "point_mass")
    from omegaconf import OmegaConf

    node = OmegaConf.create({"collector": {"kind": "multi_async", "num_workers": 3, "frames_per_batch": 30}})
    cfg = CollectorConfig.from_mapping(node.collector)
    assert (cfg.kind, cfg.num_workers, cfg.frames_per_batch) == ("multi_async", 3, 30)


def test_single_collector():
    cfg = CollectorConfig(kind="single", frames_per_batch=50, total_frames=400)
    collector = make_collector(cfg, TickEnv)
    assert type(collector) is Collector
    batches, times = _drain(collector)
    rate = _rate(batches, times)
    assert sum(b.numel() for b in batches) == 400 and all(b.shape == (50,) for b in batches)
    for b in batches:
        _check_tick(b)
    assert set(torch.cat([b["action"] for b in batches]).tolist()) == {0, 1, 2}  # random policy
    print(f"\n[collector single tick] {rate:.0f} frames/s")


def test_single_collector_writes_into_replay_buffer():
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    rb = ReplayBuffer(storage=LazyTensorStorage(1000))
    collector = make_collector(CollectorConfig(kind="single", frames_per_batch=50, total_frames=200), TickEnv,
                               replay_buffer=rb)
    try:
        assert all(batch is None for batch in collector)  # the collector writes, the loop gets None
    finally:
        shutdown(collector)
    assert len(rb) == 200
    _check_tick(rb[:200])


def test_multi_async_collector_spawned():
    cfg = CollectorConfig(kind="multi_async", num_workers=2, frames_per_batch=50, total_frames=600)
    threads = torch.get_num_threads()
    collector = make_collector(cfg, TickEnv)
    assert type(collector) is MultiAsyncCollector
    assert torch.get_num_threads() == max(1, threads - 2)  # TorchRL's default: the workers collect meanwhile
    batches, times = _drain(collector)
    assert sum(b.numel() for b in batches) >= 600 and all(b.shape == (50,) for b in batches)
    first_of_second_worker = next(i for i, b in enumerate(batches) if b["pid"][0] != batches[0]["pid"][0])
    rate = _rate(batches, times, first_of_second_worker)  # both workers running
    for b in batches:
        _check_tick(b)
        assert b["pid"].unique().numel() == 1  # each async batch comes from one worker
    pids = set(torch.cat([b["pid"] for b in batches]).flatten().tolist())
    assert len(pids) == 2 and os.getpid() not in pids
    print(f"\n[collector multi_async w2 tick] {rate:.0f} frames/s")


def test_multi_sync_dmc_point_mass_with_weight_sync():
    policy = TensorDictModule(FixedAction(8, 3), in_keys=["observation"], out_keys=["action"])
    cfg = {"kind": "multi_sync", "num_workers": 2, "frames_per_batch": 200, "total_frames": 800, "seed": 0}
    threads = torch.get_num_threads()
    collector = make_collector(cfg, partial(make_dmc_env, "point_mass", max_steps=60), policy)
    assert type(collector) is MultiSyncCollector
    assert torch.get_num_threads() == threads  # the workers wait while a batch is used: the learner keeps its cores
    batches = []
    t0 = None
    try:
        for i, batch in enumerate(collector):
            batches.append(batch.clone())
            if i == 0:
                t0 = time.perf_counter()
                with torch.no_grad():  # an "optimizer step", not pushed yet
                    policy.module.pref.copy_(torch.nn.functional.one_hot(torch.tensor(5), 8).float())
            if i == 1:
                collector.update_policy_weights_()
        rate = sum(b.numel() for b in batches[1:]) / (time.perf_counter() - t0)
    finally:
        shutdown(collector)
    assert [b.shape for b in batches] == [torch.Size([200])] * 4
    acts = [b["action"].unique().tolist() for b in batches]
    assert acts[0] == [3] and acts[1] == [3], acts  # atomic sync: workers keep the old weights ...
    assert acts[-1] == [5], acts  # ... until update_policy_weights_()
    for b in batches:
        traj = b["collector", "traj_ids"]
        same = (traj[1:] == traj[:-1]) & ~b["next", "done"][:-1].squeeze(-1)
        # consecutive frames of one trajectory chain up: next state of t == state of t+1
        assert torch.equal(b["next", "position"][:-1][same], b["position"][1:][same])
        assert torch.equal(b["goal"][1:][same], b["goal"][:-1][same])
        assert b["next", "truncated"].any()  # episodes of 60 steps end inside a batch
    halves = batches[0]["goal_position"].reshape(2, 100, 2)
    assert not torch.equal(halves[0, 0], halves[1, 0])  # the two seeded workers draw different goals
    print(f"\n[collector multi_sync w2 dmc point_mass state] {rate:.0f} frames/s")


@pytest.mark.ray
@pytest.mark.slow
def test_ray_collector_two_local_workers():
    ray = pytest.importorskip("ray", reason="ray is not installed (optional extra uvpn_rl[distributed])")
    if ray.is_initialized():
        pytest.skip("a Ray runtime is already running in this process")
    cfg = CollectorConfig(kind="ray", num_workers=2, frames_per_batch=200, total_frames=2000)
    t_start = time.perf_counter()
    collector = make_collector(cfg, TickEnv)
    try:
        assert ray.is_initialized()
        assert ray.cluster_resources().get("CPU") == 2.0  # a local instance sized to num_workers
    except BaseException:
        shutdown(collector)
        raise
    batches, times = _drain(collector)  # shuts down
    rate = _rate(batches, times)
    total_s = time.perf_counter() - t_start
    assert not ray.is_initialized()  # make_collector started it, so shutdown() stopped it
    assert sum(b.numel() for b in batches) == 2000
    assert all(b.shape == (2, 100) for b in batches)  # synchronous: one row per Ray worker
    for b in batches:
        _check_tick(b)
        row_pids = b["pid"][:, :, 0]
        assert (row_pids == row_pids[:, :1]).all()
    pids = set(torch.cat([b["pid"] for b in batches]).flatten().tolist())
    assert len(pids) == 2 and os.getpid() not in pids
    print(f"\n[collector ray w2 tick] {rate:.0f} frames/s after the first batch; 2000 frames in {total_s:.1f} s "
          "including Ray start-up")


def test_a_worker_process_closed_by_torchrl_is_still_named():
    """torchrl's watchdog may see a killed worker first, raise "At least one process failed: worker 1 (exit code -9)"
    and close the process objects, whose pid and exit code then raise: the error still names the worker and why."""
    from uvpn_rl.collectors import CollectorWorkerError, check_workers

    class Closed:
        def is_alive(self):
            raise ValueError("process object is closed")

        @property
        def pid(self):
            raise ValueError("process object is closed")

    class Fake:
        procs = [Closed(), Closed()]

    cause = RuntimeError("At least one process failed: worker 1 (exit code -9). Check for more infos in the log.")
    with pytest.raises(CollectorWorkerError, match=r"worker 1 \(exit code -9\).*; worker 1: killed by signal 9 "
                                                   r"\(SIGKILL\)\. The batch in progress is lost") as e:
        check_workers(Fake(), cause=cause)
    assert "stopped" not in str(e.value) and e.value.__cause__ is cause


def test_joining_a_ray_cluster_warns_once_that_it_is_unauthenticated():
    from uvpn_rl import collectors

    collectors._WARNED_RAY.discard("ray://head:10001")
    with pytest.warns(UserWarning, match=r"ray://head:10001.*no authentication by default.*private network"):
        collectors.warn_ray_exposure("ray://head:10001")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        collectors.warn_ray_exposure("ray://head:10001")  # once per address
