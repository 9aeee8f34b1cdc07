"""uvpn_rl.modules"""
