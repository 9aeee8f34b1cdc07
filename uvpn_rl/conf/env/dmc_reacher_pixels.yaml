# @package _global_
# dm-control reacher (easy), goal-conditioned, 64x64 top-down pixels (no velocity in a frame),
# 8 discrete torque patterns. The options below were chosen by measurement (README, dm-control); the task itself
# (dm-control's success radius: target + finger, 0.06 m; episodes of max_steps env steps) is unchanged.
env:
  kind: dmc
  domain: reacher
  obs_mode: pixels
  max_steps: 200     # episode length before truncation (env steps)
  num_envs: 1        # dm-control envs are single
  action_repeat: 4   # 4 control steps (0.08 s) per env step: an evaluation episode (100 steps) is 8 s, within
  #                    dm-control's own 20 s episodes
  frame_stack: 2     # an observation holds the renders of the last 2 env steps: it shows the velocity a frame lacks
graph:
  capacity: 3000     # the state is 4-D (joint angles and velocities); pixels: 2-D (a frame shows no velocity)
  r_max: 3.0         # metric edges up to 3 env steps long
  fail_threshold: 3  # a pair is blocked for good after 3 failed traversals
planner:
  low_level: model          # one-step V-greedy through the latent model in V's embedding, as on the pixel point mass:
  #                           success_planner 0.90 on seed 0 (random 0.48); the inverse model toward the next vertex,
  #                           with one frame: 0.68 (random 0.70; README). The rest as the planner's defaults (fail after
  #                           4 steps, the stall rule, eviction)
  target_rest_frames: 2     # the low level heads for a plan vertex at rest (both frames its latest), as goals are
algo:
  model_steps: 300          # the latent model's steps per iteration (planner.low_level=model)
  goal_rest_frames: 2       # the UVPN head's relabelled goals at rest, as evaluation goals are
