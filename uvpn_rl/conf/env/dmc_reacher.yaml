# dm-control reacher (easy), goal-conditioned, state observations [cos q1, sin q1, cos q2, sin q2, dq1, dq2],
# 8 discrete torque patterns; dm-control's success radius (target + finger, 0.06 m). Tuned settings:
# preset/dmc_reacher.yaml.
kind: dmc
domain: reacher
obs_mode: state
max_steps: 200     # episode length before truncation (env steps)
num_envs: 1        # dm-control envs are single
action_repeat: 4   # 4 control steps (0.08 s) per env step: an evaluation episode (100 steps) is 8 s
