"""The discrete LQR of the controller model: one Riccati solve for the tube's feedback gain
(:mod:`dartmpc.control.tube.robust`), Plan A's terminal weight and the LQR gains of Plan A and
Plan B.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams, discretize_batch
from dartmpc.errors import SolverError


class Weights(Protocol):
    """The MPC's stage weights and step (e.g. :class:`dartmpc.control.qp.tube_mpc.MPCConfig`;
    a protocol so that the model room does not import the QP above it)."""

    Q: Sequence[float]
    R: Sequence[float]
    R_rate: Sequence[float]
    dt: float


def dlqr(A: NDArray, B: NDArray, Q: NDArray, R: NDArray) -> tuple[NDArray, NDArray]:
    """(K, P): the discrete LQR gain (``u = K x``, sign included) of ``x⁺ = A x + B u`` with
    stage cost ``xᵀ Q x + uᵀ R u``, and the Riccati solution ``P``. Raises
    :class:`SolverError` when the Riccati equation has no stabilising solution."""
    try:
        P = solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SolverError(f"discrete Riccati equation failed: {exc}") from None
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), P


def lqr_terminal(p: ControllerParams, cfg: Weights, v: float) -> tuple[NDArray, NDArray]:
    """(Q_N, K): DARE solution and LQR gain on a straight line at speed ``v`` (m/s), with the
    MPC's weights (``R + R_rate / 10`` on the inputs) and step ``cfg.dt``.

    ``s`` is left out (unweighted integrator; its row/column of Q_N and column of K are 0).
    ``K`` follows the tube convention ``u = ū + K (x − x̄)``.
    """
    I = MODEL.index
    x = np.zeros(MODEL.nx)
    x[I.VX] = v
    Ad, Bd, _ = discretize_batch(x[None], np.zeros((1, MODEL.nu)), np.zeros(1), p, cfg.dt)
    keep = [i for i in range(MODEL.nx) if i != I.S]
    A, B = Ad[0][np.ix_(keep, keep)], Bd[0][keep]
    Q = np.diag(np.asarray(cfg.Q)[keep]) + 1e-6 * np.eye(len(keep))
    R = np.diag(np.asarray(cfg.R) + np.asarray(cfg.R_rate) * 0.1) + 1e-6 * np.eye(MODEL.nu)
    K, P = dlqr(A, B, Q, R)
    QN = np.zeros((MODEL.nx, MODEL.nx))
    QN[np.ix_(keep, keep)] = 0.5 * (P + P.T)
    Kf = np.zeros((MODEL.nu, MODEL.nx))
    Kf[:, keep] = K
    return QN, Kf
