"""Actuation logs and ``dartmpc identify-delay``: the documented columns, bad files exit 2."""

from __future__ import annotations

import numpy as np
import pytest
from fakes import simulate_steering_log, steering_command

from dartmpc.actuation import identify_log, load_actuation_log
from dartmpc.errors import TraceError


def write_log(path, log, *, angle: bool = True, header: str | None = None) -> None:
    cols = header or ("time,delta_cmd,delta_meas,r,vx" if angle else "time,delta_cmd,r,vx")
    rows = [cols]
    for i in range(log.time.size):
        vals = [log.time[i], log.delta_cmd[i]] + ([log.delta_meas[i]] if angle else []) \
            + [log.r[i], log.vx[i]]
        rows.append(",".join(f"{v:.9g}" for v in vals))
    path.write_text("\n".join(rows) + "\n")


@pytest.fixture(scope="module")
def sim_log():
    return simulate_steering_log(steering_command(8.0, seed=4), 0.07, 14.0)


def test_offline_identification_recovers_the_log(tmp_path, sim_log):
    p = tmp_path / "log.csv"
    write_log(p, sim_log, header="time,delta_cmd,delta_actual,r,vx")   # trajectory.csv names
    log = load_actuation_log(p)
    assert log.tick == pytest.approx(0.01) and log.has_angle
    res = identify_log(log, "lag-fit", {"rate_max": 1.2})["lag-fit"]
    assert res["status"] == "valid"
    assert abs(res["t_a_s"] - 0.07) <= 0.01 and res["t_a_bound_s"] >= 0.07
    assert abs(res["K_delta_1ps"] / 14.0 - 1) <= 0.1


def test_cli_json(cli, tmp_path, sim_log):
    p = tmp_path / "log.csv"
    write_log(p, sim_log)
    r = cli("identify-delay", str(p), "--json", "--plot", str(tmp_path / "est.png"))
    assert r.code == 0, r.stderr
    obj = r.json()
    assert obj["signal"] == "angle" and obj["n"] == sim_log.time.size
    assert set(obj["methods"]) == {"lag-fit", "xcorr"}
    assert abs(obj["methods"]["lag-fit"]["t_a_s"] - 0.07) <= 0.01
    assert (tmp_path / "est.png").stat().st_size > 0


YAW = {"vehicle": "race-car"}


def _write_pedal_log(path, log, pedal_cells) -> None:
    rows = ["time,delta_cmd,r,vx,pedal"]
    for i in range(log.time.size):
        vals = ",".join(f"{v:.9g}" for v in (log.time[i], log.delta_cmd[i], log.r[i],
                                               log.vx[i]))
        rows.append(f"{vals},{pedal_cells[i]}")
    path.write_text("\n".join(rows) + "\n")


def test_pedal_column_is_optional_and_read(tmp_path, sim_log):
    """A log without a ``pedal`` column (the logs before it) loads with no pedal and runs the
    yaw path on the static stiffnesses, as before; a ``pedal`` column is read (empty cells:
    not known, NaN) and fed to the yaw model; a constant coasting pedal 0 is the static
    model, so the same estimates."""
    old = tmp_path / "old.csv"
    write_log(old, sim_log, angle=False)
    log = load_actuation_log(old)
    assert log.pedal is None and not log.has_angle
    before = identify_log(log, "lag-fit", YAW)["lag-fit"]
    assert before["status"] == "valid" and abs(before["t_a_s"] - 0.07) <= 0.015
    coast = tmp_path / "coast.csv"
    cells = ["0"] * sim_log.time.size
    cells[3] = ""
    _write_pedal_log(coast, sim_log, cells)
    with_pedal = load_actuation_log(coast)
    assert with_pedal.pedal is not None and np.isnan(with_pedal.pedal[3])
    assert np.all(with_pedal.pedal[4:] == 0.0)
    assert identify_log(with_pedal, "lag-fit", YAW)["lag-fit"] == before
    # a braking pedal changes the model, so the fit (the column is used, not only parsed)
    brake = tmp_path / "brake.csv"
    _write_pedal_log(brake, sim_log, ["-0.8"] * sim_log.time.size)
    assert identify_log(load_actuation_log(brake), "lag-fit", YAW)["lag-fit"] != before


def test_yaw_only_log_uses_the_proxy(cli, tmp_path, sim_log):
    p = tmp_path / "yaw.csv"
    write_log(p, sim_log, angle=False)
    r = cli("identify-delay", str(p), "--method", "lag-fit", "--json")
    assert r.code == 0, r.stderr
    assert r.json()["signal"] == "yaw"


@pytest.mark.parametrize("text, fragment", [
    (None, "no such file"),
    ("", "empty"),
    ("time,delta_cmd\n0,0\n", "delta_meas"),
    ("time,steer,delta_meas\n0,0,0\n", "no column 'delta_cmd'"),
    ("time,delta_cmd,delta_meas\n" + "".join(f"{i * 0.01},0,0\n" for i in range(5)), "at least"),
    ("time,delta_cmd,delta_meas\n" + "".join(f"{i * 0.01},x,0\n" for i in range(20)),
     "not a number"),
    ("time,delta_cmd,delta_meas\n" + "".join(f"{(i * i) * 0.01},0,0\n" for i in range(20)),
     "uniform"),
])
def test_bad_logs_exit_2_with_one_line(cli, tmp_path, text, fragment):
    p = tmp_path / "bad.csv"
    if text is not None:
        p.write_text(text)
    r = cli("identify-delay", str(p), "--json")
    assert r.code == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], r.stderr
    if text is not None:
        with pytest.raises(TraceError):
            load_actuation_log(p)


def test_unknown_method_exits_2(cli, tmp_path, sim_log):
    p = tmp_path / "log.csv"
    write_log(p, sim_log)
    r = cli("identify-delay", str(p), "--method", "nope")
    assert r.code == 2 and "unknown actuation estimator" in r.stderr


def test_no_excitation_log_reports_invalid(tmp_path):
    t = np.arange(800) * 0.01
    p = tmp_path / "flat.csv"
    p.write_text("time,delta_cmd,delta_meas\n" + "".join(f"{x},0.01,0.01\n" for x in t))
    res = identify_log(load_actuation_log(p))
    assert all(r["status"] == "invalid" and r["valid_fraction"] == 0 for r in res.values())
