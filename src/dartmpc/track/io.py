"""Track file loaders and :func:`load_track` (built-in name or file path).

Formats (all coordinates and widths in m, world frame):

- **TUM racetrack-database CSV**: header ``# x_m,y_m,w_tr_right_m,w_tr_left_m``, one row per
  centre-line point ``x, y, w_right, w_left``; always a closed circuit. Recognised by that header.
- **Paper tuples** ``(x, y, w)``: text or CSV (comma, semicolon and/or whitespace separated,
  ``#`` comments) with 3 or more numeric columns; only the first three are used. ``w`` is the
  *half*-width — the distance from the centre line to each boundary — as in the paper's
  racing-line constraint ``alpha_i in [-w_i + w_veh/2, w_i - w_veh/2]``, so
  ``w_left = w_right = w``. Closed or open is detected: closed when the gap between the last and
  the first point is at most 3 median point spacings and under 10 % of the polyline length
  (the CARLA town circuit, an open polyline with an 8 m gap, loads as closed); pass ``closed``
  to override. Coordinates are used as stored (the paper's reference code negates CARLA's y;
  we do not).
- **YAML**: keys ``name`` (default: file stem), ``closed`` (default true), ``points``
  (``[[x, y], ...]``), ``width_left`` and ``width_right`` (each a scalar or a list with one value
  per point). Any other key is an error.

Every problem raises :class:`~dartmpc.errors.TrackError` with one line naming the file, the
problem and the line (row) where it is.
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

import numpy as np

from dartmpc.errors import TrackError
from dartmpc.track.builtin import builtin_track, builtin_track_names
from dartmpc.track.track import Track
from dartmpc.track.validate import validate_centerline
from dartmpc.yamlsafe import load_yaml_file

_SPLIT = re.compile(r"[,;\s]+")
_YAML_KEYS = ("name", "closed", "points", "width_left", "width_right")


def _read_table(path: Path, min_cols: int) -> tuple[np.ndarray, list[str], list[str]]:
    """Numeric rows of a text table: ``(values (n, c), row labels, comment lines)``."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise TrackError(f"{path}: cannot read track file ({exc.__class__.__name__})") from None
    rows, labels, comments = [], [], []
    for no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            comments.append(line)
            continue
        tokens = [t for t in _SPLIT.split(line) if t]
        try:
            values = [float(t) for t in tokens]
        except ValueError:
            bad = next(t for t in tokens if not _is_float(t))
            raise TrackError(f"{path}: corrupt row at line {no}: {bad!r} is not a number") from None
        if rows and len(values) != len(rows[0]):
            kind = "truncated" if len(values) < len(rows[0]) else "corrupt"
            raise TrackError(f"{path}: {kind} row at line {no}: {len(values)} columns, "
                             f"expected {len(rows[0])}")
        if len(values) < min_cols:
            raise TrackError(f"{path}: line {no} has {len(values)} columns, need {min_cols}")
        rows.append(values)
        labels.append(f"line {no}")
    if not rows:
        raise TrackError(f"{path}: no track points found")
    return np.array(rows), labels, comments


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _is_tum(comments: list[str]) -> bool:
    return bool(comments) and "w_tr_right" in comments[0]


def read_tum_csv(path: str | Path, name: str | None = None) -> Track:
    """Load a TUM racetrack-database CSV (``x_m, y_m, w_tr_right_m, w_tr_left_m``), closed."""
    path = Path(path)
    table, labels, _ = _read_table(path, 4)
    xy, w_r, w_l = validate_centerline(table[:, :2], table[:, 2], table[:, 3], closed=True,
                                       rows=labels, where=str(path))
    return Track.from_centerline(name or path.stem, xy, w_r, w_l, closed=True, source=str(path))


def _looks_closed(xy: np.ndarray) -> bool:
    seg = np.hypot(*np.diff(xy, axis=0).T)
    gap = float(np.hypot(*(xy[-1] - xy[0])))
    return gap <= 3.0 * float(np.median(seg)) and gap < 0.1 * float(seg.sum())


def read_tuples(path: str | Path, closed: bool | None = None, name: str | None = None) -> Track:
    """Load the paper's ``(x, y, w)`` tuples; ``w`` is the half-width (see module doc)."""
    path = Path(path)
    table, labels, _ = _read_table(path, 3)
    xy, w = table[:, :2], table[:, 2]
    if closed is None:
        closed = len(xy) >= 4 and bool(np.all(np.isfinite(xy))) and _looks_closed(xy)
    xy, w_r, w_l = validate_centerline(xy, w, w, closed=closed, rows=labels, where=str(path))
    return Track.from_centerline(name or path.stem, xy, w_r, w_l, closed=closed,
                                 source=str(path))


def _yaml_widths(value, n: int, key: str, path: Path) -> np.ndarray:
    arr = np.asarray(value, dtype=object)
    if arr.ndim == 0:
        arr = np.full(n, value, dtype=object)
    if arr.ndim != 1 or len(arr) != n:
        raise TrackError(f"{path}: {key} must be a number or a list of {n} numbers")
    try:
        return np.array([float(v) for v in arr])
    except (TypeError, ValueError):
        raise TrackError(f"{path}: {key} contains a value that is not a number") from None


def read_yaml(path: str | Path) -> Track:
    """Load a YAML track (keys: name, closed, points, width_left, width_right)."""
    path = Path(path)
    data = load_yaml_file(path, TrackError, "track file")
    if not isinstance(data, dict):
        raise TrackError(f"{path}: a YAML track must be a mapping with keys {', '.join(_YAML_KEYS)}")
    for key in data:
        if key not in _YAML_KEYS:
            raise TrackError(f"{path}: unknown key {key!r} (allowed: {', '.join(_YAML_KEYS)})")
    for key in ("points", "width_left", "width_right"):
        if key not in data:
            raise TrackError(f"{path}: missing key {key!r}")
    name = data.get("name", path.stem)
    closed = data.get("closed", True)
    if not isinstance(name, str):
        raise TrackError(f"{path}: name must be a string")
    if not isinstance(closed, bool):
        raise TrackError(f"{path}: closed must be true or false")
    points = data["points"]
    if not isinstance(points, list):
        raise TrackError(f"{path}: points must be a list of [x, y] pairs")
    xy = np.empty((len(points), 2))
    for i, pt in enumerate(points):
        if (not isinstance(pt, list) or len(pt) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pt)):
            raise TrackError(f"{path}: points[{i}] must be a pair of numbers [x, y], got {pt!r}")
        xy[i] = pt
    w_l = _yaml_widths(data["width_left"], len(xy), "width_left", path)
    w_r = _yaml_widths(data["width_right"], len(xy), "width_right", path)
    labels = [f"points[{i}]" for i in range(len(xy))]
    xy, w_r, w_l = validate_centerline(xy, w_r, w_l, closed=closed, rows=labels, where=str(path))
    return Track.from_centerline(name, xy, w_r, w_l, closed=closed, source=str(path))


def load_track(spec: str | Path, *, closed: bool | None = None) -> Track:
    """Load a built-in track by name or a track file (TUM CSV, paper tuples, YAML).

    ``closed`` overrides the closed/open detection of tuple files. Raises
    :class:`~dartmpc.errors.TrackError` for an unknown name, a missing file or bad data.
    Loads are cached (keyed on the resolved path, its size and modification time), so a
    repeated load returns the same immutable :class:`Track` and warns only the first time.
    """
    if isinstance(spec, str) and spec in builtin_track_names():
        return builtin_track(spec)
    path = Path(spec)
    if not path.is_file():
        raise TrackError(f"track {str(spec)!r}: no such built-in track or file "
                         f"(built-in: {', '.join(builtin_track_names())})")
    stat = path.stat()
    return _load_file(str(path.resolve()), stat.st_mtime_ns, stat.st_size, closed)


@lru_cache(maxsize=64)
def _load_file(path_str: str, mtime_ns: int, size: int, closed: bool | None) -> Track:
    del mtime_ns, size   # cache key only
    path = Path(path_str)
    if path.suffix.lower() in (".yaml", ".yml"):
        return read_yaml(path)
    try:
        with path.open() as fh:
            first = fh.readline()
    except (OSError, UnicodeDecodeError) as exc:
        raise TrackError(f"{path}: cannot read track file ({exc.__class__.__name__})") from None
    if _is_tum([first.strip()]):
        return read_tum_csv(path)
    return read_tuples(path, closed=closed)
