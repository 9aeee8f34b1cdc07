# TensorBoard (pip install "uvpn_rl[tensorboard]").
backend: tensorboard  # csv | tensorboard | wandb
exp_name: uvpn        # experiment name
project: uvpn_rl      # wandb project (unused here)
