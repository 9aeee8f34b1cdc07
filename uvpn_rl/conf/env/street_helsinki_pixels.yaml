# Street views of central Helsinki (about 1,500 views), pixel observations.
defaults:
  - street_helsinki
  - _self_
obs_mode: pixels
