# The paper's adaptation case: c_maze plus a vertical separation (two blocks), leaving a doorway in each half.
# Every wall is one move (0.1) thick.
size: 1.0
walls:
  - [-1.0, -0.05, 0.5, 0.05]    # the c_maze wall
  - [-0.05, 0.45, 0.05, 1.0]    # upper block of the vertical separation (doorway at 0.05 < y < 0.45)
  - [-0.05, -1.0, 0.05, -0.45]  # lower block (doorway at -0.45 < y < -0.05)
