# dm-control point_mass (easy), goal-conditioned, state observations [x, y, vx, vy], 8 discrete directions; the
# task itself (success radius 0.03 m) is dm-control's. Its tuned settings: preset/dmc_point_mass.yaml.
kind: dmc
domain: point_mass
obs_mode: state
max_steps: 200     # episode length before truncation (env steps)
num_envs: 1        # dm-control envs are single
action_repeat: 8   # 8 control steps (0.16 s) per env step, so that an evaluation episode can cross the arena
