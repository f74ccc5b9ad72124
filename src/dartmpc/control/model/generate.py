"""Generate :mod:`dartmpc.control.model._linearisation` from the model's declaration (sympy).

The right-hand side :func:`dartmpc.control.model.declaration.rhs` is evaluated on sympy
symbols, differentiated (``A = ∂f/∂x``, ``B = ∂f/∂u``) and its affine residual
``r = f − A x − B u`` expanded so that the terms linear in ``(x, u)`` cancel exactly; the
primitives stay opaque and bring their declared slopes (:func:`floor_at` → ``above``,
``tyre`` → the floored tyre slope, ``scale`` → the faded pedal slope: ``tyre_pair`` /
``scale_pair`` give value and slope in one call). One function per tyre variant (linear,
saturating, combined slip) returns the nonzero entries of ``[[A, B, r]]`` and the lateral axle
forces; the generated module records which entry each value is and the SHA-256 of the
declaration's source it was derived from (so that numba's cache of the generated code is
dropped when the declaration changes).

    python -m dartmpc.control.model.generate           # rewrite _linearisation.py
    python -m dartmpc.control.model.generate --check   # exit 1 when it is not up to date

Needs sympy (build time only; the generated module does not import it).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path
from typing import Any

import sympy as sp

from dartmpc.control.model import declaration as decl

OUT = Path(__file__).with_name("_linearisation.py")
VARIANTS = (("linear", False, False), ("saturating", True, False), ("combined", True, True))


def _primitive(name: str, nargs: int, slope: Any = None, constant: bool = False) -> Any:
    """An opaque sympy function printed as ``name``, whose derivative in its first argument
    is ``slope`` applied to the same arguments (``constant``: 0; neither: not differentiable,
    only ever evaluated)."""

    def fdiff(self: Any, argindex: int = 1) -> Any:
        if constant:
            return sp.S.Zero
        if argindex == 1 and slope is not None:
            return slope(*self.args)
        raise sp.ArgumentIndexError(self, argindex)

    return type(name, (sp.Function,), {"nargs": nargs, "fdiff": fdiff})


above = _primitive("above", 2, constant=True)
floor_at = _primitive("floor_at", 2, above)
tyre_slope = _primitive("tyre_slope", 4)
tyre = _primitive("tyre", 4, tyre_slope)
scale_slope = _primitive("scale_slope", 4)
scale = _primitive("scale", 4, scale_slope)

_OPAQUE = (floor_at, above, tyre, tyre_slope, scale, scale_slope)
#: value / slope functions computed by one call of the backend's pair primitive
_PAIRS = {tyre: ("tyre_pair", 0), tyre_slope: ("tyre_pair", 1), scale: ("scale_pair", 0),
          scale_slope: ("scale_pair", 1)}
SYMBOLIC_OPS = {"sin": sp.sin, "cos": sp.cos, "atan": sp.atan, "sqrt": sp.sqrt,
                "floor_at": floor_at, "tyre": tyre, "scale": scale}
CONSTANTS = ("V_MIN", "ONE_MINUS_KE_MIN")


def declaration_sha256() -> str:
    """SHA-256 of the declaration's source file."""
    return hashlib.sha256(Path(decl.__file__).read_bytes()).hexdigest()


def _symbols() -> tuple[list[sp.Symbol], list[sp.Symbol], sp.Symbol, list[sp.Symbol]]:
    x = [sp.Symbol(f"x_{n}", real=True) for n in decl.STATE_NAMES]
    u = [sp.Symbol(f"u_{n}", real=True) for n in decl.INPUT_NAMES]
    return x, u, sp.Symbol("kappa", real=True), [sp.Symbol(n, real=True) for n in decl.PARAM_NAMES]


def linearisation(saturating: bool, combined: bool
                  ) -> tuple[list[tuple[int, int]], list[sp.Expr]]:
    """``(entries, values)``: the structurally nonzero entries ``(row, column)`` of
    ``[[A, B, r]]`` (column ``nx + nu`` is ``r``) and their expressions, then the two axle
    forces (entries ``(-1, 0)``, ``(-1, 1)``), for one tyre variant."""
    x, u, kappa, pv = _symbols()
    consts = {name: sp.Symbol(name, real=True) for name in CONSTANTS}
    rhs = decl.instantiate(decl.rhs, {**SYMBOLIC_OPS, **consts,
                                      "slip_angles": decl.slip_angles}, "sympy")
    f, forces = rhs(x, u, kappa, pv, saturating, combined)
    z = x + u
    entries, values = [], []
    for i, fi in enumerate(f):
        row = [sp.diff(fi, zj) for zj in z]
        r = sp.expand(fi - sum(a * zj for a, zj in zip(row, z, strict=True)))
        for j, val in enumerate([*row, r]):
            if val != 0:
                entries.append((i, j))
                values.append(val)
    entries += [(-1, 0), (-1, 1)]
    values += list(forces)
    return entries, values


def _opaque_out(values: list[sp.Expr]) -> tuple[list[sp.Expr], list[tuple[sp.Symbol, Any]]]:
    """Replace the primitives' applications by symbols ``w0, w1, ...`` (innermost first);
    returns the rewritten values and the definitions in evaluation order."""
    defs: list[tuple[sp.Symbol, Any]] = []
    while True:
        atoms = set().union(*(v.atoms(*_OPAQUE) for v in values))
        if not atoms:
            return values, defs
        inner = sorted((a for a in atoms if not any(arg.has(*_OPAQUE) for arg in a.args)),
                       key=sp.default_sort_key)
        mapping = {}
        for a in inner:
            mapping[a] = sp.Symbol(f"w{len(defs)}", real=True)
            defs.append((mapping[a], a))
        values = [v.xreplace(mapping) for v in values]
        defs = [(s, d.func(*(a.xreplace(mapping) for a in d.args))) for s, d in defs]


def _function_source(name: str, saturating: bool, combined: bool) -> tuple[str, list]:
    entries, values = linearisation(saturating, combined)
    values, defs = _opaque_out(values)
    x, u, kappa, pv = _symbols()
    body: list[str] = []
    pairs: dict[tuple, list[Any]] = {}
    lines: list[tuple[sp.Symbol, str]] = []
    for sym, app in defs:
        if type(app) in _PAIRS:
            fn, slot = _PAIRS[type(app)]
            key = (fn, app.args)
            if key not in pairs:
                pairs[key] = ["_", "_"]
                lines.append((sym, key))
            pairs[key][slot] = str(sym)
        else:
            lines.append((sym, f"{type(app).__name__}({', '.join(map(sp.sstr, app.args))})"))
    reps, reduced = sp.cse(values, symbols=sp.numbered_symbols("t"), optimizations="basic")
    used = set().union(*(e.free_symbols for e in [*reduced, *(r for _, r in reps)]),
                       *(a.free_symbols for _, a in defs))
    for i, s in enumerate(x):
        if s in used:
            body.append(f"    {s} = x[{i}]")
    for i, s in enumerate(u):
        if s in used:
            body.append(f"    {s} = u[{i}]")
    for i, s in enumerate(pv):
        if s in used:
            body.append(f"    {s} = pv[{i}]")
    for sym, line in lines:
        if isinstance(line, tuple):
            fn, args = line
            body.append(f"    {', '.join(pairs[line])} = {fn}({', '.join(map(sp.sstr, args))})")
        else:
            body.append(f"    {sym} = {line}")
    for s, e in reps:
        body.append(f"    {s} = {sp.sstr(e)}")
    body.append("    return (" + ", ".join(repr(float(e)) if e.is_Number else sp.sstr(e)
                                   for e in reduced) + ",)")
    del kappa
    src = [f"def {name}(x, u, kappa, pv):",
           f'    """[[A, B, r]] entries ENTRIES[{name!r}] and (F_f, F_r), {name} tyres."""',
           *body]
    return "\n".join(src), entries


def source() -> str:
    """The text of :mod:`dartmpc.control.model._linearisation`."""
    funcs, table = [], []
    for name, sat, comb in VARIANTS:
        src, entries = _function_source(name, sat, comb)
        funcs.append(src)
        table.append(f"    {name!r}: {tuple(entries)!r},")
    head = f'''# ruff: noqa
"""The controller model's linearisation, GENERATED by ``python -m
dartmpc.control.model.generate`` from :func:`dartmpc.control.model.declaration.rhs`: do not
edit. Per tyre variant a function ``(x, u, kappa, pv) -> values`` (``x`` indexable by state,
``u`` by input, ``pv`` the packed parameters; floats, numpy arrays or numba: instantiate it on
a backend of :func:`dartmpc.control.model.declaration.backend`) and in :data:`ENTRIES` the
``(row, column)`` of ``[[A, B, r]]`` each value is (column {decl.MODEL.nx + decl.MODEL.nu}: the affine
``r``; row -1: the lateral axle forces F_f, F_r in N).
"""

from dartmpc.control.model.declaration import {", ".join(CONSTANTS)}

DECLARATION_SHA256 = "{declaration_sha256()}"

ENTRIES = {{
{chr(10).join(table)}
}}
'''
    return head + "\n\n" + "\n\n\n".join(funcs) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 when the file is stale")
    args = ap.parse_args(argv)
    text = source()
    if args.check:
        current = OUT.read_text() if OUT.exists() else ""
        if current != text:
            print(f"{OUT} is not up to date: run python -m dartmpc.control.model.generate")
            return 1
        return 0
    OUT.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
