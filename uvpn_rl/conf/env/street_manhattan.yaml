# @package _global_
# Street views of Manhattan (momepy's OSMnx street graph, 46 intersections: about 830 views 10 m apart), state
# observations that hold no coordinate (what the agent sees around it); the [street] extra.
env:
  kind: street
  city: manhattan
  step_size: 10.0   # metres between views (StreetLearn's panoramas are about 10 m apart)
  max_steps: 300    # opposite corners are about 160 moves apart
eval:
  max_steps: 300
graph:
  r_min: 0.1        # views are discrete: an observation seen before is not stored again (and no zero-length edge)
