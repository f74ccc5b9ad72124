"""dartmpc.track"""
