"""dartmpc.planning"""
