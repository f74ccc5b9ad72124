"""Minimum-curvature racing line: geometry, bounds, comparison with TUM's published lines."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.errors import TrackError
from dartmpc.planning.raceline import (
    _corridor,
    compute_racing_line,
    curvature_cost,
    min_curvature_offsets,
    smooth_closed_centerline,
)
from dartmpc.track import Track, load_track


def _circle(radius: float, width: float) -> Track:
    phi = np.linspace(0.0, 2 * np.pi, 200, endpoint=False)
    xy = radius * np.column_stack([np.cos(phi), np.sin(phi)])
    return Track.from_centerline("circle", xy, width, width, closed=True)


def test_circle_gives_a_concentric_circle():
    # on a circle integral kappa^2 ds = 2 pi / R: the optimum is the concentric circle on the
    # outer bound (width 6 m - w_veh / 2 - margin = 4.5 m out), with kappa = 1 / (R + 4.5)
    line = compute_racing_line(_circle(100.0, 6.0))
    np.testing.assert_allclose(line.alpha, -4.5, atol=0.02)
    np.testing.assert_allclose(line.kappa, 1.0 / 104.5, rtol=5e-3)
    assert line.length == pytest.approx(2 * np.pi * 104.5, rel=5e-3)


@settings(max_examples=15, deadline=None)
@given(amp=st.floats(5.0, 40.0), lobes=st.integers(2, 5), width=st.floats(3.0, 8.0))
def test_optimiser_respects_bounds_and_lowers_cost(amp, lobes, width):
    phi = np.linspace(0.0, 2 * np.pi, 400, endpoint=False)
    r = 200.0 + amp * np.sin(lobes * phi)
    p, n = smooth_closed_centerline(np.column_stack([r * np.cos(phi), r * np.sin(phi)]), 3.0)
    lo, hi = np.full(len(p), -width), np.full(len(p), width)
    res = min_curvature_offsets(p, n, lo, hi)
    assert np.all(res.alpha >= lo - 1e-6) and np.all(res.alpha <= hi + 1e-6)
    centre = min_curvature_offsets(p, n, np.zeros(len(p)), np.zeros(len(p)))
    assert res.cost < centre.cost
    assert curvature_cost(p + res.alpha[:, None] * n) < curvature_cost(p)


@settings(max_examples=20, deadline=None)
@given(radius=st.floats(40.0, 200.0), width=st.floats(4.0, 10.0), clearance=st.floats(0.5, 2.0),
       seed=st.integers(0, 2**32 - 1))
def test_corridor_follows_each_points_own_normal(radius, width, clearance, seed):
    # reference points anywhere inside a ring road, normals tilted by up to 0.6 rad from the
    # centre line's (as in hairpins): each bound must put the point exactly `clearance` from
    # its boundary along its own normal (analytic ray-circle intersection)
    rng = np.random.default_rng(seed)
    track = _circle(radius, width)          # counter-clockwise: left = towards the centre
    phi = rng.uniform(0.0, 2 * np.pi, 50)
    rho = radius + rng.uniform(-0.5, 0.5, 50) * (width - clearance)
    p = rho[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
    tilt = phi + np.pi + rng.uniform(-0.6, 0.6, 50)
    n = np.column_stack([np.cos(tilt), np.sin(tilt)])
    lo, hi = _corridor(track, p, n, clearance)
    b = np.sum(p * n, axis=1)
    for bound, ring in ((hi, radius - width + clearance), (lo, radius + width - clearance)):
        expected = -b - np.sqrt(b**2 - rho**2 + ring**2)
        np.testing.assert_allclose(bound, expected, atol=2e-3)


def test_too_narrow_raises():
    with pytest.raises(TrackError, match="too narrow"):
        compute_racing_line(_circle(100.0, 1.0), w_veh=2.0, margin=0.5)


def _load(shared_data, name: str) -> Track:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_track(shared_data / "racetrack-database" / "tracks" / f"{name}.csv")


def _tum_names(shared_data) -> list[str]:
    names = sorted(p.stem for p in (shared_data / "racetrack-database" / "tracks").glob("*.csv"))
    assert len(names) == 25
    return names


def min_clearance(track: Track, xy: np.ndarray) -> float:
    """Smallest distance (m) of the points to a boundary, in the track's Frenet frame."""
    s_c, e = track.to_frenet(xy)
    return float(np.min(np.minimum(track.width_left(s_c) - e, track.width_right(s_c) + e)))


def compare_with_tum(shared_data, name: str) -> dict:
    """Our line at optimisation width 1.5 m (TUM's ~0.75 m edge clearance) against TUM's."""
    track = _load(shared_data, name)
    line = compute_racing_line(track, w_veh=1.5, margin=0.0)
    tum_xy = np.loadtxt(shared_data / "racetrack-database" / "racelines" / f"{name}.csv",
                        delimiter=",", comments="#")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tum = Track.from_centerline("tum", tum_xy, 10.0, 10.0, closed=True)
    _, d = tum.to_frenet(line.xy)
    return {
        "track": name,
        "median_dist_m": float(np.median(np.abs(d))),
        "p95_dist_m": float(np.percentile(np.abs(d), 95)),
        "cost_ratio": curvature_cost(line.xy) / curvature_cost(tum_xy),
        "min_clearance_m": min_clearance(track, line.xy),
    }


def _check(row: dict, max_ratio: float) -> None:
    print(row)
    assert row["min_clearance_m"] >= 0.75 - 0.01        # the asked 0.75 m, everywhere
    # TUM's published lines come closer than 0.75 m in places (Catalunya: 0.05 m outside)
    assert row["cost_ratio"] < max_ratio
    # the cost is nearly flat along smooth shifts (Shanghai: 3 m median), so only gross errors
    assert row["median_dist_m"] < 3.5 and row["p95_dist_m"] < 10.5


# Budapest: a plain case; YasMarina: its hairpins brought the line 0.2 m too close to the edge
@pytest.mark.parametrize("name", ["Budapest", "YasMarina"])
def test_close_to_tum_lines(shared_data, name):
    _check(compare_with_tum(shared_data, name), max_ratio=1.06)


@pytest.mark.slow
def test_all_tum_tracks_keep_half_the_vehicle_inside(shared_data):
    # default settings: w_veh = 2 m, margin 0.5 m -> 1.5 m asked, at least w_veh / 2 required
    for name in _tum_names(shared_data):
        track = _load(shared_data, name)
        clearance = min_clearance(track, compute_racing_line(track).xy)
        print(name, clearance)
        assert clearance >= 1.5 - 0.01


@pytest.mark.slow
def test_all_tum_tracks_against_tum_lines(shared_data):
    rows = [compare_with_tum(shared_data, name) for name in _tum_names(shared_data)]
    for row in rows:
        _check(row, max_ratio=1.12)   # measured: worst 1.088 (Sakhir)
    assert np.median([r["cost_ratio"] for r in rows]) < 1.04   # measured: 1.023


def test_builtin_circuit_line_and_reference():
    track = load_track("dart-short")
    line = compute_racing_line(track)
    s_c, e = track.to_frenet(line.xy)
    assert np.all(e <= track.width_left(s_c) - 1.5 + 0.01)
    assert np.all(e >= -track.width_right(s_c) + 1.5 - 0.01)
    ref = line.as_reference()
    assert ref.closed and ref.length == pytest.approx(line.length, rel=1e-3)
    s_r, e_r = ref.to_frenet(line.xy[::10])
    assert np.max(np.abs(e_r)) < 0.01
    # widths of the reference = distances to the circuit's boundaries
    np.testing.assert_allclose(ref.width_left(s_r) + ref.width_right(s_r),
                               track.width_left(s_c[::10]) + track.width_right(s_c[::10]),
                               atol=0.05)
    assert line.speed_at(line.s[5]) == pytest.approx(line.vx[5])
    assert line.speed_at(line.length + line.s[5]) == pytest.approx(line.vx[5])
    assert line.curvature_cost < curvature_cost(track.position(np.arange(0, track.length, 2.0)))


def test_open_road_is_the_lane_at_target_speed():
    road = load_track("dart-road")
    line = compute_racing_line(road, lane_offset=-1.75, target_speed=15.0)
    _, e = road.to_frenet(line.xy)
    np.testing.assert_allclose(e, -1.75, atol=1e-3)
    assert np.max(line.vx) <= 15.0 + 1e-9 and np.median(line.vx) == pytest.approx(15.0)
    assert not line.as_reference().closed


def test_cli_raceline_csv_json_and_bad_track(cli, tmp_path):
    out, png = tmp_path / "l.csv", tmp_path / "l.png"
    res = cli("raceline", "dart-short", "--out", out, "--plot", png, "--json")
    assert res.code == 0, res.stderr
    data = res.json()
    assert set(data) >= {"track", "points", "length_m", "lap_time_s", "curvature_cost",
                         "max_abs_kappa", "runtime_s"}
    assert out.read_text().splitlines()[0] == "s_m,x_m,y_m,psi_rad,kappa_radpm,vx_mps,ax_mps2"
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert table.shape == (data["points"], 7)
    assert png.stat().st_size > 10_000
    bad = cli("raceline", "no-such-track", "--json")
    assert bad.code == 2 and bad.stdout == "" and "TrackError" in bad.stderr
