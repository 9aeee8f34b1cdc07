"""uvpn_rl.objectives"""
