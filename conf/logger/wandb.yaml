# Weights & Biases (pip install "uvpn_rl[wandb]").
backend: wandb        # csv | tensorboard | wandb
exp_name: uvpn        # experiment name
project: uvpn_rl      # wandb project (unused here)
