"""dartmpc.vehicle"""
