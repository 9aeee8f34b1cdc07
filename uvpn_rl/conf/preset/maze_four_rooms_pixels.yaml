# @package _global_
# Tuned settings of env=maze_four_rooms_pixels: the C-maze's (not measured on four rooms).
defaults:
  - maze_pixels
  - _self_
