"""The plant protocol: what the simulator and the calibration manoeuvres may call on a car.

A plant is the real car or a model standing in for it (``--plant``). Only the simulator
(:mod:`dartmpc.sim.simulator`) and the calibration (:mod:`dartmpc.calibration`) touch it, and
only through this protocol; controllers never see it.

State layout (7 floats, :class:`dartmpc.vehicle.plant.PlantState`, SI units):
    X, Y    CoG position in the world frame, m
    PSI     heading, counter-clockwise from world +x, rad (not wrapped)
    VX, VY  body-frame velocity of the CoG (x forward, y left), m/s
    R       yaw rate, rad/s
    DELTA   actual road-wheel steering angle, rad
Inputs ``u = (delta_cmd, pedal)``: the steering command (rad, road wheels; the plant's servo
follows it) and the pedal in [-1, 1] (> 0 drive as a share of the available drive force,
< 0 brake as a share of the maximum brake force); the plant clips both to its limits. The
pedal has no reverse gear: a braked car stops and stays stopped.

Hidden state: a plant may carry more state than the 7 floats (wheel speeds, suspension). It
keeps it itself: :meth:`Plant.advance` continues the hidden state when it is given the state it
last returned (or the one :meth:`Plant.reset` returned), and re-initialises it from the 7
floats (:meth:`Plant.reset`) for any other state. A plant whose integration fails returns a
non-finite state (never raises); the simulator then stops with ``stop_reason``
``"non-finite state"``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from numpy.typing import NDArray


@runtime_checkable
class Plant(Protocol):
    """A car the simulator can drive (module docstring: state layout, inputs, hidden state).

    Attributes:
        name: the plant spec it was built from (``dartmpc``, ``commonroad-std:2``, ...).
        dt: nominal integration step, s.
        delta_max: steering command limit, rad (the low-level loop clips to it).
    """

    name: str
    dt: float
    delta_max: float

    def reset(self, state: NDArray) -> NDArray:
        """Put the car in ``state`` (7 floats); hidden states start consistent with it (free
        rolling wheels, suspension at rest). Returns the state to pass to :meth:`advance`."""
        ...

    def advance(self, state: NDArray, u: tuple[float, float], duration: float) -> NDArray:
        """The state ``duration`` s (>= 0, exact) later under the constant command ``u``."""
        ...

    def signals(self) -> dict[str, float]:
        """Extra signals of the last returned state to log (hidden states; may be empty)."""
        ...
