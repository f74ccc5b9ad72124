"""Track loaders and load-time validation."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from dartmpc.errors import TrackError
from dartmpc.track import Track, TrackWarning, load_track, read_tum_csv

TUM_HEADER = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n"


def _circle_rows(n: int = 40, r: float = 80.0) -> list[tuple[float, float]]:
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return [(r * np.cos(t), r * np.sin(t)) for t in th]


def write_tum(path: Path, rows=None, extra: str = "") -> Path:
    rows = rows or [f"{x:.4f},{y:.4f},4.0,5.0" for x, y in _circle_rows()]
    path.write_text(TUM_HEADER + "\n".join(rows) + "\n" + extra)
    return path


def test_tum_csv(tmp_path):
    tr = load_track(write_tum(tmp_path / "ring.csv"))
    assert tr.closed and tr.name == "ring" and tr.source.endswith("ring.csv")
    assert tr.length == pytest.approx(2 * np.pi * 80, rel=1e-3)
    assert tr.width_right(10.0) == pytest.approx(4.0) and tr.width_left(10.0) == pytest.approx(5.0)


def test_tum_csv_closing_point_dropped(tmp_path):
    rows = [f"{x:.4f},{y:.4f},4.0,5.0" for x, y in _circle_rows()]
    tr = load_track(write_tum(tmp_path / "ring.csv", rows + [rows[0]]))
    assert tr.length == pytest.approx(2 * np.pi * 80, rel=1e-3)


def test_all_tum_tracks_load(shared_data):
    files = sorted((shared_data / "racetrack-database" / "tracks").glob("*.csv"))
    assert len(files) == 25
    for f in files:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TrackWarning)
            tr = load_track(f)
        assert tr.closed and 2000 < tr.length < 7500, f.name
        s = np.linspace(0, tr.length, 500)
        assert np.all(tr.width_left(s) > 0) and np.all(tr.width_right(s) > 0)


def test_tum_self_intersection_warnings(shared_data):
    tracks = shared_data / "racetrack-database" / "tracks"    # read_* are not cached
    with pytest.warns(TrackWarning, match="Suzuka.*distant parts cross"):
        read_tum_csv(tracks / "Suzuka.csv")
    with pytest.warns(TrackWarning, match="Spa.*folds over itself.*near s = "):
        read_tum_csv(tracks / "Spa.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_tum_csv(tracks / "Monza.csv")


def test_file_loads_are_cached_until_the_file_changes(tmp_path):
    f = write_tum(tmp_path / "ring.csv")
    assert load_track(f) is load_track(str(f))
    first = load_track(f)
    rows = [f"{x:.4f},{y:.4f},4.0,5.0" for x, y in _circle_rows(40, 90.0)]
    write_tum(f, rows)
    assert load_track(f) is not first and load_track(f).length > first.length


def test_carla_tuples_load_as_closed(shared_data):
    f = shared_data / "reference-traces" / "carla_town_centerline_waypoints.txt"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrackWarning)
        tr = load_track(f)
        assert tr.closed and 1100 < tr.length < 1250
        # w is the half-width: 10 m to each side
        assert tr.width_left(100.0) == pytest.approx(10.0)
        assert tr.width_right(100.0) == pytest.approx(10.0)
        assert not load_track(f, closed=False).closed


def test_tuples_open_detection(tmp_path):
    f = tmp_path / "road.txt"
    f.write_text("\n".join(f"{x} {0.002 * x * x} 3.5" for x in range(0, 400, 20)))
    tr = load_track(f)
    assert not tr.closed and tr.width_left(5.0) == pytest.approx(3.5)


def test_yaml(tmp_path):
    pts = [[round(float(x), 4), round(float(y), 4)] for x, y in _circle_rows(24, 60.0)]
    f = tmp_path / "t.yaml"
    f.write_text(f"name: oval\nclosed: true\npoints: {pts}\nwidth_left: 4\n"
                 f"width_right: {[3.0] * 24}\n")
    tr = load_track(f)
    assert tr.name == "oval" and tr.closed
    assert tr.width_left(1.0) == pytest.approx(4.0) and tr.width_right(1.0) == pytest.approx(3.0)


@pytest.mark.parametrize("body, message", [
    ("points: [[0,0],[1,0],[2,1],[3,3]]\nwidth_left: 2\nwidth_right: 2\ncolour: red\n",
     "unknown key 'colour'"),
    ("points: [[0,0],[1,0],[2,1],[3,3]]\nwidth_left: 2\n", "missing key 'width_right'"),
    ("points: [[0,0],[1,0],[2],[3,3]]\nwidth_left: 2\nwidth_right: 2\n", r"points\[2\]"),
    ("points: [[0,0],[1,0],[2,1],[3,3]]\nwidth_left: [2, 2]\nwidth_right: 2\n",
     "width_left must be"),
    ("points: [[0,0],[1,0],[2,1],[3,3]]\nwidth_left: 2\nwidth_right: 2\nclosed: maybe\n",
     "closed must be"),
    ("points: [[0,0], [1, 0]\n", "invalid YAML"),
    ("- 1\n- 2\n", "must be a mapping"),
])
def test_yaml_errors(tmp_path, body, message):
    f = tmp_path / "bad.yaml"
    f.write_text(body)
    with pytest.raises(TrackError, match=message):
        load_track(f)


def _good_rows() -> list[str]:
    return [f"{x:.4f},{y:.4f},4.0,5.0" for x, y in _circle_rows()]


@pytest.mark.parametrize("mutate, message", [
    (lambda r: r[:7] + ["1.0,2.0"] + r[8:], "truncated row at line 9"),
    (lambda r: r[:4] + ["1.0,abc,4.0,5.0"] + r[5:], r"corrupt row at line 6: 'abc'"),
    (lambda r: r[:4] + ["1.0,2.0,4.0,5.0,9.0"] + r[5:], "corrupt row at line 6"),
    (lambda r: r[:10] + ["nan,2.0,4.0,5.0"] + r[11:], "non-finite coordinate at line 12"),
    (lambda r: r[:3] + [r[3].rsplit(",", 1)[0] + ",-1.0"] + r[4:],
     "non-positive left width -1 m at line 5"),
    (lambda r: r[:3] + [r[3].rsplit(",", 2)[0] + ",0,5.0"] + r[4:],
     "non-positive right width 0 m at line 5"),
    (lambda r: r[:3], "at least 4 distinct points, got 3"),
    (lambda r: r[:6] + [r[5]] + r[6:], r"repeated point at line 8 \(equal to line 7\)"),
])
def test_tum_validation_errors(tmp_path, mutate, message):
    f = write_tum(tmp_path / "bad.csv", mutate(_good_rows()))
    with pytest.raises(TrackError, match=message) as exc:
        load_track(f)
    assert "\n" not in str(exc.value) and "bad.csv" in str(exc.value)


def test_from_centerline_validation():
    xy = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], dtype=float)
    with pytest.raises(TrackError, match="non-finite coordinate at point 2"):
        Track.from_centerline("t", np.where(np.arange(4)[:, None] == 2, np.nan, xy), 1, 1,
                              closed=True)
    with pytest.raises(TrackError, match="non-positive right width"):
        Track.from_centerline("t", xy, -1.0, 1.0, closed=True)
    with pytest.raises(TrackError, match="at least 4"):
        Track.from_centerline("t", xy[:3], 1.0, 1.0, closed=False)
    with pytest.raises(TrackError, match="one value per point"):
        Track.from_centerline("t", xy, [1.0, 2.0], 1.0, closed=True)
    with pytest.raises(TrackError, match=r"shape \(n, 2\)"):
        Track.from_centerline("t", xy.ravel(), 1.0, 1.0, closed=True)


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(TrackError, match="no such built-in track or file"):
        load_track(tmp_path / "nope.csv")
    with pytest.raises(TrackError, match="dart-gp"):
        load_track("not-a-track")


@pytest.mark.parametrize("content, message", [
    (None, "no such built-in track or file"),
    (TUM_HEADER + "0,0,1,1\n1,0\n", "truncated row at line 3"),
    (TUM_HEADER + "0,0,1,1\n1,0,1,1\n2,x,1,1\n", "corrupt row at line 4"),
])
def test_cli_bad_track_file_exits_2(cli, tmp_path, content, message):
    f = tmp_path / "bad.csv"
    if content is not None:
        f.write_text(content)
    res = cli("raceline", str(f), "--json")
    assert res.code == 2 and res.stdout == ""
    assert "TrackError" in res.stderr and message in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
