# @package _global_
# The paper's Maze, pixel observations (3 x 64 x 64 top-down render).
env:
  layout: c_maze
  obs_mode: pixels
graph:
  skip_duplicates: true  # frames repeat (an agent at a wall): stored, duplicates are never evicted and filled the
  #                        graph (253 distinct frames in 1500 vertices, no pair reachable; with this: all reachable)
