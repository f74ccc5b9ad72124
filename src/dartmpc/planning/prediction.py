"""Opponent motion prediction in the Frenet frame (s, e) of the reference line.

Units: s, e in m, velocities in m/s, times in s (relative to the observation time). ``e`` is
positive to the left. On a closed track of length L the predicted ``s`` is wrapped to [0, L).

Predictors are pluggable: anything with ``name`` and ``predict(opponents, t_grid, *,
track_length)`` satisfies :class:`Predictor`; register a factory with
:func:`register_predictor` and build it by name with :func:`make_predictor`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dartmpc.errors import ConfigError

FloatArray = NDArray[np.float64]


class OpponentLike(Protocol):
    """An opponent observation: ``dartmpc.control.base.OpponentObs`` has exactly these fields."""

    s: float  # arc length of its centre on the reference line (m)
    e: float  # lateral offset of its centre, + left (m)
    vs: float  # longitudinal velocity ds/dt (m/s)
    ve: float  # lateral velocity de/dt (m/s)
    length: float  # footprint length (m)
    width: float  # footprint width (m)


@dataclass(frozen=True)
class Prediction:
    """Predicted opponent centres on a time grid (n opponents, T grid points)."""

    t: FloatArray  # (T,) times after the observation (s)
    s: FloatArray  # (n, T) arc length (m), wrapped to [0, L) on closed tracks
    e: FloatArray  # (n, T) lateral offset, + left (m)
    vs: FloatArray  # (n, T) ds/dt (m/s)
    ve: FloatArray  # (n, T) de/dt (m/s)
    length: FloatArray  # (n,) footprint length (m)
    width: FloatArray  # (n,) footprint width (m)
    track_length: float | None = None  # L of a closed track (None: open, no wrap)

    @property
    def n(self) -> int:
        """Number of predicted opponents."""
        return int(self.s.shape[0])


class Predictor(Protocol):
    """Predicts opponents' future Frenet states on a time grid."""

    name: str

    def predict(
        self,
        opponents: Sequence[OpponentLike],
        t_grid: ArrayLike,
        *,
        track_length: float | None = None,
    ) -> Prediction: ...


def wrap_s(s: ArrayLike, track_length: float | None) -> FloatArray:
    """``s`` modulo the track length (m) on a closed track; unchanged when it is None."""
    s = np.asarray(s, dtype=float)
    return s if track_length is None else np.mod(s, track_length)


def signed_gap(s_a: ArrayLike, s_b: ArrayLike, track_length: float | None) -> FloatArray:
    """Signed arc-length difference ``s_a - s_b`` (m); on a closed track the shortest one,
    wrapped to [-L/2, L/2)."""
    d = np.asarray(s_a, dtype=float) - np.asarray(s_b, dtype=float)
    if track_length is None:
        return d
    return np.mod(d + 0.5 * track_length, track_length) - 0.5 * track_length


def opponent_arrays(opponents: Sequence[OpponentLike]) -> tuple[FloatArray, ...]:
    """The observations' fields as six (n,) float64 arrays ``s, e, vs, ve, length, width``:
    Frenet frame of the reference line, ``s, e`` (m, ``e`` + left), ``vs, ve`` (m/s),
    footprint ``length, width`` (m); empty arrays for no opponent. ConfigError on a
    non-finite value."""
    fields = ("s", "e", "vs", "ve", "length", "width")
    if len(opponents) == 0:
        return tuple(np.zeros(0) for _ in fields)
    # one (6, n) array (each row contiguous): the same float64 values as one array per field
    out = np.array([[float(getattr(o, f)) for o in opponents] for f in fields])
    if not np.isfinite(out).all():
        raise ConfigError("opponent observation contains a non-finite value")
    return tuple(out)


def time_grid(t_grid: ArrayLike) -> FloatArray:
    """``t_grid`` as a flat float64 array of prediction times (s after the observation);
    ConfigError unless it is non-empty, finite, non-negative and ascending (ties allowed)."""
    t = np.asarray(t_grid, dtype=float).ravel()
    # (finite values: t[k+1] - t[k] < 0 exactly when t[k+1] < t[k]; the array methods
    # without numpy's function wrappers: twice a cycle of Plan A with opponents)
    if t.size == 0 or not np.isfinite(t).all() or (t[1:] < t[:-1]).any() or t[0] < 0:
        raise ConfigError("prediction time grid must be finite, non-negative and ascending")
    return t


def predict_constant_velocity(
    opponents: Sequence[OpponentLike],
    t_grid: ArrayLike,
    *,
    track_length: float | None = None,
) -> Prediction:
    """Constant longitudinal and lateral velocity: s(t) = s + vs t, e(t) = e + ve t.

    ``t_grid`` are times after the observation (s); ``track_length`` (m) wraps s on closed
    tracks."""
    t = time_grid(t_grid)
    s, e, vs, ve, length, width = opponent_arrays(opponents)
    s_t, e_t, vs_t, ve_t = constant_velocity_arrays(s, e, vs, ve, t, track_length)
    return Prediction(
        t=t, s=s_t, e=e_t, vs=vs_t, ve=ve_t,
        length=length, width=width, track_length=track_length,
    )


def constant_velocity_arrays(s: FloatArray, e: FloatArray, vs: FloatArray, ve: FloatArray,
                             t: FloatArray, track_length: float | None
                             ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`predict_constant_velocity`'s arithmetic on arrays: the observed ``s, e`` (m)
    and ``vs, ve`` (m/s), each (n,), at the times ``t`` (T,; s, unchecked, elementwise in
    time) → ``s(t)`` (wrapped by ``track_length``, m), ``e(t)``, ``vs(t)``, ``ve(t)`` (n, T)."""
    s_t = wrap_s(s[:, None] + vs[:, None] * t[None, :], track_length)
    e_t = e[:, None] + ve[:, None] * t[None, :]
    ones = np.ones_like(t)[None, :]
    return s_t, e_t, vs[:, None] * ones, ve[:, None] * ones


@dataclass(frozen=True)
class ConstantVelocityPredictor:
    """The paper's predictor: constant longitudinal and lateral velocity."""

    name: str = "constant-velocity"

    def predict(
        self,
        opponents: Sequence[OpponentLike],
        t_grid: ArrayLike,
        *,
        track_length: float | None = None,
    ) -> Prediction:
        return predict_constant_velocity(opponents, t_grid, track_length=track_length)


_REGISTRY: dict[str, Callable[..., Predictor]] = {"constant-velocity": ConstantVelocityPredictor}


def register_predictor(name: str, factory: Callable[..., Predictor]) -> None:
    """Make ``make_predictor(name, **kw)`` build ``factory(**kw)``."""
    _REGISTRY[name] = factory


def predictor_names() -> list[str]:
    """Names of the registered predictors."""
    return sorted(_REGISTRY)


def make_predictor(name: str = "constant-velocity", **kw: object) -> Predictor:
    """Build a registered predictor by name; unknown names raise ConfigError."""
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise ConfigError(
            f"unknown predictor {name!r} (known: {', '.join(predictor_names())})"
        ) from None
    return factory(**kw)
