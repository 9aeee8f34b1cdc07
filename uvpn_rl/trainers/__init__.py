"""uvpn_rl.trainers"""
