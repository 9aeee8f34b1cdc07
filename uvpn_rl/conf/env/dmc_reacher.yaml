# @package _global_
# dm-control reacher (easy), goal-conditioned, state observations [cos q1, sin q1, cos q2, sin q2, dq1, dq2],
# 8 discrete torque patterns. The options below were chosen by measurement (README, dm-control); the task itself
# (dm-control's success radius: target + finger, 0.06 m; episodes of max_steps env steps) is unchanged.
env:
  kind: dmc
  domain: reacher
  obs_mode: state
  max_steps: 200     # episode length before truncation (env steps)
  num_envs: 1        # dm-control envs are single
  action_repeat: 4   # 4 control steps (0.08 s) per env step: an evaluation episode (100 steps) is 8 s, within
  #                    dm-control's own 20 s episodes
graph:
  capacity: 3000     # the state is 4-D (joint angles and velocities)
  r_max: 3.0         # metric edges up to 3 env steps long
  fail_threshold: 3  # a pair is blocked for good after 3 failed traversals
  trajectory_weight: 1.0  # a walked step weighs one step (its known cost), not the local metric's estimate of it:
  #                         planner 0.74 / 0.68 -> 0.92 / 0.86 on seeds 0 / 1 (README, dm-control)
# planner: the defaults (the inverse model toward the next vertex, fail after 4 steps, stall rule, eviction). Measured
# on one trained reacher run (README): the UVPN head as low level with far subgoals, as on point_mass, reached 0.10;
# the defaults 0.78
