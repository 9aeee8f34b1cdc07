"""The UVPN losses trained with a plain optimiser loop: no trainer, no config, no collector.

    python examples/train_losses.py [--quick]

1. Random-walk transitions of the C-maze (``MazeEnv.rollout``) in a stock ``TensorDictReplayBuffer``.
2. ``LocalMetricLoss``: the local metric ``d(o, o')`` learns that one move is one unit.
3. The episodic memory graph, embedded by that metric, gives value targets: ``GoalPairSampler`` draws
   (start, goal) vertex pairs with their shortest-path length; ``ValueDistillationLoss`` (Eq. 1) regresses
   ``V(o, g) = ||phi(o) - phi(g)||`` onto them.
4. ``UVPNLoss`` (Eq. 3-4, goals relabelled inside the loss) trains the advantage head against that value, and
   ``InverseModelLoss`` the inverse model.

Each step is the usual ``zero_grad``, sum of the ``loss_*`` entries, ``backward``, ``step``. At the end the value is
scored against the exact geodesic distance of the maze (``MazeEnv.geodesic_oracle()``): about 0.78 here, because
a metric trained on random walks alone links states on both sides of the thin wall, and the graph's shortest
paths cut through it. Acting on the graph and pruning the edges that fail is what fixes that: the trainer's
think-act-learn loop reaches 0.99 (``make run``).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from uvpn_rl.envs import MazeEnv
from uvpn_rl.graph import DensityEvictionWriter, EpisodicMemoryGraph, GoalPairSampler
from uvpn_rl.modules import AdvantageHead, DistanceValue, InverseModel, LocalMetric, MLPEncoder
from uvpn_rl.objectives import InverseModelLoss, LocalMetricLoss, UVPNLoss, ValueDistillationLoss


def fit(loss, batches, steps: int, lr: float = 1e-3) -> list[dict]:
    """``steps`` Adam steps of ``loss`` on ``batches()``; returns the scalar outputs of the first and last step."""
    optim = torch.optim.Adam([p for p in loss.parameters() if p.requires_grad], lr=lr)
    logs = []
    for step in range(steps):
        out = loss(batches())
        optim.zero_grad()
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        optim.step()
        if step in (0, steps - 1):
            logs.append({k: float(v.detach()) for k, v in out.items() if v.numel() == 1})
    return logs


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a few seconds: fewer transitions and steps")
    args = ap.parse_args(argv)
    n_steps, metric_steps, value_steps, policy_steps = (50, 100, 150, 40) if args.quick else (200, 1000, 2000, 500)
    torch.manual_seed(0)
    torch.set_num_threads(1)  # small networks: one thread is as fast, and fair to other jobs

    # 1. transitions: 64 envs, random actions, episodes of 25 steps from uniform starts
    env = MazeEnv("c_maze", batch_size=[64], max_steps=25, seed=0)
    data = env.rollout(n_steps, break_when_any_done=False).reshape(-1)
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(data.numel()), batch_size=256)
    replay.extend(data.select("observation", "action", ("next", "observation")))

    # 2. the local metric
    metric = LocalMetric(MLPEncoder(2, 32, (128, 128)))
    logs = fit(LocalMetricLoss(metric), replay.sample, metric_steps)
    print(f"local metric: loss_local {logs[0]['loss_local']:.3f} -> {logs[-1]['loss_local']:.3f}, "
          f"d(o, o') of one move {logs[-1]['distance_pos']:.2f} (target 1)")

    # 3. a graph embedded by the metric; value distillation on its shortest paths
    graph = EpisodicMemoryGraph(600, max_degree=16, r_max=1.5, trajectory_edges=False)
    graph_rb = TensorDictReplayBuffer(storage=graph, writer=DensityEvictionWriter(p=2.0), sampler=GoalPairSampler(),
                                      batch_size=256)
    obs = data["observation"]
    with torch.no_grad():
        graph_rb.extend(TensorDict({"observation": obs, "embedding": metric.embed(obs)}, batch_size=obs.shape[:1]))

    def value_batch() -> TensorDict:
        pairs = graph_rb.sample()  # start vertices + "goal_index", "target_length"
        return TensorDict({"observation": pairs["observation"], "target_length": pairs["target_length"].float(),
                           "goal": graph.vertex_data("observation", pairs["goal_index"])}, batch_size=pairs.shape)

    value = DistanceValue(MLPEncoder(2, 3, (128, 128)))
    logs = fit(ValueDistillationLoss(value), value_batch, value_steps)
    print(f"value: loss_value {logs[0]['loss_value']:.3f} -> {logs[-1]['loss_value']:.3f}, "
          f"pearson r against the graph {logs[-1]['pearson_r']:.3f}")

    # 4. the advantage head (relabelled goals) and the inverse model on the transitions
    advantage = AdvantageHead(MLPEncoder(2, 64, (128,)), env.num_directions, hidden=(128,))
    uvpn = fit(UVPNLoss(advantage, value, relabel_goals=True, min_step_cost=1.0), replay.sample, policy_steps)
    inverse = fit(InverseModelLoss(InverseModel(MLPEncoder(2, 64, (128,)), env.num_directions, hidden=(128,))),
                  replay.sample, policy_steps)
    print(f"uvpn: loss_advantage {uvpn[0]['loss_advantage']:.3f} -> {uvpn[-1]['loss_advantage']:.3f}; "
          f"inverse model accuracy {inverse[0]['accuracy']:.2f} -> {inverse[-1]['accuracy']:.2f}")

    # the value against the exact geodesic of the maze, on random free pairs
    p, q = env.sample_free(500), env.sample_free(500)
    with torch.no_grad():
        v = value(TensorDict({"observation": p, "goal": q}, batch_size=[500]))["value"]
    r = float(np.corrcoef(v.numpy(), env.geodesic_oracle().distance(p, q).numpy())[0, 1])
    print(f"V against the exact geodesic: pearson r {r:.3f}")
    return {"value_pearson_r": r, "inverse_accuracy": inverse[-1]["accuracy"],
            "loss_advantage_first": uvpn[0]["loss_advantage"], "loss_advantage_last": uvpn[-1]["loss_advantage"]}


if __name__ == "__main__":
    main()
