# The paper's Maze (C-shaped: one wall from the left), state observations, 8 discrete moves.
kind: maze            # maze | dmc
layout: c_maze        # layout name (uvpn_rl/envs/layouts), YAML path, or {size, walls}
obs_mode: state       # state | pixels | both
action_mode: discrete # discrete (num_directions compass moves) | continuous
num_directions: 8     # size of the discrete action set
step_size: 0.1        # length of one move; the arena is [-1, 1]^2
success_radius: null  # arrival radius (null: step_size)
max_steps: 100        # episode length before truncation
image_size: 64        # side of pixel observations
num_envs: 8           # episodes batched in one env per collector worker
seed: 0               # env seed (offset per worker by the collector)
