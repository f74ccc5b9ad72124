"""dartmpc.sim"""
