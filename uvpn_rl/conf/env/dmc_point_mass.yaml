# @package _global_
# dm-control point_mass (easy), goal-conditioned, state observations [x, y, vx, vy], 8 discrete directions.
# The options below were chosen by measurement (README, dm-control); the task itself (success radius 0.03 m,
# episodes of max_steps env steps) is dm-control's.
env:
  kind: dmc
  domain: point_mass
  obs_mode: state
  max_steps: 200     # episode length before truncation (env steps)
  num_envs: 1        # dm-control envs are single
  action_repeat: 8   # 8 control steps (0.16 s) per env step: the mass tops out at 0.1 m/s, so at 1 an evaluation
  #                    episode (eval.max_steps = 100 steps, 2 s) could not cross the arena (up to 7 s); at 8 it is
  #                    16 s, within dm-control's own 20 s episodes
graph:
  capacity: 3000     # the state is 4-D (place and velocity): 1500 vertices left the graph without edges
  r_max: 3.0         # metric edges up to 3 env steps long
  fail_threshold: 3  # a pair is blocked for good after 3 failed traversals (momentum makes single misses common)
planner:
  low_level: advantage      # the UVPN head reaches subgoals several steps away; the one-step inverse model does not
  horizon: 15.0             # low-level target: the farthest plan vertex within 15 steps of path
  target_rest_dims: [2, 3]  # ... taken at rest (velocities zeroed), as goals are
  fail_steps: 20            # a subgoal 15 steps ahead is not reached in 4 steps
  stall_steps: 0
  evict_after: 0            # the arena does not change
algo:
  metric_objective: contrastive  # InfoNCE local metric, calibrated to env steps (algo.metric_calibration): regressing
  #                                every transition to one step made the metric anisotropic where the replay hugs a
  #                                wall (seed 4: 12.5 |dx| + 47.6 |dy|, planner 0.08); seeds 0-4: planner 0.96-1.00,
  #                                UVPN policy 1.00 (README, dm-control)
  near_goal_fraction: 0.5   # half the UVPN head's relabelled goals drawn among the 8 batch rows nearest in V: with
  #                           uniform goals (mostly far) the head stalled 2-5 cm from goals (planner 0.80 -> 0.92)
  goal_rest_dims: [2, 3]    # its goals taken at rest, as the eval goals and the planner's targets are
  final_uvpn_steps: 4500    # a closing fit of the UVPN head (the planner's low level) on the whole replay after the
  #                           last collection: under-fit heads left seeds 1 / 2 at planner 0.30 / 0.66; with it 0.94 /
  #                           0.92 (spent inside the loop instead, the same steps changed what was collected: worse)
