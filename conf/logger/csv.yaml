# CSV scalars under <run_dir>/<exp_name>/scalars (TorchRL CSVLogger).
backend: csv          # csv | tensorboard | wandb
exp_name: uvpn        # experiment name
project: uvpn_rl      # wandb project (unused here)
