# @package _global_
# Settings of the pixel Maze presets (maze_c_pixels, maze_four_rooms_pixels; docs/presets.md gives the
# measurements behind each, taken on the C-maze and on an S-maze no file holds).
graph:
  skip_duplicates: true  # frames repeat (an agent at a wall): a repeated frame links through its twin, not stored
  shortcut_jaccard: 0.2  # unlink metric edges whose ends share few neighbours: the pixel metric links across walls
  r_max: 1.2             # metric edges within 1.2 (default 1.5): the pixel metric puts some two-move pairs below 1.2
algo:
  failure_coef: 0.3        # failed traversals pushed apart gently: most failures on pixels are real neighbours ...
  failure_margin: 1.3      # ... and only just beyond graph.r_max (default: metric_margin)
  final_metric_steps: 300  # a closing fit of the local metric before the final rebuild ...
  final_value_steps: 400   # ... and of V on that graph: fewer mid-wall edges in the final graph
  final_lr_decay: constant # these closing fits were measured at the loop's constant rate
  model_steps: 300         # a one-step model in the local metric's embedding ...
  model_space: metric
planner:
  low_level: model  # ... steers to the plan's targets, greedy in the local metric
  horizon: 2.0      # the low level steers to the farthest plan vertex within 2 metric units (about two moves)
