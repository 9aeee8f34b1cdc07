"""uvpn_rl.graph"""
