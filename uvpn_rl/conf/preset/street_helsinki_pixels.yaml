# @package _global_
# Tuned settings of env=street_helsinki_pixels.
defaults:
  - street_helsinki
  - street_manhattan_pixels
  - _self_
