# @package _global_
# Street views of central Helsinki (about 1,500 views), pixel observations.
defaults:
  - street_helsinki
env:
  obs_mode: pixels
