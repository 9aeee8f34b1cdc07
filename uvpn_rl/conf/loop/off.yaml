# @package _global_
# The ablation: no tight loop. The learned policy collects alone, failed edges are not remembered across metric
# rebuilds, and failures do not train the local metric.
algo:
  planner_collect_fraction: 0.0
  failure_coef: 0.0
graph:
  persistent_pruning: false
