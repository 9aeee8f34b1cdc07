# @package _global_
# Tuned settings of env=ogbench (docs/presets.md gives the measurements behind each).
graph:
  capacity: 4000                # about 90 vertices per free cell of the large maze (cells are 20 moves wide)
  r_max: 4.0                    # metric edges up to 4 moves: the walls are a cell (20 moves) thick
  insert_per_iteration: 20000   # a dataset's strided rows (200,000 at data.graph_stride=5) offered in 10 iterations
replay:
  capacity: 1100000             # a whole navigate / stitch dataset (1M transitions) and what collection adds
eval:
  max_steps: 1000               # the benchmark's episode length
