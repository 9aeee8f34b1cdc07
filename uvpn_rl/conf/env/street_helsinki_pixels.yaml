# @package _global_
# Street views of central Helsinki (about 1,500 views), pixel observations.
defaults:
  - street_helsinki
env:
  obs_mode: pixels
algo:
  final_value_steps: 0  # no closing fit of V: 19,200 conv value steps would add 15-19 minutes (17-22 steps/s)
  gred_steps: 400       # ... so GRED keeps its default steps
