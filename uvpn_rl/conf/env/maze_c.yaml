# The paper's Maze (C-shaped: one wall from the left), state observations, 8 discrete moves (the defaults).
layout: c_maze
