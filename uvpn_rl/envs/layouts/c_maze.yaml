# The paper's Maze: a wall from the left splits the arena into a C; the only passage is on the right.
# The wall is 0.1 thick, one move of the default step: the learned local metric proposes edges through it, which the
# agent must discover and prune (causal structure learning, paper 2.3).
size: 1.0
walls:
  - [-1.0, -0.05, 0.5, 0.05]
