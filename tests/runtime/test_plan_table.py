"""The plan buffer's packed table (``PlanTable``, the delay shift's compiled look-ups read it)
stays the buffer's plans as they enter (and the arrays are repacked and grown), get a new
arrival time and leave it."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.control.base import Plan
from dartmpc.runtime.buffer import PlanBuffer

NX = 7


def _expected(buf: PlanBuffer) -> list[tuple]:
    return [(e.t_start, e.arrival, e.dt, e.n, float(e.stale), e.K is not None,
             e.range_array is not None) for e in buf.entries()]


def _check(buf: PlanBuffer) -> None:
    plans, U, X, Ks, R = buf.table.arrays()
    entries = buf.entries()
    assert plans.shape == (len(entries), 10)
    assert plans.flags.c_contiguous
    for row, e in zip(plans, entries, strict=True):
        t0, arr, dt, n, stale, x_row, x_rows, k_row, u_row, r_row = row
        assert (t0, arr, dt, n, stale) == (e.t_start, e.arrival, e.dt, e.n, float(e.stale))
        np.testing.assert_array_equal(U[int(u_row):int(u_row) + e.n], e.u_array)
        if e.K is None:
            assert k_row == -1 and x_row == -1 and x_rows == 0 and r_row == -1
            continue
        assert x_rows == e.x.shape[0]
        np.testing.assert_array_equal(X[int(x_row):int(x_row + x_rows)], e.x)
        np.testing.assert_array_equal(Ks[int(k_row)], e.K)
        if e.range_array is None:
            assert r_row == -1
        else:
            np.testing.assert_array_equal(R[int(r_row):int(r_row) + e.n], e.range_array)


@settings(max_examples=60, deadline=None)
@given(ops=st.lists(st.tuples(st.sampled_from(["push", "push", "push", "arrival", "prune",
                                                "clear"]),
                              st.integers(1, 90), st.integers(0, 3), st.floats(0.0, 0.3)),
                    max_size=60),
       seed=st.integers(0, 1000))
def test_the_table_follows_the_buffer(ops, seed):
    """Random pushes (long plans overflow the arrays: repacked and grown), arrival
    corrections (late, stale, re-stamped on arrival), pruning look-ups and clears."""
    rng = np.random.default_rng(seed)
    buf = PlanBuffer(table_nx=NX)
    t = 0.0
    for op, n, kind, dl in ops:
        if op == "push":
            t += 0.05
            fb = kind > 0
            plan = Plan(t_start=t, dt=0.05, u=rng.normal(size=(n, 2)),
                        x=rng.normal(size=(n + 1, NX)) if fb else None,
                        K=rng.normal(size=(2, NX)) if fb else None,
                        pedal_range=np.sort(rng.uniform(-1, 1, (n, 2)), axis=1)
                        if kind == 2 else None, start_on_arrival=kind == 3)
            buf.push(plan, t + dl)
        elif op == "arrival":
            buf.set_arrival(t + dl + 0.01 * n)
        elif op == "prune":
            buf.lookup(t - dl, prune=True)
        else:
            buf.clear()
        _check(buf)
