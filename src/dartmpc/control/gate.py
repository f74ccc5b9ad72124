"""Position gate: a measured position that jumps further than the car can move is an outlier.

A localisation jump (a GNSS or map-matching fix that snaps metres aside) leaves the measured
heading, velocities and yaw rate as they were; only ``(x, y)`` is wrong. Fed to the tube
feedback it asks for full steering towards a line the car never left. :class:`PositionGate`
dead-reckons the position from the last trusted one with the measured velocities
(world frame, trapezoidal over the interval) and compares each measurement with it:

- accepted (the innovation within ``base_m + 0.5 a_max dt²``: the measurement's own scatter
  plus the farthest a car accelerating at ``a_max`` m/s² strays from a constant-velocity
  prediction in ``dt`` s): the measurement is used and becomes the trusted position;
- rejected: the dead-reckoned position is used instead (counted in ``rejected``), for at most
  ``max_coast_s`` s of coasting in a row; after that the measurement is believed again
  (``relocalised``: a persistent offset is a correction of the map, not an outlier) and the
  controller's ladder judges the new state (outside the tube: it brakes).

A frozen measurement (the stream repeating itself: a dropout) is passed through untouched and
does not move the trusted position; a time going backwards or a non-finite sample restarts the
gate. Positions in m (world frame), times in s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from dartmpc.errors import ConfigError


class PositionGate:
    """Outlier gate on the measured position (module docstring).

    Args:
        base_m: innovation (m) always accepted.
        a_max: acceleration (m/s²) the prediction's error may grow with (the tyres' grip).
        max_coast_s: longest run of rejected measurements (s) before the measurement is
            believed again.
    """

    def __init__(self, *, base_m: float = 0.5, a_max: float = 15.0,
                 max_coast_s: float = 2.0) -> None:
        for key, v in (("base_m", base_m), ("a_max", a_max), ("max_coast_s", max_coast_s)):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"position gate: {key}={v!r} must be finite and > 0")
        self.base_m, self.a_max, self.max_coast_s = float(base_m), float(a_max), float(max_coast_s)
        self.rejected = self.relocalised = 0
        self.reset()

    def reset(self) -> None:
        """Forget the trusted position (the counters stay: they are the run's)."""
        self._t: float | None = None
        self._trusted: tuple[float, ...] | None = None   # (x, y, psi, vx, vy) of the last output
        self._raw: list[float] | None = None   # the last raw measurement
        self._out: NDArray | None = None       # the last gated state
        self._coast_from: float | None = None

    def __call__(self, t: float, state: NDArray) -> NDArray:
        """The state (PlantState layout, a copy where changed) to use for the measurement
        ``state`` taken at ``t`` (s). Plain floats per measurement (a numpy call on five
        numbers costs more than the arithmetic)."""
        st = np.asarray(state, dtype=float)
        vals = st.reshape(-1).tolist()
        if len(vals) < 5 or not (math.isfinite(t) and all(map(math.isfinite, vals[:5]))):
            self.reset()
            return state
        raw = self._raw
        if (self._t is not None and raw is not None and len(raw) == len(vals)
                and all(a == b for a, b in zip(vals, raw))):
            return self._out if t == self._t else state   # same sample, or a frozen stream
        if self._t is None or t < self._t or self._trusted is None:
            return self._accept(t, st, vals)
        dt = t - self._t
        x0, y0, psi0, vx0, vy0 = self._trusted
        psi1, vx1, vy1 = vals[2], vals[3], vals[4]
        c0, s0, c1, s1 = math.cos(psi0), math.sin(psi0), math.cos(psi1), math.sin(psi1)
        px = x0 + 0.5 * dt * ((c0 * vx0 - s0 * vy0) + (c1 * vx1 - s1 * vy1))
        py = y0 + 0.5 * dt * ((s0 * vx0 + c0 * vy0) + (s1 * vx1 + c1 * vy1))
        gate = self.base_m + 0.5 * self.a_max * dt * dt
        if math.hypot(vals[0] - px, vals[1] - py) <= gate:
            return self._accept(t, st, vals)
        if self._coast_from is None:
            self._coast_from = self._t
        if t - self._coast_from > self.max_coast_s:
            self.relocalised += 1
            return self._accept(t, st, vals)
        self.rejected += 1
        out = st.copy()
        out[0], out[1] = px, py
        self._t, self._raw, self._out = t, vals, out
        self._trusted = (px, py, vals[2], vals[3], vals[4])
        return out

    def _accept(self, t: float, st: NDArray, vals: list[float]) -> NDArray:
        self._t, self._raw, self._out = t, vals, st
        self._trusted = tuple(vals[:5])
        self._coast_from = None
        return st

    def counters(self) -> dict[str, int]:
        """``rejected`` measurements (dead-reckoned instead) and ``relocalised`` (believed
        again after ``max_coast_s`` of coasting)."""
        return {"rejected": self.rejected, "relocalised": self.relocalised}
