"""Build the API reference of dartmpc from its docstrings (pdoc, the ``docs`` extra).

    python scripts/build_docs.py               # -> out/docs/api/index.html
    python scripts/build_docs.py --out DIR

Every module of the package is rendered (reStructuredText docstrings, maths on); a module
that cannot be imported (an optional extra missing) is left out with a warning on stderr,
and the build fails (exit 1) if a module of the core install is among them. The hand-written
pages (``docs/architecture.md``, ``docs/tuning.md``) link here for signatures.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys
import warnings
from pathlib import Path

#: Subpackages / modules that need an optional extra; anything else must import.
OPTIONAL = ("dartmpc.gym", "dartmpc.learn", "dartmpc.control.model.kernels",
            "dartmpc.plants.commonroad", "dartmpc.experiments.cluster",
            "dartmpc.planning.iris")


def modules() -> tuple[list[str], list[str]]:
    """(importable module names, names that failed to import) of the dartmpc package (the
    package's ``__all__`` hides its submodules from pdoc's own walk: they are named here)."""
    import dartmpc

    ok, failed = ["dartmpc"], []
    for info in pkgutil.walk_packages(dartmpc.__path__, "dartmpc."):
        try:
            importlib.import_module(info.name)
        except ImportError as exc:
            warnings.warn(f"{info.name} left out of the API reference: {exc}", stacklevel=1)
            failed.append(info.name)
            continue
        ok.append(info.name)
    return ok, failed


def build(out: Path) -> list[Path]:
    """Render the reference into ``out``; returns the HTML files written."""
    import pdoc
    import pdoc.render

    names, failed = modules()
    core = [n for n in failed if not n.startswith(OPTIONAL)]
    if core:
        raise SystemExit(f"build_docs: core module(s) failed to import: {', '.join(core)}")
    pdoc.render.configure(docformat="restructuredtext", math=True, show_source=False,
                          footer_text="dartmpc API reference (generated from the docstrings)")
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():   # a package's spec adds its submodules, named again here
        warnings.filterwarnings("ignore", message="The module specification", category=UserWarning)
        pdoc.pdoc(*names, *(f"!{re.escape(n)}" for n in failed), output_directory=out)
    return sorted(out.rglob("*.html"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/docs/api", type=Path)
    args = ap.parse_args()
    pages = build(args.out)
    print(f"{len(pages)} pages in {args.out}/ (index: {args.out / 'index.html'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
