# @package _global_
# Tuned settings of the street maps (env=street_manhattan; the other cities inherit them; docs/presets.md gives
# the measurements behind each).
eval:
  max_steps: 300    # evaluation episodes: opposite corners are about 160 moves apart
graph:
  skip_duplicates: true  # views are discrete: a view already in the graph links through its twin, not stored again
  r_max: 1.2        # metric edges within 1.2 moves: far-apart views that look alike sit at 1.1-1.5 (wormholes)
  fail_threshold: 3 # a pair is blocked for good after 3 failed traversals (one failure is often the low level's)
  trajectory_degree: 8  # one trajectory slot per heading: an intersection keeps every street the agent walked
  reverse_trajectory: true  # a street walked one way is proposed the other way too (pruned if it fails)
  trajectory_weight: 1.0  # a walked move weighs one step: plans along walked streets add exact move counts
  target_distance_power: 1.0  # value pairs drawn in proportion to 1 / length: V is right near its goal too
planner:
  evict_after: 0    # streets do not move: a view the agent failed to reach stays in the memory
  stall_steps: 0    # off: after another row's prune the plan is longer and the stall rule fires on real streets
  prune_abandoned: true  # an edge that a move missed and the next plan abandons has failed
  edge_actions: true  # a walked move is taken with the action that walked it, not the inverse model's guess
algo:
  metric_steps: 1000  # a local metric over rich views (no coordinates) needs more fitting than the maze's x, y
  metric_margin: 3.0  # random pairs pushed beyond 3 moves, not 2, so that look-alike far views stay above r_max
  latent_dim: 32      # V = ||phi(o) - phi(g)||_1 in 32-D: shortest paths along a street grid are L1-like ...
  latent_p: 1.0       # ... and no low-dimensional L2 embedding fits them
  final_value_steps: 19200  # a closing fit of V on the final graph: V's small errors decide what UVPN* expands
  final_lr: 1.0e-3  # ... from a learning rate 3.3x the loop's
  final_lr_decay: cosine  # ... falling to 0 along a half cosine: V ends near a minimum of its loss
  gred_steps: 200     # the GRED baseline (only evaluated) gets half the default steps, to pay for the closing fit
collector:
  frames_per_batch: 3200  # acting is cheap here: twice the default frames, so that short side streets are walked
iterations: 16      # more acting: each failed shortcut is pruned only once the agent has tried it
