"""The controller model declared once: its generated forms are those of the declaration."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from fakes import LIN_PARAMS, SAT_PARAMS
from hypothesis import given, settings
from hypothesis import strategies as st

from dartmpc.control.model import _linearisation, declaration
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import DYNAMICS_PATTERN, augmented, f

COMB = replace(SAT_PARAMS, h_cg=0.3, drive_front_share=0.4, brake_front_share=0.7)
finite = {"allow_nan": False, "allow_infinity": False}
fl = st.floats


def test_the_generated_linearisation_is_up_to_date_with_the_declaration():
    """``_linearisation.py`` is what the generator derives from ``declaration.rhs`` now (and
    records the declaration's hash, which drops the kernels' numba cache when it changes)."""
    generate = pytest.importorskip("dartmpc.control.model.generate",
                                   reason="the generator needs sympy")
    assert _linearisation.DECLARATION_SHA256 == generate.declaration_sha256()
    assert generate.source() == generate.OUT.read_text(), \
        "stale: run python -m dartmpc.control.model.generate"


def test_the_packed_parameters_are_the_model_fields_of_controller_params():
    """One list of parameters: PACKED is the ControllerParams fields the right-hand side reads
    (in field order) and the derived combined-slip constants; a packed vector carries the
    fields' values under their names (0 for the tyre entries of linear tyres)."""
    from dataclasses import fields

    from dartmpc.control.model.dynamics import ControllerParams, _kernel_params

    marked = [f.name for f in fields(ControllerParams) if f.metadata.get("in_model")]
    assert declaration.PARAM_NAMES == (*marked, *declaration.DERIVED_PARAMS)
    assert {"m", "K_delta", "Fyf_max"} <= set(marked) and "delta_max" not in marked
    pv = _kernel_params(COMB)
    for name in marked:
        assert pv[getattr(declaration.PACKED, name.upper())] == getattr(COMB, name)
    lin = _kernel_params(replace(COMB, Fyf_max=None, Fyr_max=None, shape_f=None, shape_r=None,
                                 h_cg=None, drive_front_share=None, brake_front_share=None))
    assert lin[declaration.PACKED.FYF_MAX] == 0.0 and lin[declaration.PACKED.LOAD_F] == 0.0


def test_layout_roles_come_from_the_declaration():
    from dartmpc.control.model import dynamics

    assert not hasattr(dynamics, "StateIdx") and not hasattr(dynamics, "MODEL.nx")   # one layout
    assert MODEL.nx == len(declaration.STATE_NAMES) == 7
    assert MODEL.nu == len(declaration.INPUT_NAMES) == 2
    assert [getattr(MODEL.index, n.upper()) for n in declaration.STATE_NAMES] == list(range(7))
    assert (MODEL.index.VX, MODEL.index.S, MODEL.input.PEDAL) == (4, 5, 1)


@settings(max_examples=60, deadline=None)
@given(data=st.data(), which=st.sampled_from(["lin", "sat", "comb"]))
def test_affine_term_is_f_minus_the_linear_part(data, which):
    """The generated ``r`` column is ``f − A x − B u`` at the point (the expansion that
    cancels the linear terms symbolically must not drop or double one), over the floors."""
    p = {"lin": LIN_PARAMS, "sat": SAT_PARAMS, "comb": COMB}[which]
    x = np.array([data.draw(fl(-3, 3, **finite)), data.draw(fl(-4, 4, **finite)),
                  data.draw(fl(-0.6, 0.6, **finite)), data.draw(fl(-2, 2, **finite)),
                  data.draw(st.one_of(fl(0, 1.5, **finite), fl(1.5, 90, **finite))),
                  data.draw(fl(0, 5000, **finite)), data.draw(fl(-0.4, 0.4, **finite))])
    u = np.array([data.draw(fl(-0.4, 0.4, **finite)), data.draw(fl(-1, 1, **finite))])
    kappa = data.draw(st.one_of(fl(-0.05, 0.05, **finite), st.sampled_from([0.4, -0.4])))
    M = augmented(x, u, kappa, p)[0]
    want = f(x, u, kappa, p) - M[:MODEL.nx, :MODEL.nx] @ x - M[:MODEL.nx, MODEL.nx:MODEL.nx + MODEL.nu] @ u
    np.testing.assert_allclose(M[:MODEL.nx, -1], want, rtol=1e-9,
                               atol=1e-9 * (1 + np.abs(f(x, u, kappa, p)).max()
                                            + np.abs(M[:MODEL.nx, :MODEL.nx] @ x).max()))
    assert not M[MODEL.nx:].any()


def test_dynamics_pattern_is_the_closure_of_the_generated_structure():
    """The MPC's sparsity of ``[Ad | Bd]``: s drives nothing, v_x and δ_a lag their own
    command, e1 enters only ṡ (the hand-derived pattern before it was derived)."""
    assert DYNAMICS_PATTERN == (
        (1, 1, 1, 1, 1, 0, 1, 1, 1),
        (0, 1, 1, 1, 1, 0, 1, 1, 1),
        (0, 1, 1, 1, 1, 0, 1, 1, 1),
        (0, 1, 1, 1, 1, 0, 1, 1, 1),
        (0, 0, 0, 0, 1, 0, 0, 0, 1),
        (1, 1, 1, 1, 1, 1, 1, 1, 1),
        (0, 0, 0, 0, 0, 0, 1, 1, 0),
    )


def test_stale_kernel_cache_is_dropped_when_a_compiled_in_source_changes(tmp_path, monkeypatch):
    pytest.importorskip("numba")
    from dartmpc.control.model import kernels

    cache = tmp_path / "__pycache__"
    cache.mkdir()
    monkeypatch.setattr(kernels, "__file__", str(tmp_path / "kernels.py"))
    stale = cache / "kernels.augmented_entries-1.py311.nbi"
    other = cache / "dynamics.cpython-311.pyc"
    stale.write_text("old machine code")
    other.write_text("not numba's")
    (cache / "kernels.deps").write_text("the hash of other sources")
    kernels._drop_stale_cache()
    assert not stale.exists() and other.exists()
    stale.write_text("fresh machine code")
    kernels._drop_stale_cache()             # same sources: kept
    assert stale.exists()
