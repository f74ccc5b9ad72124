"""Calibration as data: made on the plant through the protocol, stored, read back, from logs."""

import ast
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import dartmpc
from dartmpc.calibration import (
    calibrate_from_log,
    calibration_for,
    default_models,
    load_calibration,
)
from dartmpc.errors import ConfigError
from dartmpc.vehicle import RACE_CAR, get_vehicle

FORBIDDEN = ("dartmpc.vehicle.plant", "dartmpc.vehicle.identify", "dartmpc.plants",
             "dartmpc.calibration", "vehiclemodels")


def test_no_controller_module_imports_the_plant_or_its_identification():
    root = Path(dartmpc.__file__).parent / "control"
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for name in names:
                assert not name.startswith(FORBIDDEN), f"{path.name} imports {name}"
                assert name not in ("dartmpc.vehicle.Plant", "dartmpc.vehicle.identify_all"), \
                    f"{path.name} imports {name}"


@pytest.fixture(scope="module")
def race_cal():
    return calibration_for(RACE_CAR)


def test_calibration_round_trips_through_yaml(race_cal, tmp_path):
    for params, dt in default_models(race_cal):
        race_cal.disturbance_for(params, dt)
    f = race_cal.save(tmp_path / "c.yaml")
    back = load_calibration(f)
    assert back.identified == race_cal.identified and back.vehicle == RACE_CAR
    assert back.plant == "dartmpc" and back.provenance["source"] == "plant"
    assert back["brake_stable_speed"] == RACE_CAR.v_max and back["brake_stable_pedal"] == 0.2
    for params, dt in default_models(back):
        np.testing.assert_array_equal(back.disturbance_for(params, dt),
                                      race_cal.disturbance_for(params, dt))
    # the identified model recovers the plant's known values
    assert back["K_delta"] == pytest.approx(RACE_CAR.K_delta, rel=1e-3)
    assert back["delta_rate_max"] == RACE_CAR.delta_rate_max
    assert back["Cf"] == pytest.approx(RACE_CAR.Cf, rel=0.02)
    # a model variant the file lacks cannot be made without the plant
    linear = replace(default_models(back)[0][0], Fyf_max=None, Fyr_max=None, shape_f=None,
                     shape_r=None, h_cg=None, drive_front_share=None, brake_front_share=None)
    with pytest.raises(ConfigError, match="no disturbance set"):
        back.disturbance_for(linear, 0.05)


@pytest.mark.parametrize(("text", "match"), [
    ("format: other\n", "not a dartmpc-calibration-1"),
    ("format: dartmpc-calibration-1\nvehicle: {base: race-car}\nidentified: {K_delta: 1}\n",
     "lacks identified value"),
    ("format: dartmpc-calibration-1\nvehicle: {base: race-car}\nidentified: {}\nextra: 1\n",
     "unknown key"),
])
def test_bad_calibration_files_are_one_line_errors(tmp_path, text, match):
    f = tmp_path / "c.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_calibration(f)


def test_cli_run_with_a_missing_calibration_exits_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "dartmpc.cli", "run", "lap", "--calibration",
                           str(tmp_path / "none.yaml"), "--json"], check=False,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "no such file" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_steering_identification_on_a_commonroad_plant_recovers_servo_and_rate():
    pytest.importorskip("vehiclemodels")
    from dartmpc.plants import make_plant
    from dartmpc.vehicle.identify import identify_steering, identify_steering_rate

    sedan = get_vehicle("sedan")
    for spec, rate in (("commonroad-st", 0.4), ("commonroad-st:2,steer_rate=0.8", 0.8)):
        car = make_plant(spec, sedan)
        r = identify_steering_rate(sedan, plant=car)
        assert r["rate_radps"] == pytest.approx(rate, rel=1e-3)
        k = identify_steering(sedan, plant=car, rate=r["rate_radps"], step_rad=0.01)
        assert k["K_delta_1ps"] == pytest.approx(20.0, rel=0.05)


def test_calibration_from_a_log_of_a_known_plant_recovers_it(tmp_path):
    from dartmpc.sim.run import run_scenario

    run_scenario("lap", {"track": "dart-short", "controller": "pure-pursuit",
                         "compute_delay": "const:0", "actuation_delay": 0.0},
                 out_dir=tmp_path, progress=False)
    cal = calibrate_from_log(tmp_path / "trajectory.csv", RACE_CAR, holdout=0.3)
    assert cal["K_delta"] == pytest.approx(RACE_CAR.K_delta, rel=0.05)
    assert cal["delta_rate_max"] == RACE_CAR.delta_rate_max
    assert cal["Cf"] == pytest.approx(RACE_CAR.Cf, rel=0.15)
    assert cal["Cr"] == pytest.approx(RACE_CAR.Cr, rel=0.15)
    cov = cal.provenance["heldout_coverage"]
    assert cov["servo/combined@0.05"] >= 0.99, cov   # the calibrated model (mode full)
    assert cov["K100/combined@0.05"] >= 0.95, cov    # the lag-free one (heavier tails)
    back = load_calibration(cal.save(tmp_path / "log.yaml"))
    assert back.plant == "log:trajectory.csv"
    for params, dt in default_models(back):
        assert back.disturbance_for(params, dt).shape == (8, 7)


def test_log_without_the_columns_is_an_error(tmp_path):
    f = tmp_path / "log.csv"
    f.write_text("time,x\n" + "\n".join(f"{i * 0.01},0" for i in range(300)) + "\n")
    with pytest.raises(ConfigError, match="missing column 'y'"):
        calibrate_from_log(f, RACE_CAR)


def test_brake_stability_on_the_dartmpc_plant_and_on_commonroad():
    """The dartmpc race car brakes with its yaw mode damped up to its top speed; CommonRoad's
    drift model (STD) of the BMW 320i turns yaw-unstable under braking at 0.2 from above
    40 m/s (a steering pulse while braking from 42.5 m/s: the yaw rate grows)."""
    from dartmpc.vehicle.identify import identify_brake_stability

    race = identify_brake_stability(RACE_CAR)
    assert race["brake_stable_speed"] == RACE_CAR.v_max and max(race["ratios"]) < 0.1
    pytest.importorskip("vehiclemodels")
    from dartmpc.plants import make_plant

    sedan = get_vehicle("sedan")
    std = identify_brake_stability(sedan, plant=make_plant("commonroad-std", sedan))
    assert 35.0 <= std["brake_stable_speed"] <= 45.0 < sedan.v_max
    assert std["ratios"][-1] > 1.0 and std["pedal"] == 0.2


def test_code_hash_follows_every_module_the_calibration_imports(tmp_path, monkeypatch):
    """The cache key covers the modules' own imports (module level, inside functions, relative,
    ``from package import submodule``), so an edit two imports away gives a new key."""
    import importlib

    from dartmpc.calibration.calibration import code_hash, module_closure

    pkg = tmp_path / "calpkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import os\n\ndef f():\n    from .sub import b\n    return b\n")
    (pkg / "sub" / "b.py").write_text("from calpkg.sub.c import X\n")
    (pkg / "sub" / "c.py").write_text("X = 1\n")
    (pkg / "unused.py").write_text("Y = 2\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    assert module_closure(("calpkg.a",)) == ["calpkg.a", "calpkg.sub", "calpkg.sub.b",
                                             "calpkg.sub.c"]
    before = code_hash(("calpkg.a",))
    (pkg / "unused.py").write_text("Y = 3\n")
    assert code_hash(("calpkg.a",)) == before
    (pkg / "sub" / "c.py").write_text("X = 2\n")
    assert code_hash(("calpkg.a",)) != before


def test_calibration_key_covers_the_controller_model_declaration():
    from dartmpc.calibration.calibration import module_closure
    from dartmpc.calibration.onplant import CODE_MODULES

    closure = module_closure(CODE_MODULES)
    assert {"dartmpc.control.model.declaration", "dartmpc.vehicle.tyre"} <= set(closure)
