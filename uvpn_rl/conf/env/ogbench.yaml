# OGBench's point mazes (the [ogbench] extra): env.name names the maze or the dataset,
# pointmaze-{medium,large,giant}-{navigate,stitch}-v0; actions are 8 unit directions of its Box. Tuned settings:
# preset/ogbench.yaml.
kind: gym
name: pointmaze-medium-navigate-v0
max_steps: 1000  # the benchmark's episode length
num_envs: 1      # gymnasium envs are single
