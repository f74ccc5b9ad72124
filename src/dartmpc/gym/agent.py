"""``PolicyAgent``: a Plan B policy (features ξ → [δ, p]) acting in a dartmpc environment."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.learned.policy import checked_call, load_policy
from dartmpc.gym.observation import FEATURES, command_to_action


class PolicyAgent:
    """Maps an env observation to the env's action with a feature policy.

    ``policy``: anything :func:`~dartmpc.control.learned.policy.load_policy` accepts (None: the
    shipped ONNX policy); ``delta_max`` (rad): the env's steering limit
    (``env.unwrapped.delta_max``). The policy reads the observation's first five entries
    (ξ); a failing policy gives a non-finite action (the env brakes and counts it).
    """

    def __init__(self, policy: Any = None, *, delta_max: float) -> None:
        self.policy = load_policy(policy)
        self.delta_max = float(delta_max)

    def __call__(self, observation: NDArray) -> NDArray:
        xi = np.asarray(observation, dtype=np.float32)[FEATURES].reshape(1, -1)
        u = checked_call(self.policy, xi)
        if u is None:
            return np.full(2, np.nan, dtype=np.float32)
        return command_to_action(u[0], self.delta_max)
