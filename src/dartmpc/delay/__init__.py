"""dartmpc.delay"""
