"""dartmpc.vehicle — the plant (real car), its parameters and identification experiments."""

from dartmpc.vehicle.identify import (
    IdentifiedParams,
    identify_all,
    identify_lateral,
    identify_pedal,
    identify_steering,
    steady_cornering,
)
from dartmpc.vehicle.params import PASSENGER_CAR, PRESETS, RACE_CAR, VehicleParams, get_vehicle
from dartmpc.vehicle.plant import Plant, PlantState, ProcessNoise, initial_state

__all__ = [
    "PASSENGER_CAR",
    "PRESETS",
    "RACE_CAR",
    "IdentifiedParams",
    "Plant",
    "PlantState",
    "ProcessNoise",
    "VehicleParams",
    "get_vehicle",
    "identify_all",
    "identify_lateral",
    "identify_pedal",
    "identify_steering",
    "initial_state",
    "steady_cornering",
]
