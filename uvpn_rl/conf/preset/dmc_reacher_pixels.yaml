# @package _global_
# Tuned settings of env=dmc_reacher_pixels (docs/presets.md gives the measurements behind each).
defaults:
  - dmc
  - _self_
planner:
  low_level: model          # one-step V-greedy through the latent model, as on the pixel point mass
  target_rest_frames: 2     # the low level heads for a plan vertex at rest (both frames its latest), as goals are
algo:
  model_steps: 300          # the latent model's steps per iteration (planner.low_level=model)
  goal_rest_frames: 2       # the UVPN head's relabelled goals at rest, as evaluation goals are
