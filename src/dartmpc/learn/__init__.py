"""dartmpc.learn — imitation learning of the Plan B policy (extra ``learn``)."""
