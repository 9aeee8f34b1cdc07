# Random exploration through a TorchRL collector (uvpn-explore); keys in uvpn_rl.experiments.explore.ExploreConfig.
defaults:
  - explore_schema
  - env: maze_c             # env/*.yaml
  - collector: multi_sync   # collector/*.yaml
  - _self_

hydra:
  run:
    dir: outputs/explore/${now:%Y-%m-%d_%H-%M-%S}   # run directory (hydra.run.dir=... sets it)
