# The paper's Maze: a wall from the left splits the arena into a C; the only passage is on the right.
# The wall is 0.2 thick (two moves of the default step): graph edges shorter than that never cross it.
size: 1.0
walls:
  - [-1.0, -0.1, 0.5, 0.1]
