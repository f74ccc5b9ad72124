"""dartmpc.experiments"""
