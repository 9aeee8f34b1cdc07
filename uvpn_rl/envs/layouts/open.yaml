# An empty square arena [-size, size]^2.
size: 1.0   # half-width of the arena
walls: []   # axis-aligned rectangles [x0, y0, x1, y1]
