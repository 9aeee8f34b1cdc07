# Four rooms, pixel observations.
layout: four_rooms
obs_mode: pixels
