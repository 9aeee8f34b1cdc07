"""uvpn_rl.planners"""
