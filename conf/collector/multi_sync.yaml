# Two spawned worker processes; each batch gathers both (torchrl MultiSyncCollector, cat_results=0).
kind: multi_sync          # single | multi_sync | multi_async | ray
num_workers: 2            # env worker processes
frames_per_batch: 1600    # frames per batch over all workers (divisible by num_workers)
total_frames: 16000       # stop after this many frames (-1: no limit)
max_frames_per_traj: null # extra reset after this many steps (null: the env's own done)
init_random_frames: null  # frames with a random policy before the given one is used
reset_at_each_iter: false # reset every env at the start of each batch
split_trajs: false        # split batches into padded trajectories
exploration_type: random  # random | deterministic | mode | mean
device: null              # policy/env device in the workers (null: their own)
storing_device: null      # device of the yielded batches (null: device)
seed: ${seed}             # workers get distinct seeds derived from it
update_at_each_batch: false # push weights at every batch (else the trainer calls update_policy_weights_)
ray_address: null         # ray only: null starts a local instance; "auto" or host:port joins a cluster
ray_num_cpus: 1.0         # ray only: CPUs per worker actor
ray_num_gpus: 0.0         # ray only: GPUs per worker actor
ray_memory: null          # ray only: memory (bytes) per worker actor
ray_object_store_memory: 268435456 # ray only: object store of a local instance (bytes)
ray_sync: true            # ray only: gather every worker's batch per iteration
