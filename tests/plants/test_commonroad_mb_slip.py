"""The MB adapter's ABS and traction control (dartmpc.plants.commonroad.WheelSlipControl):
with it no wheel locks under full braking or spins under full throttle; the raw model
(``slip_control=0``) does both."""

import numpy as np
import pytest

pytest.importorskip("vehiclemodels")

from dartmpc.errors import ConfigError
from dartmpc.plants import make_plant, parse_plant
from dartmpc.plants.commonroad import WheelSlipControl, peak_slip
from dartmpc.vehicle import initial_state


def _worst_slip(spec: str, v0: float, pedal: float) -> tuple[float, float]:
    """Largest |longitudinal slip| of any wheel (ground speed > 1 m/s) over 1.5 s of straight
    driving at ``pedal`` from ``v0`` m/s, and the final speed."""
    plant = make_plant(spec, None)
    watch = WheelSlipControl(plant.p)
    x, worst = plant.reset(initial_state(v=v0)), 0.0
    for _ in range(75):
        x = plant.advance(x, (0.0, pedal), 0.02)
        assert np.isfinite(x).all()
        full = plant._full   # the model's own state (wheel speeds at 23..26)
        for i, u in enumerate(watch.ground_speeds(full)):
            if u > 1.0:
                worst = max(worst, abs(1.0 - plant.p.R_w * full[23 + i] / u))
    return worst, float(x[3])


def test_peak_slip_of_the_bmw_tyre_is_where_the_magic_formula_peaks():
    plant = make_plant("commonroad-mb", None)
    k = peak_slip(plant.p.tire)
    assert 0.1 < k < 0.2
    from vehiclemodels.utils.tire_model import formula_longitudinal

    f = [abs(formula_longitudinal(s, 0.0, 4000.0, plant.p.tire)) for s in (0.5 * k, k, 2 * k)]
    assert f[1] > f[0] and f[1] > f[2]


def test_abs_keeps_the_wheels_rolling_under_full_braking_the_raw_model_locks_them():
    hi = WheelSlipControl(make_plant("commonroad-mb", None).p).hi
    with_abs, v_abs = _worst_slip("commonroad-mb", 25.0, -1.0)
    raw, v_raw = _worst_slip("commonroad-mb:2,slip_control=0", 25.0, -1.0)
    assert with_abs <= hi and raw > 0.95           # locked: slip 1
    assert v_abs <= v_raw + 0.5                    # and ABS brakes no worse


def test_traction_control_stops_wheel_spin_under_full_throttle():
    hi = WheelSlipControl(make_plant("commonroad-mb", None).p).hi
    with_tc, v_tc = _worst_slip("commonroad-mb", 3.0, 1.0)
    raw, v_raw = _worst_slip("commonroad-mb:2,slip_control=0", 3.0, 1.0)
    assert with_tc <= hi and raw > 10.0            # the rear wheels spin up
    assert v_tc > v_raw


def test_slip_control_option_grammar():
    assert parse_plant("commonroad-mb:2,slip_control=0").text == "commonroad-mb:2,slip_control=0"
    assert parse_plant("commonroad-mb:2,slip_control=1").text == "commonroad-mb:2"
    assert make_plant("commonroad-mb:1,slip_control=0", None).name == "commonroad-mb:1,slip_control=0"
    for bad in ("commonroad-st:2,slip_control=0", "commonroad-mb:2,slip_control=yes"):
        with pytest.raises(ConfigError):
            parse_plant(bad)
