# @package _global_
# Tuned settings of env=dmc_point_mass_pixels (docs/presets.md gives the measurements behind each).
defaults:
  - dmc
  - _self_
planner:
  low_level: model          # one-step V-greedy through the latent model: the UVPN head misses small moves on pixels
  target_rest_frames: 2     # the low level heads for a plan vertex at rest (both frames its latest), as goals are
  horizon: 15.0             # low-level target: the farthest plan vertex within 15 steps of path
  fail_steps: 20            # a subgoal 15 steps ahead is not reached in 4 steps
  stall_steps: 0            # off: long subgoals make slow progress look like a stall
  evict_after: 0            # the arena does not change
algo:
  encoder: keypoints        # spatial-softmax keypoints place the 2x2-pixel mass, which the strided conv net cannot
  metric_objective: contrastive  # calibrated InfoNCE local metric, as the state preset
  near_goal_fraction: 0.5   # as the state preset
  model_steps: 300          # the latent model's steps per iteration (planner.low_level=model)
  goal_rest_frames: 2       # the UVPN head's relabelled goals at rest, as evaluation goals are
