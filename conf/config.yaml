# The think-act-learn trainer (uvpn-train). Each group mirrors a part of the package; every key is commented
# in its group file, and validated at start against uvpn_rl.trainers.config.
defaults:
  - env: maze_c            # conf/env: maze_c, maze_four_rooms, dmc_point_mass, dmc_reacher (+ _pixels)
  - collector: multi_sync  # conf/collector: single, multi_sync, multi_async, ray
  - graph: default         # conf/graph: the episodic memory graph
  - planner: uvpn_star     # conf/planner: search priority and plan following
  - algo: uvpn             # conf/algo: uvpn, gred
  - logger: csv            # conf/logger: csv, tensorboard, wandb
  - _self_

seed: 0               # global seed
iterations: 10        # think-act-learn iterations (one collected batch each)
run_dir: null         # null: Hydra's run directory (hydra.run.dir=...)
checkpoint_every: 1   # iterations between checkpoints (0: only at the end)
resume: false         # true: continue the run in hydra.run.dir; or a run directory to continue
progress: true        # progress bar
threads: 0            # torch threads of the learner (0: torch's default)
plots: true           # write the PNG figures into the run directory
stop_after: 0         # testing aid: stop after this many iterations as if killed (0: never)

eval:
  num_pairs: 50       # fixed start/goal pairs per policy
  pairs: hard         # hard: geodesic >= 1.3 x straight line (across the wall) | random
  max_steps: 100      # steps per evaluation episode
  seed: 1234          # seed of the evaluation pairs
  value_pairs: 1000   # held-out pairs scoring V against the geodesic oracle
  priorities: [bfs, dijkstra, greedy, astar, uvpn, uvpn_star]  # planning cost measured for these
  every: 0            # evaluate every k iterations (0: only at the end)

hydra:
  run:
    dir: outputs/train/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
