# Four rooms, pixel observations. Tuned settings: preset/maze_four_rooms_pixels.yaml.
layout: four_rooms
obs_mode: pixels
