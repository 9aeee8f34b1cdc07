# The paper's Maze: a wall from the left splits the arena into a C; the only passage is on the right.
size: 1.0
walls:
  - [-1.0, -0.05, 0.5, 0.05]
