"""CLI commands identify-steering and identify-pedal."""

import pytest


@pytest.mark.parametrize("vehicle,k", [("race-car", 11.0), ("passenger-car", 30.0)])
def test_identify_steering_json(cli, vehicle, k, tmp_path):
    png = tmp_path / "step.png"
    res = cli("identify-steering", "--vehicle", vehicle, "--json", "--plot", png)
    assert res.code == 0, res.stderr
    out = res.json()
    assert {"vehicle", "K_delta_1ps", "preset_K_delta_1ps", "rel_error", "rmse_rad"} <= set(out)
    assert out["vehicle"] == vehicle and out["preset_K_delta_1ps"] == k
    assert abs(out["rel_error"]) < 0.05
    assert png.stat().st_size > 1000


def test_identify_pedal_json(cli, tmp_path):
    png = tmp_path / "pedal.png"
    res = cli("identify-pedal", "--vehicle", "passenger-car", "--json", "--plot", png)
    assert res.code == 0, res.stderr
    out = res.json()
    assert {"vehicle", "K_p", "K_f", "c_drag", "r2"} <= set(out)
    assert out["K_p"] > 0 and png.stat().st_size > 1000


@pytest.mark.parametrize("cmd", ["identify-steering", "identify-pedal"])
def test_unknown_vehicle_exits_2(cli, cmd):
    res = cli(cmd, "--vehicle", "bus", "--json")
    assert res.code == 2
    assert res.stdout == ""
    assert "bus" in res.stderr and len(res.stderr.strip().splitlines()) == 1
