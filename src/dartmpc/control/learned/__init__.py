"""Plan B's parts: the learned policy (features, adapters) and the safety guard QP."""
