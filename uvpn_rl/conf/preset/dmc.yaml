# @package _global_
# Settings shared by the dm-control presets (docs/presets.md gives the measurements behind each).
graph:
  capacity: 3000     # the state holds place and velocity: 1500 vertices left the graph without edges
  r_max: 3.0         # metric edges up to 3 env steps long
  fail_threshold: 3  # a pair is blocked for good after 3 failed traversals: momentum makes single misses common
