# The paper's adaptation case: c_maze plus a vertical separation (two blocks), leaving a doorway in each half.
size: 1.0
walls:
  - [-1.0, -0.1, 0.5, 0.1]    # the c_maze wall
  - [-0.1, 0.45, 0.1, 1.0]    # upper block of the vertical separation (doorway at 0.1 < y < 0.45)
  - [-0.1, -1.0, 0.1, -0.45]  # lower block (doorway at -0.45 < y < -0.1)
