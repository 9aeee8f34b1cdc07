# Random exploration through a TorchRL collector (the default job until the trainer lands).
defaults:
  - env: maze_c             # conf/env/*.yaml
  - collector: multi_sync   # conf/collector/*.yaml
  - _self_

seed: 0          # global seed (collector workers derive theirs from it)
progress: true   # show a progress bar

hydra:
  run:
    dir: outputs/explore/${now:%Y-%m-%d_%H-%M-%S}   # run directory (hydra.run.dir=... sets it)
