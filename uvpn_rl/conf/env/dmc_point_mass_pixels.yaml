# @package _global_
# dm-control point_mass (easy), goal-conditioned, 64x64 top-down pixels (no velocity in a frame), 8 discrete directions.
# The options below were chosen by measurement (README, dm-control); the task itself (success radius 0.03 m,
# episodes of max_steps env steps) is dm-control's.
env:
  kind: dmc
  domain: point_mass
  obs_mode: pixels
  max_steps: 200     # episode length before truncation (env steps)
  num_envs: 1        # dm-control envs are single
  action_repeat: 8   # 8 control steps (0.16 s) per env step: the mass tops out at 0.1 m/s, so at 1 an evaluation
  #                    episode (eval.max_steps = 100 steps, 2 s) could not cross the arena (up to 7 s); at 8 it is
  #                    16 s, within dm-control's own 20 s episodes
  frame_stack: 2     # an observation holds the renders of the last 2 env steps: it shows the velocity a frame lacks
graph:
  capacity: 3000     # the state is 4-D (place and velocity): 1500 vertices left the graph without edges
  r_max: 3.0         # metric edges up to 3 env steps long
  fail_threshold: 3  # a pair is blocked for good after 3 failed traversals (momentum makes single misses common)
planner:
  low_level: model          # one-step V-greedy through the latent model in V's embedding: success_planner 1.00 on
  #                           seed 0 (the UVPN head as low level: 0.02 - 0.04; it does not learn an action's small
  #                           effect under momentum from pixels, while V ranks the next states right; README)
  target_rest_frames: 2     # the low level heads for a plan vertex at rest (both frames its latest), as goals are
  horizon: 15.0             # low-level target: the farthest plan vertex within 15 steps of path
  fail_steps: 20            # a subgoal 15 steps ahead is not reached in 4 steps
  stall_steps: 0
  evict_after: 0            # the arena does not change
algo:
  encoder: keypoints  # spatial-softmax keypoints: the mass is a 2x2-pixel dot, which the strided conv net could not
  #                     place (V against the reference: r 0.156 with conv, 0.910 with keypoints; V fit to its own graph
  #                     0.455 -> 0.984; success_planner 0.04 either way: the early-fused conv low level does not reach
  #                     the 3 cm radius; 1587 -> 2807 s; README, dm-control)
  metric_objective: contrastive  # calibrated InfoNCE local metric, as the state option (measured together with the
  near_goal_fraction: 0.5        # encoder, seed 0)
  model_steps: 300        # the latent model's steps per iteration (planner.low_level=model)
  goal_rest_frames: 2     # the UVPN head's relabelled goals at rest, as evaluation goals are
