# dm-control reacher (easy), goal-conditioned, pixels observations, 8 discrete directions.
kind: dmc
domain: reacher
obs_mode: pixels
max_steps: 200   # episode length before truncation
num_envs: 1      # dm-control envs are single
