"""From a measured plant state to the controller's :class:`Observation`.

The measured state is in the ``PlantState`` layout (X, Y, PSI, VX, VY, R, DELTA): world frame
(m, rad), body-frame velocities (m/s, rad/s), steering angle (rad). The observation adds its
Frenet pose on the controller's reference line (``s``, ``e1`` + left, ``e2`` = psi − psi_ref
wrapped to (−π, π]) and the opponents in that frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from dartmpc.angles import wrap_angle
from dartmpc.control.base import Observation, OpponentObs
from dartmpc.errors import ConfigError


class Observer:
    """Builds :class:`Observation` s: measured state (+ noise) and reference-Frenet pose.

    ``opponents``: objects with ``pose(t) -> (x, y, psi, v)`` and ``spec.length/width``
    (the simulator's :class:`~dartmpc.sim.opponents.Opponent`), observed at every call
    unless the call names its own; ``noise``: 7 standard deviations of additive Gaussian
    noise (PlantState units) drawn from ``rng``; ``unmeasured``: PlantState components not
    measured (NaN in every observation; ``(6,)``: no steering-angle sensor); ``perturb``:
    ``perturb(t, measured) -> measured``, applied last (fault injection,
    :meth:`dartmpc.sim.faults.FaultInjector.measure`).
    """

    def __init__(
        self,
        reference,
        opponents: Sequence = (),
        noise: Sequence[float] | None = None,
        rng: np.random.Generator | None = None,
        unmeasured: Sequence[int] = (),
        perturb: Callable[[float, np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.reference = reference
        self.opponents = tuple(opponents)
        self.noise = None if noise is None or not any(noise) else np.asarray(noise, dtype=float)
        if self.noise is not None and rng is None:
            raise ConfigError("measurement noise needs an rng")
        self.rng = rng
        self.unmeasured = tuple(int(i) for i in unmeasured)
        self.perturb = perturb
        self._poses: dict[tuple[float, float, float], tuple[float, float, float]] = {}

    def _frenet(self, x: float, y: float, psi: float) -> tuple[float, float, float]:
        """``(s, e, psi - psi_ref(s))`` of a world pose; the poses of the last observation are
        kept: a cycle and the low-level tick at the same instant see the same car and the same
        opponents (without noise), and the projection is a function of the pose alone."""
        key = (float(x), float(y), float(psi))
        hit = self._poses.get(key)
        if hit is not None:
            return hit
        s, e = self.reference.to_frenet(np.array([[x, y]]))
        s, e = float(np.asarray(s).reshape(-1)[0]), float(np.asarray(e).reshape(-1)[0])
        out = (s, e, wrap_angle(psi - float(self.reference.heading(s))))
        if len(self._poses) >= 2 * (len(self.opponents) + 1):
            self._poses.clear()
        self._poses[key] = out
        return out

    def opponent(self, x: float, y: float, psi: float, v: float, length: float,
                 width: float) -> OpponentObs:
        """An opponent at world pose (x, y, psi) (m, m, rad), speed v (m/s) along its heading
        and box length × width (m), in the reference Frenet frame."""
        so, eo, dpsi = self._frenet(x, y, psi)
        return OpponentObs(so, eo, v * math.cos(dpsi), v * math.sin(dpsi), length, width)

    def observe(self, t: float, state: np.ndarray, opponents: Iterable | None = None
                ) -> Observation:
        """Observation of the plant ``state`` at time ``t`` (s).

        ``opponents`` (None: the observer's own, at ``t``): :class:`OpponentObs` (already in
        the reference frame) or world-frame tuples ``(x, y, psi, v, length, width)``.
        """
        meas = np.array(state, dtype=float)
        if self.noise is not None:
            meas = meas + self.noise * self.rng.standard_normal(7)
        for i in self.unmeasured:
            meas[i] = math.nan
        if self.perturb is not None:
            meas = self.perturb(t, meas)
        s, e1, e2 = self._frenet(meas[0], meas[1], meas[2])
        if opponents is None:
            opps = [self.opponent(*opp.pose(t), opp.spec.length, opp.spec.width)
                    for opp in self.opponents]
        else:
            opps = [o if isinstance(o, OpponentObs) else self.opponent(*map(float, o))
                    for o in opponents]
        return Observation(t=t, state=meas, s=s, e1=e1, e2=e2, opponents=tuple(opps))
