# dm-control point_mass (easy), 64x64 top-down pixels (no velocity in a frame). Tuned settings:
# preset/dmc_point_mass_pixels.yaml.
defaults:
  - dmc_point_mass
  - _self_
obs_mode: pixels
frame_stack: 2     # an observation holds the renders of the last 2 env steps: it shows the velocity a frame lacks
