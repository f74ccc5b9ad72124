"""Loading measured computation-time traces (seconds) from CSV / TXT files.

Accepted layouts:

- one value per row (a single column), optionally with a header row of column names;
- one row holding the whole sequence (e.g. ``times_500.txt``: comma-separated);
- several columns per row, comma- or whitespace-separated: pick one with ``column`` (0-based
  index or header name). Files with exactly 4 unnamed columns are the reference layout of the
  paper (``[forecast, measured, bound, time]``: ``racing*.csv``, ``roadA_computation_times.csv``)
  and default to column 1, the measured computation time.

Blank lines and lines starting with ``#`` are ignored. Every value must be a finite number
>= 0; otherwise :class:`~dartmpc.errors.TraceError` names the file and the 1-based line
(``trace foo.csv row 17: value 'abc' is not a number``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dartmpc.errors import TraceError

#: Default column of the 4-column reference layout [forecast, measured, bound, time].
REFERENCE_MEASURED_COLUMN = 1


def _split(line: str) -> list[str]:
    sep = "," if "," in line else (";" if ";" in line else None)
    return [f.strip() for f in line.split(sep)] if sep else line.split()


def _is_number(field: str) -> bool:
    try:
        float(field)
    except ValueError:
        return False
    return True


def _value(name: str, row: int, field: str, entry: int | None = None) -> float:
    where = f"trace {name} row {row}" + (f" entry {entry}" if entry is not None else "")
    try:
        v = float(field)
    except ValueError:
        raise TraceError(f"{where}: value {field!r} is not a number") from None
    if not math.isfinite(v):
        raise TraceError(f"{where}: value {field!r} is not a finite number")
    if v < 0.0:
        raise TraceError(f"{where}: value {field!r} is negative (computation times are >= 0 s)")
    return v


def read_text(path: str | Path, what: str) -> str:
    """The text of ``path``; TraceError "``what`` PATH: no such file / cannot read (...)"."""
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        raise TraceError(f"{what} {path}: no such file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise TraceError(f"{what} {path}: cannot read ({type(exc).__name__})") from None


def load_trace(path: str | Path, column: int | str | None = None) -> np.ndarray:
    """Read a computation-time trace (s) from ``path``; returns a 1-D float array.

    ``column``: 0-based column index or header name; ``None`` picks the only column, the
    measured column 1 of the 4-column reference layout, or the whole single-row sequence.
    """
    name = Path(path).name
    text = read_text(path, "trace")
    rows = [(i, _split(line)) for i, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")]
    rows = [(i, [f for f in fields if f != ""]) for i, fields in rows]
    header: list[str] | None = None
    if rows and not any(_is_number(f) for f in rows[0][1]):
        header = rows[0][1]
        rows = rows[1:]
    if not rows:
        raise TraceError(f"trace {name}: no values")
    if header is None and len(rows) == 1 and column is None:
        row, fields = rows[0]
        values = [_value(name, row, f, entry=j) for j, f in enumerate(fields, start=1)]
        return np.asarray(values, dtype=float)
    width = len(header) if header is not None else len(rows[0][1])
    col = _resolve_column(name, column, header, width)
    values = []
    for row, fields in rows:
        if col >= len(fields):
            raise TraceError(f"trace {name} row {row}: has {len(fields)} column(s), "
                             f"column {col} requested")
        values.append(_value(name, row, fields[col]))
    return np.asarray(values, dtype=float)


def _resolve_column(name: str, column: int | str | None, header: list[str] | None,
                    width: int) -> int:
    if column is None:
        if width == 1:
            return 0
        if width == 4 and header is None:
            return REFERENCE_MEASURED_COLUMN
        raise TraceError(f"trace {name}: has {width} columns; choose one with column")
    if isinstance(column, str) and not column.lstrip("-").isdigit():
        if header is None or column not in header:
            known = f" (columns: {', '.join(header)})" if header else " (file has no header)"
            raise TraceError(f"trace {name}: no column named {column!r}{known}")
        return header.index(column)
    col = int(column)
    if not 0 <= col < width:
        raise TraceError(f"trace {name}: column {col} out of range (file has {width} columns, "
                         "0-based)")
    return col
