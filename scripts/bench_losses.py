"""Training steps/s of each uvpn_rl loss at batch 256 on CPU.

Encoders: ``mlp`` on 4-dim state observations (hidden 256-256, embedding 32); on 3x64x64 uint8 pixels the
default ``conv`` (frames average-pooled to 32x32 inside the encoder), ``conv64`` (the same net at full 64x64
resolution, channels_last) and, with ``--resnet``, the paper's ``resnet18`` + CoordConv. ``--compile`` adds
``conv_compiled`` (``torch.compile`` of the default conv; its compile time is reported). One step = loss forward +
backward + Adam step; the figure is the inverse of the median step time. Batch 256 means 256 transitions /
pairs; for GRED it is 32 planned paths of 9 vertices (256 student pairs, backward relabelling, inverse teacher
frozen).

Also reports the FLOP-based floor of a value-distillation step with the default conv: its FLOPs (forward +
backward ~ 3x the forward of the 512 images of a batch) over the measured matmul rate of this machine
(``matmul_gflops``: a 1024^3 float32 GEMM on the benchmark's threads), as ``value_distillation_conv_floor_steps_per_s``.

Writes a flat JSON object with keys ``<loss>_<encoder>_steps_per_s`` (plus ``batch_size``, ``torch_threads`` and
the floor keys). On a shared 2-core machine ``--threads 1`` gives steadier figures (2 threads oversubscribe
under load).

    python scripts/bench_losses.py [--out results/bench_losses.json] [--quick] [--threads N] [--resnet] [--compile]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
from tensordict import TensorDict

from uvpn_rl._timing import matmul_gflops
from uvpn_rl.modules import AdvantageHead, DistanceValue, GoalPolicy, InverseModel, LocalMetric, make_encoder
from uvpn_rl.objectives import GREDLoss, InverseModelLoss, LocalMetricLoss, UVPNLoss, ValueDistillationLoss

BATCH = 256
NUM_ACTIONS = 4
LOSSES = ("local_metric", "value_distillation", "uvpn", "inverse_model", "gred")


#: benchmark encoder name -> (make_encoder kind, kwargs, torch.compile it)
ENCODERS = {
    "mlp": ("mlp", {"hidden": (256, 256)}, False),
    "conv": ("conv", {}, False),  # the default pixel encoder (64x64 average-pooled to 32x32)
    "conv64": ("conv", {"downsample": 1}, False),  # the same net at full resolution
    "conv_compiled": ("conv", {}, True),
    "resnet18": ("resnet18", {}, False),  # the paper's trunk (6.8)
}


def make_obs(encoder: str, *shape: int) -> torch.Tensor:
    if encoder == "mlp":
        return torch.randn(*shape, 4)
    return torch.randint(0, 256, (*shape, 3, 64, 64), dtype=torch.uint8)


def build(loss_name: str, encoder: str):
    obs_shape = (4,) if encoder == "mlp" else (3, 64, 64)
    kind, kw, compiled = ENCODERS[encoder]

    def enc(out_dim=32):
        e = make_encoder(kind, obs_shape, out_dim, **kw)
        if compiled:
            e.compile()
        return e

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


def steps_per_s(loss_name: str, encoder: str, steps: int, warmup: int) -> tuple[float, float]:
    """(steps/s from the median step time, seconds spent in the warm-up steps)."""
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

    t0 = time.perf_counter()
    for _ in range(warmup):
        step()
    warm = time.perf_counter() - t0
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    return 1.0 / statistics.median(times), warm


def value_step_flops(encoder: str = "conv") -> float:
    """FLOPs of one value-distillation step at batch ``BATCH``: 2 x BATCH images, forward + backward ~ 3 x
    forward (the Adam update and the loss are negligible)."""
    kind, kw, _ = ENCODERS[encoder]
    return 3.0 * 2 * BATCH * make_encoder(kind, (3, 64, 64), 32, **kw).forward_flops()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="results/bench_losses.json")
    ap.add_argument("--quick", action="store_true", help="few steps per configuration (under a minute)")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    ap.add_argument("--resnet", action="store_true", help="also the paper's ResNet-18 + CoordConv (slow on CPU)")
    ap.add_argument("--compile", action="store_true", help="also torch.compile of the default conv")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    pixel = (5, 2) if args.quick else (15, 3)
    plan = {"mlp": (20, 3) if args.quick else (100, 5), "conv": pixel, "conv64": (3, 1) if args.quick else (8, 2)}
    if args.compile:
        plan["conv_compiled"] = (pixel[0], 2)
    if args.resnet:
        plan["resnet18"] = (2, 1) if args.quick else (4, 1)
    results: dict[str, float] = {"batch_size": BATCH, "torch_threads": torch.get_num_threads()}
    print(f"batch {BATCH}, torch threads {torch.get_num_threads()}, {'quick' if args.quick else 'full'} run")
    print(f"{'loss':<20}{'encoder':<14}{'steps/s':>10}{'warm-up s':>11}")
    for encoder, (steps, warmup) in plan.items():
        for name in LOSSES:
            sps, warm = steps_per_s(name, encoder, steps, warmup)
            results[f"{name}_{encoder}_steps_per_s"] = round(sps, 2)
            if encoder == "conv_compiled":
                results[f"{name}_{encoder}_warmup_s"] = round(warm, 1)
            print(f"{name:<20}{encoder:<14}{sps:>10.2f}{warm:>11.1f}", flush=True)
    gflops, flops = matmul_gflops(1024, 20), value_step_flops("conv")
    results.update(matmul_gflops=round(gflops, 1), value_distillation_conv_gflop_per_step=round(flops / 1e9, 3),
                   value_distillation_conv_floor_steps_per_s=round(gflops * 1e9 / flops, 1))
    print(f"FLOP floor (default conv, value distillation): {flops / 1e9:.3f} GFLOP/step at {gflops:.0f} GFLOP/s "
          f"matmul -> at most {gflops * 1e9 / flops:.0f} steps/s", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
