# dm-control reacher (easy), goal-conditioned, state observations, a fixed set of discrete directions.
kind: dmc             # maze | dmc
domain: reacher      # dm-control domain
task: easy            # dm-control task
obs_mode: state       # state | pixels
action_mode: discrete # discrete direction set
num_directions: 8     # size of the discrete action set
success_radius: null  # null: the task default (point mass 0.03, reacher target radius)
max_steps: 200        # episode length before truncation
image_size: 64        # side of pixel observations
num_envs: 1           # dm-control envs are single (ignored)
seed: 0               # env seed (offset per worker by the collector)
