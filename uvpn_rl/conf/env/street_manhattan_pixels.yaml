# @package _global_
# Street views of Manhattan, pixel observations (a 3 x 64 x 64 north-up render of the 160 m around the agent).
defaults:
  - street_manhattan
env:
  obs_mode: pixels
algo:
  final_value_steps: 0  # no closing fit of V: 19,200 conv value steps would add 15-19 minutes (17-22 steps/s)
  gred_steps: 400       # ... so GRED keeps its default steps
