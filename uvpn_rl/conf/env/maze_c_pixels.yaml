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
algo:
  failure_coef: 0.0  # failed traversals are pruned but not pushed apart by the local metric: on pixels the reach test
  #                    rarely fires (nearest vertices 0.28 moves apart, a noisy metric), so most failures are real
  #                    neighbours (468 of 722 stored failures under 1.5 moves apart), and pushing them apart let the
  #                    one-move pairs drift to 1.23 and 1,283 metric edges span over 3 moves. Without: 0.88, 639 edges,
  #                    value r 0.70 against 0.66, success_planner still 0.00 (README, pixels)
planner:
  low_level: advantage  # the UVPN head steers to the waypoint: on pixels the inverse model, trained on exact one-move
  #                       pairs, does not carry over to a vertex frame at another offset (on one checkpoint its moves
  #                       pointed toward one-move targets with a mean cosine of 0.39, the UVPN head's 0.93); seed 0:
  #                       success_planner 0.88 against 0.24 with the inverse model (at 450 steps an iteration; README)
