"""``GraphPlanner`` inside a ``TensorDictSequential`` policy, driving a gymnasium env through a stock TorchRL
transform stack.

    python examples/planner_policy.py [--quick]

1. A graph of the C-maze from random exploration (``MazeEnv``, batched), with a hand-made local metric: the
   embedding of a vertex is its position, vertices are at least half a move apart and edges join vertices less
   than 1.2 moves apart (so never through a wall, which is one move thick).
2. The policy: ``TensorDictSequential(GraphPlanner, TowardWaypoint)``. The planner localises the observation and
   the goal on the graph and writes the next vertex of an A* plan as ``"waypoint"``; a small
   ``TensorDictModule`` picks the compass move that points at it.
3. The env: the gymnasium adapter ``uvpn_rl/PointMaze-v0`` through ``GymEnv``, inside
   ``TransformedEnv(..., Compose(StepCounter(max_steps), RewardSum()))``, rolled out by ``env.rollout``.

The greedy move toward the waypoint gets stuck on about a third of the episodes (the straight move into a wall
corner is blocked, and nothing here notices): :class:`~uvpn_rl.planners.PlanFollowingPolicy` is the library's
answer (it prunes an edge it fails to traverse and re-plans), with a learned inverse model as the low level.
"""

from __future__ import annotations

import argparse

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv

from uvpn_rl.envs import MazeEnv
from uvpn_rl.graph import EpisodicMemoryGraph, NoveltyWriter
from uvpn_rl.planners import GraphPlanner


def explore(capacity: int, steps: int) -> EpisodicMemoryGraph:
    """A graph of random-walk states: 64 envs x ``steps`` steps, episodes of 25 steps from uniform starts."""
    env = MazeEnv("c_maze", batch_size=[64], max_steps=25, seed=0)
    obs = env.rollout(steps, break_when_any_done=False)["next", "observation"].reshape(-1, 2)
    graph = EpisodicMemoryGraph(capacity, max_degree=12, r_max=0.12, trajectory_edges=False)
    # vertices at least half a move apart (so a waypoint is not a fraction of a move away); when full, the
    # densest is evicted
    rb = TensorDictReplayBuffer(storage=graph, writer=NoveltyWriter(r_min=0.05))
    rb.extend(TensorDict({"observation": obs, "embedding": obs.clone()}, batch_size=obs.shape[:1]))
    return graph


class TowardWaypoint(torch.nn.Module):
    """The compass move (of ``directions``) best aligned with ``waypoint - observation``."""

    def __init__(self, directions: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("directions", directions)

    def forward(self, observation: torch.Tensor, waypoint: torch.Tensor) -> torch.Tensor:
        return ((waypoint - observation) @ self.directions.T).argmax(-1)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a few seconds: a smaller graph, fewer episodes")
    args = ap.parse_args(argv)
    capacity, explore_steps, episodes = (600, 100, 4) if args.quick else (2000, 300, 20)
    torch.manual_seed(0)  # the random actions
    torch.set_num_threads(1)  # small batches: one thread is as fast, and fair to other jobs
    graph = explore(capacity, explore_steps)
    print(f"graph: {graph.num_vertices} vertices, {graph.num_edges()} edges")

    planner = GraphPlanner(graph, lambda obs: obs.float(), priority="astar")  # embedding = position
    directions = MazeEnv("c_maze").directions  # the 8 compass moves of the discrete action set
    policy = TensorDictSequential(
        planner,  # in: observation, goal -> out: waypoint (+ plan_hops, nodes_expanded, ...)
        TensorDictModule(TowardWaypoint(directions), in_keys=["observation", "waypoint"], out_keys=["action"]))

    env = TransformedEnv(GymEnv("uvpn_rl.envs:uvpn_rl/PointMaze-v0", categorical_action_encoding=True),
                         Compose(StepCounter(max_steps=100), RewardSum()))
    env.set_seed(0)
    successes, expanded = [], []
    for episode in range(episodes):
        traj = env.rollout(100, policy)  # stops at the first done: the goal reached or 100 steps
        reached = bool(traj["next", "terminated"].any())
        successes.append(reached)
        expanded.append(float(traj["nodes_expanded"].float().mean()))
        print(f"episode {episode}: {'reached' if reached else 'missed '} the goal in {traj.numel():3d} steps, "
              f"{expanded[-1]:.1f} vertices expanded per step, return {float(traj['next', 'episode_reward'][-1]):.0f}")
    success = sum(successes) / episodes
    print(f"success {success:.2f} over {episodes} episodes")
    return {"success": success, "expanded_per_step": sum(expanded) / episodes, "vertices": graph.num_vertices}


if __name__ == "__main__":
    main()
