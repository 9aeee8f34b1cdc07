# @package _global_
# Tuned settings of env=dmc_reacher (docs/presets.md gives the measurements behind each); the planner keeps its
# defaults (the inverse model toward the next vertex).
defaults:
  - dmc
  - _self_
graph:
  trajectory_weight: 1.0  # a walked step weighs one step (its known cost), not the local metric's estimate of it
