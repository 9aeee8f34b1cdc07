# @package _global_
# Four rooms, pixel observations.
env:
  layout: four_rooms
  obs_mode: pixels
graph:
  skip_duplicates: true  # frames repeat: see maze_c_pixels
  shortcut_jaccard: 0.2  # see maze_c_pixels (not measured on four rooms)
  r_max: 1.2  # see maze_c_pixels (not measured on four rooms)
algo:
  failure_coef: 0.3  # see maze_c_pixels (not measured on four rooms)
  failure_margin: 1.3  # see maze_c_pixels (not measured on four rooms)
  final_metric_steps: 300  # see maze_c_pixels (not measured on four rooms)
  final_value_steps: 400  # see maze_c_pixels (not measured on four rooms)
  model_steps: 300  # see maze_c_pixels (not measured on four rooms)
  model_space: metric
planner:
  low_level: model  # see maze_c_pixels
  horizon: 2.0  # see maze_c_pixels (not measured on four rooms)
