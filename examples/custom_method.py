"""A new method in one module: UVPN without the evaluated baselines, and a callback that logs the graph's degree.

    python examples/custom_method.py [--quick]        # or: uvpn-train algo.name=uvpn_lean (after importing this)

A method subclasses ``Method`` (here the shipped ``UVPN``), says which loss entries it trains (``losses``), which
head collects (``collect_head``), which policies evaluation reports (``evaluated``) and its own keys
(``Config``, set as ``algo.options.<key>``), and registers itself;
the trainer runs its entries phase by phase and calls its callbacks (``on_iteration_start``, ``after_learn``,
``after_evaluation``). An option file ``conf/algo/uvpn_lean.yaml`` holding ``name: uvpn_lean`` would make it
``algo=uvpn_lean`` on the command line; registered methods get that option from ``register_configs`` too.
"""

from __future__ import annotations

import argparse

from dataclasses import dataclass

from uvpn_rl.planners import Baseline
from uvpn_rl.trainers import UVPNTrainer
from uvpn_rl.trainers.methods import UVPN, register_method


@register_method
class LeanUVPN(UVPN):
    """UVPN's metric, value and advantage head only: no stand-alone inverse model, no GRED policy."""

    name = "uvpn_lean"

    @dataclass
    class Config:  # the method's own keys: algo.options.log_degree=false
        log_degree: bool = True  # log train/graph/mean_degree after every learn phase

    def losses(self, nets, spec, memory):
        return {k: e for k, e in super().losses(nets, spec, memory).items() if k not in ("inverse", "gred")}

    def evaluated(self):
        return {Baseline.uvpn: "uvpn", Baseline.random: None}

    def after_learn(self, trainer, metrics):
        if not self.options.log_degree:
            return
        graph = trainer.parts.graph
        metrics["train/graph/mean_degree"] = graph.num_edges() / max(graph.num_vertices, 1)


def main(argv=None) -> dict:
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--quick", action="store_true")
    quick = args.parse_args(argv).quick
    small = {"iterations": 1, "collector": {"kind": "single", "frames_per_batch": 400}, "graph": {"capacity": 300},
             "env": {"num_envs": 4, "max_steps": 50}, "eval": {"num_pairs": 4, "value_pairs": 100, "max_steps": 30}}
    # --quick: few learning steps, the closing fit included (algo.final_uvpn_steps, 5 x uvpn_steps by default)
    algo = {"name": "uvpn_lean", **({"metric_steps": 50, "value_steps": 100, "uvpn_steps": 100,
                                     "final_uvpn_steps": 100} if quick else {})}
    cfg = {"algo": algo, "run_dir": "outputs/custom_method", "plots": False, **(small if quick else {})}
    trainer = UVPNTrainer(cfg)
    summary = trainer.train()
    return {"losses": list(trainer.parts.losses), **summary}


if __name__ == "__main__":
    main()
