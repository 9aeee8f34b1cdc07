# @package _global_
# Tuned settings of env=maze_c_pixels.
defaults:
  - maze_pixels
  - _self_
