"""Spec sheets from presets and strict YAML files (dartmpc.vehicle.spec)."""

import subprocess
import sys

import pytest

from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import F1TENTH, PASSENGER_CAR, get_vehicle, preset_names
from dartmpc.vehicle.spec import load_vehicle, parse_vehicle, vehicle_to_yaml


def test_file_on_a_base_preset_overrides_only_what_it_names(tmp_path):
    f = tmp_path / "my-car.yaml"
    f.write_text("base: passenger-car\nm: 1620\ndriven_axle: rear\nbrake_front_share: 0.62\n")
    car = load_vehicle(str(f))
    assert car.name == "my-car" and car.m == 1620.0
    assert car.drive_front_share == 0.0 and car.brake_front_share == 0.62
    assert car.lf == PASSENGER_CAR.lf and car.mu == PASSENGER_CAR.mu


def test_full_spec_round_trips(tmp_path):
    f = tmp_path / "full.yaml"
    f.write_text(vehicle_to_yaml(F1TENTH))
    assert load_vehicle(f) == F1TENTH


@pytest.mark.parametrize(("text", "match"), [
    ("base: race-car\nwheels: 4\n", "unknown key 'wheels'"),
    ("base: race-car\nm: heavy\n", "'m' must be a number"),
    ("base: race-car\nm: true\n", "'m' must be a number"),
    ("base: race-car\nm: -3\n", "m must be > 0"),
    ("base: race-car\ndriven_axle: middle\n", "driven_axle"),
    ("base: race-car\ndriven_axle: rear\ndrive_front_share: 0.2\n", "not both"),
    ("base: bus\n", "'base' must be a preset"),
    ("m: 1000\n", "missing key"),
    ("- 1\n- 2\n", "mapping"),
    ("base: [race-car\n", "invalid YAML"),
])
def test_bad_files_are_one_line_config_errors(tmp_path, text, match):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match) as exc:
        load_vehicle(str(f))
    assert "\n" not in str(exc.value)


def test_unknown_name_and_missing_file():
    with pytest.raises(ConfigError, match="unknown vehicle"):
        load_vehicle("bus")
    with pytest.raises(ConfigError, match="no such file"):
        load_vehicle("nowhere/car.yaml")


def test_cli_rejects_a_bad_vehicle_file_with_exit_2_and_one_line(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("base: race-car\nwheels: 4\n")
    proc = subprocess.run([sys.executable, "-m", "dartmpc.cli", "run", "lap", "--vehicle", str(f),
                           "--json"], check=False, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert "unknown key 'wheels'" in proc.stderr and "Traceback" not in proc.stderr


def test_f1tenth_preset_carries_the_published_parameters():
    p = get_vehicle("f1tenth")
    assert (p.m, p.lf, p.lr, p.Iz, p.mu) == (3.74, 0.15875, 0.17145, 0.04712, 1.0489)
    assert (p.delta_max, p.delta_rate_max) == (0.4189, 3.2)
    # the gym's linear cornering stiffness per unit load and friction: C_S = B C
    assert p.B * p.C == pytest.approx(4.718) and p.B_r * p.C == pytest.approx(5.4562)


def test_sedan_is_read_from_commonroad_parameter_set_2():
    pytest.importorskip("vehiclemodels")
    from vehiclemodels.vehicle_parameters import setup_vehicle_parameters

    cr = setup_vehicle_parameters(vehicle_id=2)
    car = get_vehicle("sedan")
    assert "sedan" in preset_names()
    assert (car.m, car.lf, car.lr, car.Iz) == (cr.m, cr.a, cr.b, cr.I_z)
    assert (car.length, car.width, car.delta_rate_max) == (cr.l, cr.w, cr.steering.v_max)
    assert car.drive_front_share == cr.T_se == 0.0          # rear-wheel drive
    assert car.brake_front_share == cr.T_sb
    assert car.mu == cr.tire.p_dy1
    assert parse_vehicle({"base": "sedan", "delta_rate_max": 0.8}).delta_rate_max == 0.8
