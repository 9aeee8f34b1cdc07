# The episodic memory graph: constant size through density-based eviction.
capacity: 1500            # vertices kept
writer: density           # density (evict the densest when full) | novelty (also skip near-duplicates)
density_p: 2.0            # p in w_i = sum_j 1 / e_ij^p
r_min: 0.0                # metric edges only above this local distance (novelty writer: skip closer)
r_max: 1.5                # metric edges only below this local distance (local-metric steps; < wall thickness 2)
max_degree: 16            # metric out-edges per vertex
trajectory_degree: 2      # reserved slots for trajectory edges (carry the action taken)
fail_threshold: 1         # soft pruning: failures before an edge is disabled
min_target_distance: 0.0  # value distillation: drop pairs closer than this
insert_per_iteration: 4000 # at most this many new transitions offered to the graph per iteration
