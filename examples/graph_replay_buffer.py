"""The episodic memory graph as the storage of a stock TorchRL replay buffer, fed by a stock TorchRL collector.

    python examples/graph_replay_buffer.py [--quick]

A ``Collector`` runs a random policy in the batched point maze; each batch is flattened and extended into a
``TensorDictReplayBuffer`` whose storage is an :class:`~uvpn_rl.graph.EpisodicMemoryGraph` (constant size:
:class:`~uvpn_rl.graph.DensityEvictionWriter` evicts the densest vertex when full) and whose sampler,
:class:`~uvpn_rl.graph.GoalPairSampler`, draws (start, goal) pairs with their shortest-path length on the graph,
the value-distillation targets of the paper's Eq. 1. The local metric here is hand-made: the embedding of a vertex
is its (x, y) position, so edges join states less than ``r_max`` apart. Swap in a learned
:class:`~uvpn_rl.modules.LocalMetric`'s ``embed`` to get the paper's graph.
"""

from __future__ import annotations

import argparse
from functools import partial

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer

from uvpn_rl.envs import MazeEnv
from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler


# 8 envs in one batched env; its "step_count" and the collector's trajectory ids give the trajectory edges
make_env = partial(MazeEnv, "c_maze", batch_size=[8], max_steps=100, seed=0)


def vertices(batch) -> TensorDict:
    """Collected transitions -> graph vertices: observation, embedding, action, episode and step."""
    flat = batch.reshape(-1)
    return TensorDict({"observation": flat["observation"],
                       "embedding": flat["observation"].float(),  # the hand-made metric: positions
                       "action": flat["action"],
                       "episode": flat["collector", "traj_ids"].long(),
                       "step": flat["step_count"].reshape(-1).long()}, batch_size=flat.batch_size)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a few seconds: fewer frames, a smaller graph")
    args = ap.parse_args(argv)
    capacity, frames = (300, 1600) if args.quick else (1500, 16_000)
    torch.manual_seed(0)  # the random actions
    torch.set_num_threads(1)  # small batches: one thread is as fast, and fair to other jobs

    graph = EpisodicMemoryGraph(capacity, max_degree=12, r_max=0.15)  # edges between states < 1.5 moves apart
    rb = TensorDictReplayBuffer(storage=graph, writer=DensityEvictionWriter(p=2.0), sampler=GoalPairSampler(),
                                batch_size=256)
    # a stock collector: random policy (policy=None), batches of 800 frames = 8 envs x 100 steps
    collector = Collector(make_env, None, frames_per_batch=800, total_frames=frames,
                          auto_register_policy_transforms=False)
    for i, batch in enumerate(collector):
        rb.extend(vertices(batch))
        print(f"batch {i}: {graph.num_vertices} vertices, {graph.num_edges()} edges (capacity {capacity})")
    collector.shutdown()

    sample = rb.sample()  # start vertices + "goal_index", "target_length", "target_hops"
    start, goal = sample["index"][:4], sample["goal_index"][:4]
    plan = graph.plan(start, goal, priority="dijkstra")
    print("graph shortest paths (start, goal, length, hops):")
    for s, g, length, hops in zip(start.tolist(), goal.tolist(), plan["path_length"].tolist(),
                                  plan["path_hops"].tolist()):
        print(f"  {s:4d} -> {g:4d}  length {length:6.3f}  hops {hops}")
    assert torch.allclose(plan["path_length"].float(), sample["target_length"][:4].float())
    return {"vertices": graph.num_vertices, "edges": graph.num_edges(),
            "mean_target_length": float(sample["target_length"].mean())}


if __name__ == "__main__":
    main()
