# dm-control point_mass (easy), goal-conditioned, pixels observations, 8 discrete directions.
kind: dmc
domain: point_mass
obs_mode: pixels
max_steps: 200   # episode length before truncation
num_envs: 1      # dm-control envs are single
