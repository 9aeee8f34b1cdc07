# @package _global_
# Tuned settings of env=dmc_point_mass (docs/presets.md gives the measurements behind each).
defaults:
  - dmc
  - _self_
planner:
  low_level: advantage      # the UVPN head reaches subgoals several steps away; the one-step inverse model does not
  horizon: 15.0             # low-level target: the farthest plan vertex within 15 steps of path
  target_rest_dims: [2, 3]  # ... taken at rest (velocities zeroed), as goals are
  fail_steps: 20            # a subgoal 15 steps ahead is not reached in 4 steps
  stall_steps: 0            # off: long subgoals make slow progress look like a stall
  evict_after: 0            # the arena does not change
algo:
  metric_objective: contrastive  # InfoNCE, calibrated to env steps: the regression metric stretches along walls
  near_goal_fraction: 0.5   # half the UVPN head's relabelled goals among the batch rows nearest in V, not all far
  goal_rest_dims: [2, 3]    # its goals taken at rest, as the eval goals and the planner's targets are
  final_uvpn_steps: 4500    # a closing fit of the UVPN head (the planner's low level) on the whole final replay
  final_lr_decay: constant  # these closing fits were measured at the loop's constant rate
