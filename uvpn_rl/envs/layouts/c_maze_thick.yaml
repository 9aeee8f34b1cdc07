# A variant of c_maze whose wall is 0.2 thick (two moves): local-metric edges shorter than that never cross it.
# Not a default: the paper's conditions are the one-move wall of c_maze.
size: 1.0
walls:
  - [-1.0, -0.1, 0.5, 0.1]
