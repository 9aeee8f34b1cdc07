# @package _global_
# The paper's Maze, pixel observations (3 x 64 x 64 top-down render).
env:
  layout: c_maze
  obs_mode: pixels
graph:
  skip_duplicates: true  # frames repeat (an agent at a wall): stored, duplicates are never evicted and filled the
  #                        graph (253 distinct frames in 1500 vertices, no pair reachable; with this: all reachable)
  shortcut_jaccard: 0.2  # the pixel metric links some frames several moves apart or across the wall (3.5 % of the
  #                        metric edges of a run without it spanned over 2 moves, and carried the shortest paths:
  #                        graph path vs geodesic r 0.555); unlinking edges whose ends share few neighbours (2 passes)
  #                        gave value_pearson_r 0.963 against 0.626 (seed 0; README, pixels)
  r_max: 1.2  # metric edges only within 1.2 (default 1.5): the pixel metric puts 10 % of pairs 2 moves apart below
  #             1.21; with the model low level (below), seeds 0 / 1: value_pearson_r 0.903 / 0.956 against 0.874 /
  #             0.950 at 1.5, success_planner 0.98 / 0.96 against 0.94 / 1.00 (README, pixels)
algo:
  failure_coef: 0.3  # failed traversals pushed apart by the local metric, gently (state default 1.0) and ...
  failure_margin: 1.3  # ... only just beyond graph.r_max (default: metric_margin, 2.0): on pixels most failures are
  #                      real neighbours (65 % of one run's blocked pairs under 1.5 moves apart), which a push to 2.0
  #                      dragged apart (one-move pairs at 1.15, 3,551 of 4,200 pairs unconnected; stop 36), but the
  #                      crossings of a wall among them taught the metric the wall: on the S-maze (a layout no file
  #                      holds, seed 0) value_pearson_r 0.846 against 0.750 with failure_coef 0, success_planner 1.00
  #                      (0.90), wall-crossing metric edges 0.19 % (0.64 %); C-maze r 0.976 (0.974), planner 1.00
  #                      (0.98) (README, pixels)
  final_metric_steps: 300  # a closing fit of the local metric before the final rebuild (no collection follows) ...
  final_value_steps: 400  # ... and of V on that graph: the S-maze's (a layout no file holds) seed-0 graph had kept 2
  #                         mid-wall metric edges (graph path r 0.896); redoing that run's last iteration from its
  #                         iteration-9 checkpoint, none (path r 0.995), value_pearson_r 0.935 against 0.846,
  #                         success_planner 0.96 (1.00); C-maze r 0.978 (0.976), planner 1.00 (1.00); S-maze seed 1
  #                         r 0.975 (0.971), planner 0.90 (0.92): value gained, planner lost a little (README, pixels)
  model_steps: 300  # a one-step model in the local metric's embedding (below) ...
  model_space: metric
planner:
  low_level: model  # ... steers to the plan's targets, greedy in the local metric: on a checkpoint of the run before
  #                   (planner 0.50) the UVPN head pointed toward targets a move away with a mean cosine of 0.69 (13 %
  #                   away), metric-greedy with the simulator 0.94; in the loop success_planner 1.00 / 0.94 on seeds
  #                   1 / 0 against 0.50 / 0.66 with the UVPN head (README, pixels)
  horizon: 2.0  # the low level steers to the farthest plan vertex within 2 metric units (about two moves; default
  #               1): vertices lie about 0.3 moves apart and a move is one long, so a target under a move away is
  #               passed back and forth. Seed 0: C-maze value_pearson_r 0.974 against 0.903, success_planner 0.98
  #               (0.98), within 25 steps 0.58 (0.32); S-maze (a layout no file holds) planner 0.90 against 0.60,
  #               r 0.750 (0.746) (README, pixels)
