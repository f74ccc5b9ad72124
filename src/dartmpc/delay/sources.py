"""Computation-delay sources: where the simulated controller's compute time t_c comes from.

A source's ``sample(measured_s, rng)`` returns the computation time (s) of this high-level
cycle, given the controller's real wall-clock ``measured_s`` (s) for its own work and the
run's random generator. Spec strings (:func:`parse_compute_delay`, CLI ``--compute-delay``):

==========================  ================================================================
``measured``                the real wall-clock ``measured_s``
``measured*K``              ``K * measured_s`` (K > 0: emulate slower / faster hardware)
``const:S``                 S seconds every cycle (S >= 0)
``normal:MEAN,STD``         normal draws truncated at 0 (rejection; MEAN >= 0, STD >= 0)
``paper``                   the fitted model of the paper's measured delays
                            (:data:`dartmpc.delay.paper_model.PAPER_MODEL`)
``trace:PATH[:COLUMN]``     replay a recorded trace (:func:`load_trace`), cycling at its end
==========================  ================================================================

Stateful sources (``paper``: the AR(1) state; ``trace``: the cursor) have ``reset()``; every
source has it so a simulator can call it unconditionally at the start of a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from dartmpc.delay.paper_model import PAPER_MODEL, PaperDelayModel
from dartmpc.delay.traces import load_trace
from dartmpc.errors import ConfigError, TraceError


@runtime_checkable
class ComputeDelaySource(Protocol):
    """Gives the computation time t_c (s) of each high-level cycle."""

    spec: str

    def sample(self, measured_s: float, rng: np.random.Generator) -> float:
        """t_c of this cycle (s), given the controller's measured wall-clock ``measured_s``."""
        ...

    def reset(self) -> None:
        """Back to the start (no-op for stateless sources)."""
        ...


@dataclass(frozen=True)
class MeasuredDelay:
    """t_c = ``scale`` * the measured wall-clock of the controller's work."""

    scale: float = 1.0
    spec: str = "measured"

    def sample(self, measured_s: float, rng: np.random.Generator) -> float:
        return self.scale * float(measured_s)

    def reset(self) -> None:
        """Stateless."""


@dataclass(frozen=True)
class ConstDelay:
    """t_c = ``value`` s every cycle."""

    value: float
    spec: str = "const"

    def sample(self, measured_s: float, rng: np.random.Generator) -> float:
        return self.value

    def reset(self) -> None:
        """Stateless."""


@dataclass(frozen=True)
class NormalDelay:
    """t_c ~ N(``mean``, ``std``^2) truncated to t_c >= 0 (by rejection), in s."""

    mean: float
    std: float
    spec: str = "normal"

    def sample(self, measured_s: float, rng: np.random.Generator) -> float:
        if self.std == 0.0:
            return self.mean
        while True:   # acceptance probability >= 1/2 because mean >= 0
            t = self.mean + self.std * rng.standard_normal()
            if t >= 0.0:
                return float(t)

    def reset(self) -> None:
        """Stateless."""


@dataclass
class PaperDelay:
    """The paper's measured racing delays: log-AR(1), 20 ms tick, clipped at 0.1 s.

    The first sample after construction / ``reset()`` starts in the stationary distribution.
    """

    model: PaperDelayModel = PAPER_MODEL
    spec: str = "paper"
    _y: float | None = field(default=None, repr=False)

    def sample(self, measured_s: float, rng: np.random.Generator) -> float:
        m = self.model
        eps = rng.standard_normal()
        if self._y is None:
            self._y = m.mu + m.sigma * eps
        else:
            self._y = m.mu + m.phi * (self._y - m.mu) + m.sigma * math.sqrt(1 - m.phi ** 2) * eps
        return float(m.observe(self._y))

    def reset(self) -> None:
        self._y = None


@dataclass
class TraceDelay:
    """Replays ``times`` (s) in order, starting over when exhausted."""

    times: np.ndarray
    spec: str = "trace"
    _i: int = field(default=0, repr=False)

    def sample(self, measured_s: float, rng: np.random.Generator) -> float:
        t = float(self.times[self._i % len(self.times)])
        self._i += 1
        return t

    def reset(self) -> None:
        self._i = 0


MAX_DELAY_S = 10.0
"""Largest computation time (s) a spec may name (``const:S``, the mean and std of
``normal``); the scale K of ``measured*K`` is at most 1000."""


def _number(spec: str, text: str, what: str, hi: float = MAX_DELAY_S) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"compute-delay {spec!r}: {what} {text!r} is not a number") from None
    if not math.isfinite(v) or v < 0:
        raise ConfigError(f"compute-delay {spec!r}: {what} must be finite and >= 0, got {text}")
    if v > hi:
        raise ConfigError(f"compute-delay {spec!r}: {what} must be <= {hi:g}, got {text}")
    return v


def parse_compute_delay(spec: str) -> ComputeDelaySource:
    """Build the source named by ``spec`` (see the module docstring for the grammar).

    Raises :class:`ConfigError` for a malformed spec or invalid number and
    :class:`TraceError` for a missing or malformed trace file.
    """
    if not isinstance(spec, str):
        raise ConfigError(f"compute-delay spec must be a string, got {spec!r}")
    s = spec.strip()
    known = "measured, measured*K, const:S, normal:MEAN,STD, paper, trace:PATH[:COLUMN]"
    if s == "measured":
        return MeasuredDelay(1.0, spec=s)
    if s.startswith("measured*"):
        k = _number(s, s[len("measured*"):], "scale K", hi=1000.0)
        if k == 0:
            raise ConfigError(f"compute-delay {s!r}: scale K must be > 0")
        return MeasuredDelay(k, spec=s)
    if s == "paper":
        return PaperDelay(spec=s)
    kind, sep, arg = s.partition(":")
    if sep and kind == "const":
        return ConstDelay(_number(s, arg, "value S"), spec=s)
    if sep and kind == "normal":
        parts = arg.split(",")
        if len(parts) != 2:
            raise ConfigError(f"compute-delay {s!r}: expected normal:MEAN,STD")
        return NormalDelay(_number(s, parts[0], "MEAN"), _number(s, parts[1], "STD"), spec=s)
    if sep and kind == "trace":
        if not arg:
            raise ConfigError(f"compute-delay {s!r}: expected trace:PATH[:COLUMN]")
        path, column = arg, None
        head, _, tail = arg.rpartition(":")
        if head and tail.isdigit() and not Path(arg).exists():
            path, column = head, int(tail)
        times = load_trace(path, column)
        if times.size == 0:
            raise TraceError(f"trace {path}: no values")
        return TraceDelay(times, spec=s)
    raise ConfigError(f"unknown compute-delay spec {spec!r} (expected one of: {known})")
