# The adaptation layout: c_maze plus a vertical separation with doorways (four rooms).
layout: four_rooms
