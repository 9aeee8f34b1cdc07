# The paper's Maze, pixel observations (3 x 64 x 64 top-down render). Tuned settings: preset/maze_c_pixels.yaml.
layout: c_maze
obs_mode: pixels
