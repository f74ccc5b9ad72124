"""Small Track-like fakes and model parameters shared by several test modules (import:
``from fakes import ...``; ``tests/`` is on ``sys.path`` through pytest's rootdir conftest)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dartmpc.control.model import NU, NX, ControllerParams, f


class StraightReference:
    """A straight closed reference along +x (Track-like): s = x, e = y, lanes 5 m each side."""

    length, closed = 1.0e4, True

    def wrap(self, s):
        return np.mod(s, self.length)

    def to_frenet(self, xy):
        xy = np.asarray(xy, float).reshape(-1, 2)
        return xy[:, 0], xy[:, 1]

    def heading(self, s):
        return np.zeros(np.shape(s))

    curvature = heading

    def width_left(self, s):
        return np.full(np.shape(s), 5.0)

    width_right = width_left


# Identified race-car model parameters (linear tyres) and the same with magic-formula tyres,
# shared by the controller-model tests.
LIN_PARAMS = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=175600.0, Cr=260800.0,
                              K_delta=11.0, K_p=7.56, K_f=0.0566, delta_max=0.4,
                              delta_rate_max=1.2, width=2.0, length=4.6)
SAT_PARAMS = replace(LIN_PARAMS, Fyf_max=9300.0, Fyr_max=8600.0, shape_f=1.35, shape_r=1.3)


def fd_jacobians(x, u, kappa, p: ControllerParams, h: float = 1e-6):
    """Central-difference ``(∂f/∂x, ∂f/∂u)`` of the controller model ``p`` at ``(x, u, κ)``
    (state steps relative to ``max(1, |x_i|)``)."""
    A = np.empty((NX, NX))
    B = np.empty((NX, NU))
    for i in range(NX):
        e = np.zeros(NX)
        e[i] = h * max(1.0, abs(x[i]))
        A[:, i] = (f(x + e, u, kappa, p) - f(x - e, u, kappa, p)) / (2 * e[i])
    for i in range(NU):
        e = np.zeros(NU)
        e[i] = h
        B[:, i] = (f(x, u + e, kappa, p) - f(x, u - e, kappa, p)) / (2 * h)
    return A, B
