"""dartmpc.viz"""
