# dm-control reacher (easy), goal-conditioned, state observations, 8 discrete directions.
kind: dmc
domain: reacher
obs_mode: state
max_steps: 200   # episode length before truncation
num_envs: 1      # dm-control envs are single
