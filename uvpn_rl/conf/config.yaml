# The think-act-learn trainer (uvpn-train). Every key, its default and its comment live in the structured
# configs (uvpn_rl.trainers.config.TrainConfig, registered as train_schema); this file only picks the options.
defaults:
  - train_schema
  - env: maze_c            # env/: maze_c, maze_four_rooms, dmc_point_mass, dmc_reacher, street_manhattan, street_helsinki (+ _pixels), ogbench
  - collector: multi_sync  # collector/: single, multi_sync, multi_async, ray
  - planner: uvpn_star     # one option per search priority: bfs, dijkstra, greedy, astar, uvpn, uvpn_star
  - algo: uvpn             # uvpn, gred
  - logger: csv            # csv, tensorboard, wandb
  - optional preset: ${env}  # preset/: the tuned settings that go with the env option (none for maze_c): after
  #                           the other groups, so picking a collector or planner keeps them; the command line wins
  - loop: tight            # tight (plan-driven collection + persistent pruning) | off (the ablation)
  - _self_

hydra:
  run:
    dir: outputs/train/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
