"""Trace loading: reference layouts, user files, and errors that name the row."""

from __future__ import annotations

import numpy as np
import pytest

from dartmpc.delay import load_trace
from dartmpc.errors import TraceError

README_STATS = {  # file: (rows, mean ms, std ms) from reference-traces/README.md
    "racingA_standalone_with_comp.csv": (370, 83.0, 16.2),
    "racingA_lap_without_comp.csv": (75, 93.9, 11.4),
    "roadA_computation_times.csv": (167, 47.5, 5.2),
    "times_500.txt": (500, 44.4, 3.7),
}


@pytest.mark.parametrize("name", sorted(README_STATS))
def test_reference_traces_load_the_measured_column(shared_data, name):
    t = load_trace(shared_data / "reference-traces" / name)
    rows, mean, std = README_STATS[name]
    assert t.shape == (rows,)
    assert t.mean() * 1e3 == pytest.approx(mean, abs=0.05)
    assert t.std() * 1e3 == pytest.approx(std, abs=0.1)


def test_explicit_column_of_reference_file(shared_data):
    f = shared_data / "reference-traces" / "racingA_lap.csv"
    np.testing.assert_array_equal(load_trace(f, column=3), np.loadtxt(f)[:, 3])
    np.testing.assert_array_equal(load_trace(f, column="2"), np.loadtxt(f)[:, 2])


def test_single_column_header_and_comments(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("# my run\nstart_s,t_c_s\n0.0,0.05\n\n0.1,0.06\n")
    np.testing.assert_array_equal(load_trace(f, column="t_c_s"), [0.05, 0.06])
    np.testing.assert_array_equal(load_trace(f, column=1), [0.05, 0.06])
    g = tmp_path / "one.txt"
    g.write_text("0.01\n0.02\n0.03\n")
    np.testing.assert_array_equal(load_trace(g), [0.01, 0.02, 0.03])


@pytest.mark.parametrize("content,column,message", [
    ("0.1\n0.2\nabc\n", None, "trace bad.csv row 3: value 'abc' is not a number"),
    ("0.1\nnan\n", None, "row 2: value 'nan' is not a finite number"),
    ("0.1\n-0.2\n", None, "row 2: value '-0.2' is negative"),
    ("0.1, 0.2, x, 0.4\n", None, "row 1 entry 3: value 'x' is not a number"),
    ("1,2\n3,4\n", None, "has 2 columns; choose one"),
    ("1,2\n3\n", 1, "row 2: has 1 column(s), column 1 requested"),
    ("1,2\n3,4\n", 5, "column 5 out of range"),
    ("a,b\n1,2\n", "c", "no column named 'c'"),
    ("# nothing\n\n", None, "no values"),
])
def test_malformed_traces_name_the_problem(tmp_path, content, column, message):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    with pytest.raises(TraceError, match=None) as info:
        load_trace(f, column)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(TraceError, match="no such file"):
        load_trace(tmp_path / "nope.csv")
