"""Training steps/s of each uvpn_rl loss at batch 256 on CPU.

Encoders: ``mlp`` on 4-dim state observations (hidden 256-256, embedding 32) and the small ``conv`` encoder on
3x64x64 uint8 pixels. One step = loss forward + backward + Adam step. Batch 256 means 256 transitions / pairs;
for GRED it is 32 planned paths of 9 vertices (256 student pairs, backward relabelling, inverse teacher frozen).

Writes a flat JSON object with keys ``<loss>_<encoder>_steps_per_s`` (plus ``batch_size`` and ``torch_threads``).
On a shared 2-core machine ``--threads 1`` gives steadier figures (2 threads oversubscribe under load).

    python scripts/bench_losses.py [--out results/bench_losses.json] [--quick] [--threads N]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
from tensordict import TensorDict

from uvpn_rl.modules import AdvantageHead, DistanceValue, GoalPolicy, InverseModel, LocalMetric, make_encoder
from uvpn_rl.objectives import GREDLoss, InverseModelLoss, LocalMetricLoss, UVPNLoss, ValueDistillationLoss

BATCH = 256
NUM_ACTIONS = 4
LOSSES = ("local_metric", "value_distillation", "uvpn", "inverse_model", "gred")


def make_obs(encoder: str, *shape: int) -> torch.Tensor:
    if encoder == "mlp":
        return torch.randn(*shape, 4)
    return torch.randint(0, 256, (*shape, 3, 64, 64), dtype=torch.uint8)


def build(loss_name: str, encoder: str):
    obs_shape = (4,) if encoder == "mlp" else (3, 64, 64)
    kw = {"hidden": (256, 256)} if encoder == "mlp" else {}

    def enc(out_dim=32):
        return make_encoder(encoder, obs_shape, out_dim, **kw)

    B = BATCH
    trans = TensorDict({"observation": make_obs(encoder, B), "goal": make_obs(encoder, B),
                        "action": torch.randint(NUM_ACTIONS, (B,)), "target_length": torch.rand(B) * 20,
                        "next": {"observation": make_obs(encoder, B)}}, [B])
    if loss_name == "local_metric":
        return LocalMetricLoss(LocalMetric(enc())), trans
    if loss_name == "value_distillation":
        return ValueDistillationLoss(DistanceValue(enc())), trans
    if loss_name == "uvpn":
        return UVPNLoss(AdvantageHead(enc(), NUM_ACTIONS), DistanceValue(enc())), trans
    if loss_name == "inverse_model":
        return InverseModelLoss(InverseModel(enc(), NUM_ACTIONS)), trans
    if loss_name == "gred":
        n_paths, length = 32, 9
        paths = TensorDict(path_observations=make_obs(encoder, n_paths, length),
                           path_mask=torch.ones(n_paths, length, dtype=torch.bool), batch_size=[n_paths])
        return GREDLoss(GoalPolicy(enc(), NUM_ACTIONS), InverseModel(enc(), NUM_ACTIONS), relabel="backward"), paths
    raise ValueError(f"unknown loss {loss_name!r}")


def steps_per_s(loss_name: str, encoder: str, steps: int, warmup: int) -> float:
    torch.manual_seed(0)
    loss, data = build(loss_name, encoder)
    params = [p for p in loss.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=3e-4)

    def step():
        out = loss(data)
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()

    for _ in range(warmup):
        step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="results/bench_losses.json")
    ap.add_argument("--quick", action="store_true", help="few steps per configuration (under a minute)")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    plan = {"mlp": (10, 1) if args.quick else (100, 5), "conv": (2, 1) if args.quick else (10, 2)}
    results: dict[str, float] = {"batch_size": BATCH, "torch_threads": torch.get_num_threads()}
    print(f"batch {BATCH}, torch threads {torch.get_num_threads()}, {'quick' if args.quick else 'full'} run")
    print(f"{'loss':<20}{'encoder':<8}{'steps/s':>10}")
    for encoder, (steps, warmup) in plan.items():
        for name in LOSSES:
            sps = steps_per_s(name, encoder, steps, warmup)
            results[f"{name}_{encoder}_steps_per_s"] = round(sps, 2)
            print(f"{name:<20}{encoder:<8}{sps:>10.2f}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
