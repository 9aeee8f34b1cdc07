# @package _global_
# Tuned settings of env=street_manhattan_pixels: the street preset, without V's closing fit.
defaults:
  - street_manhattan
  - _self_
algo:
  final_value_steps: 0  # no closing fit of V: 19,200 conv value steps would add 15-19 minutes
  gred_steps: 400       # ... so GRED keeps its default steps
