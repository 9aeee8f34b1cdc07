# @package _global_
# Street views of Manhattan (momepy's OSMnx street graph, 46 intersections: about 830 views 10 m apart), state
# observations that hold no coordinate (what the agent sees around it); the [street] extra.
env:
  kind: street
  city: manhattan
  step_size: 10.0   # metres between views (StreetLearn's panoramas are about 10 m apart)
  max_steps: 50     # collection episodes: short, so that starts (uniform over the views) cover the map
eval:
  max_steps: 300    # evaluation episodes: opposite corners are about 160 moves apart
graph:
  skip_duplicates: true  # views are discrete: a view already in the graph (the same observation, byte for byte)
                         # is not stored again, it links through its twin (merging by an embedding radius, as
                         # the novelty writer does, merged distinct views while the metric was untrained)
  r_max: 1.2        # metric edges within 1.2 moves: the local metric puts one move at 1.0 and far-apart views
                    # that look alike at 1.1-1.5 (wormholes; the default 1.5 let 16-22 in, r 0.77 -> 0.93)
  fail_threshold: 3 # a pair is blocked for good after 3 failed traversals (one failure is often the low level's)
  trajectory_degree: 8  # one trajectory slot per heading: an intersection keeps every street the agent walked
  reverse_trajectory: true  # a street walked one way is proposed the other way too (pruned if it fails): the
                            # graph missed true adjacencies walked only once and planned long detours
  trajectory_weight: 1.0  # a walked move weighs one step (its known cost), not the local metric's estimate of it:
                         # plans along walked streets add exact move counts
  target_distance_power: 1.0  # value pairs drawn in proportion to 1 / length: every distance range about equally
                              # often, so V is right near its goal too (Manhattan: r 0.960 -> 0.992 with the L1 value)
planner:
  evict_after: 0    # streets do not move: a view the agent failed to reach stays in the memory
  stall_steps: 0    # off: after another row's prune the plan is longer and 'no shorter plan in 6 steps' fires on
                    # real streets (37 of 38 stall prunes in an evaluation; planner 0.50 -> 0.92 without it)
  prune_abandoned: true  # one move lands on a view: an edge that the move missed and the next plan abandons has
                         # failed (a shortcut between look-alike views; otherwise never charged, the clock restarts)
  edge_actions: true  # a walked move is taken with the action that walked it (episodic control): the inverse model
                      # errs on 1.6 % of Helsinki's moves, always the same way, and its misses cut real links for
                      # good (Helsinki seed 0's final checkpoint: planner 0.68 -> 0.92, 30 -> 11 edges pruned)
algo:
  metric_steps: 1000  # a local metric over rich views (no coordinates) needs more fitting than the maze's x, y
  metric_margin: 3.0  # random pairs pushed beyond 3 moves, not 2: far-apart views that look alike stayed at
                      # 1.1-1.5 moves with 2, under r_max, and became wormholes that the value learned
  latent_dim: 32      # V = ||phi(o) - phi(g)||_1 in 32-D: shortest paths along a street grid are L1-like, and no
  latent_p: 1.0       # low-dimensional L2 embedding fits them (6,400 steps fit offline to one run's graph: mean error
                      # 4.2 moves with 3-D L2, 4.2 with 16-D L2, 3.3 with 8-D L1); 32-D L1 fits closer than 8-D (a
                      # fresh V fit to a final graph, 25,600 steps: mean error 0.58 / 0.68 moves) at ~5 % more value
                      # time (Manhattan: r 0.996-0.997 on 4 seeds; the corners' UVPN* spread over seeds, 1.32-1.79,
                      # hides any change in it: mean 1.57 with 8-D and with 32-D)
  final_value_steps: 19200  # a closing fit of V on the final graph (no collection follows it): between opposite
                            # corners D + V is nearly flat and V's small errors decide what UVPN* expands (Manhattan
                            # seed 0: 1.83 -> 1.52 expanded per step, 2,400 -> 19,200 closing steps at lr 3e-4)
  final_lr: 1.0e-3  # ... from a learning rate 3.3x the loop's: half stop 45's 38,400 steps at 3e-4, and as close
                    # (V refit offline from iteration 15 of five stop-45 runs, UVPN* at the corners: Manhattan
                    # seeds 0-3 1.19 / 1.21 / 1.28 / 1.35, against 1.18 / 1.27 / 1.30 / 1.47 with 38,400 steps at
                    # 3e-4 (seed 1 refit offline, the others the runs' own); Helsinki seed 0 1.89 against 2.21)
  final_lr_decay: cosine  # the closing fit's learning rate falls to 0 along a half cosine: V ends near a minimum of
                          # its loss, not where the last noisy step left it (4,800 more steps on two final
                          # checkpoints: UVPN* 1.16 / 1.75 -> constant lr 1.46 / 1.70, cosine 1.27 / 1.43)
  gred_steps: 200     # the GRED baseline gets half the default steps, which pays for the closing fit in the
                      # 10-minute budget (GRED's policy is not used to collect: it is only evaluated)
collector:
  frames_per_batch: 3200  # acting is cheap here (0.5 s of a 32 s iteration): twice the default frames, so that
                          # short side streets are walked at all (1600 left 7-13 of the 834 views never seen)
iterations: 16      # more acting: each failed shortcut is pruned only once the agent has tried it
