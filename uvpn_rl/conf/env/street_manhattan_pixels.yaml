# Street views of Manhattan, pixel observations (a 3 x 64 x 64 north-up render of the 160 m around the agent).
defaults:
  - street_manhattan
  - _self_
obs_mode: pixels
