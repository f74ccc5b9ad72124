"""dartmpc.control"""
