# @package _global_
# Tuned settings of env=street_helsinki: Manhattan's, with room for every view of the larger sub-area.
defaults:
  - street_manhattan
  - _self_
graph:
  capacity: 2000    # every view of the sub-area (1,664 at env.max_views 1500): with 1500, eviction split streets
