"""What a known actuation delay does to the tube feedback, and how much of it stays usable.

The low-level law ``u(τ) = ū(τ) + K (x(τ) − x̄(τ))`` corrects an error measured at ``τ`` only
at ``τ + t_a`` (the actuation processing delay). The tube gain ``K`` is the LQR gain of the
delay-free model (:mod:`dartmpc.control.tube.robust`); behind a large ``t_a`` the same gain
destabilises the error loop (``docs/tuning.md``, "Delay margins").

:func:`delayed_gain_share` finds the share ``α ∈ [0, 1]`` of ``K`` for a delay of ``m``
low-level ticks from the error dynamics at the low-level step ``h``,

    e_{k+1} = A_h e_k + B_h α K e_{k−m}

(the state augmented with the ``m`` commands in flight; ``s`` left out: no row of ``K`` uses
it): the spectral radius ``ρ(α)`` of the augmented matrix on a grid of α, and the largest α
that keeps at least half of the best decay, ``1 − ρ(α) ≥ ½ (1 − min ρ)``. Without a delay
(and at the paper's 0.03 s) that is ``α = 1``: the calibrated tube unchanged. Where no α
stabilises the loop (``min ρ ≥ 1``, e.g. the race car above ~35 m/s at ``t_a`` = 0.3 s) the
share is the α of the smallest radius — the least unstable loop, ~0: the MPC's re-planning
from the delay-compensated state does the correcting.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.model.declaration import MODEL

#: Gain shares tried (0, 0.05, ..., 1).
GAIN_GRID = np.linspace(0.0, 1.0, 21)


def delayed_radius(A: NDArray, B: NDArray, K: NDArray, m: int, share: float) -> float:
    """Spectral radius of ``e⁺ = A e + B (share K) e_{−m}`` (``m`` ticks of input delay;
    ``s`` removed from the state)."""
    keep = [i for i in range(MODEL.nx) if i != MODEL.index.S]
    n, nu = len(keep), MODEL.nu
    Ar, Br, Kr = A[np.ix_(keep, keep)], B[keep], share * np.asarray(K)[:, keep]
    if m <= 0:
        return float(np.max(np.abs(np.linalg.eigvals(Ar + Br @ Kr))))
    M = np.zeros((n + nu * m, n + nu * m))
    M[:n, :n] = Ar
    M[:n, n + nu * (m - 1):] = Br        # the oldest command in flight acts now
    M[n:n + nu, :n] = Kr                 # the newest one is computed from the state
    for j in range(1, m):                # the others move one tick down the pipeline
        M[n + nu * j:n + nu * (j + 1), n + nu * (j - 1):n + nu * j] = np.eye(nu)
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def delayed_gain_share(A: NDArray, B: NDArray, K: NDArray, m: int) -> float:
    """Share of the gain ``K`` to apply behind ``m`` ticks of actuation delay (see the module
    docstring); ``A``, ``B`` the model discretised at the low-level step."""
    if m <= 0:
        return 1.0
    rho = np.array([delayed_radius(A, B, K, m, a) for a in GAIN_GRID])
    best = float(rho.min())
    if best >= 1.0:
        return float(GAIN_GRID[int(np.argmin(rho))])
    ok = np.flatnonzero(1.0 - rho >= 0.5 * (1.0 - best))
    return float(GAIN_GRID[ok[-1]])


def reaction_time(delay: float, K_delta: float) -> float:
    """Reaction time (s) of a controller late by ``delay`` (t_a + the computation-time bound):
    the delay plus the steering servo's time constant ``1 / K_delta``, the time before a
    correction computed from a new measurement starts to turn the wheels."""
    return float(delay) + (1.0 / K_delta if K_delta > 0 else 0.0)


def reaction_speed_scale(delay: float, K_delta: float, validated: float | None) -> float:
    """Factor (0, 1] on the speed reference for a controller late by ``delay`` (s: t_a + the
    computation-time bound).

    Between a deviation's onset and the first correction that acts the car drives on the
    commands already issued for the reaction time ``T`` (:func:`reaction_time`). A surprise in
    the lateral acceleration, a share ``ε`` of the acceleration ``a ∝ v² κ`` in use (the
    model's error grows with the friction share), has built a lateral velocity error
    ``ε a T`` by the time the correction starts; the excursion the correction then needs, and
    the phase the delayed loop loses on it, grow with that error. Keeping it at most what was
    validated, ``a T ≤ a_v T_v``, with the whole reference scaled by ``k`` (``a ∝ k²``, the
    braking zones alike), gives ``k = √(T_v / T)``, ``T_v`` (``validated``,
    ``PlanAConfig.reaction_time``) the largest reaction time at which the unscaled reference
    was measured clean. ``T ≤ T_v`` gives 1 (the paper's delays: T ≈ 0.24 s, nothing
    changes); ``validated`` None: 1. Why the speed and not only the friction shares:
    ``docs/tuning.md``, "Delay margins".
    """
    if validated is None:
        return 1.0
    T = reaction_time(delay, K_delta)
    if not (math.isfinite(T) and T > validated):
        return 1.0
    return float(math.sqrt(validated / T))
