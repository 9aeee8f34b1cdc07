# Planning with priority bfs, re-planning every step (a cached plan is reused while it stays valid), pruning edges the agent fails to traverse.
priority: bfs       # bfs | dijkstra | greedy | astar | uvpn | uvpn_star
heuristic_weight: 1.0 # w in D + w * H
low_level: inverse    # waypoint -> action: inverse (inverse model) | advantage (UVPN head)
fail_steps: 4         # a waypoint not reached within this many steps: its edge is pruned
reach_radius: 0.5     # local-metric distance that counts as reaching a waypoint
prune_radius: 0.0     # a failure also prunes u's other out-edges ending this close to w (0: only u->w)
evict_after: 2        # a vertex the agent failed to reach from this many vertices is removed (0: never)
stall_steps: 6        # no shorter remaining plan for this many steps: prune its first edge (0: off)
horizon: 1.0          # low-level target: farthest plan vertex within this path length (0: next vertex)
prune: true           # prune failed edges in the shared graph
soft_prune: false     # count failures; disable after graph.fail_threshold; restore on success
cache_plans: true     # reuse the cached plan while the agent follows it (repair, not re-plan)
mark_visited: true    # mark traversed edges visited; the mask resets with the goal
