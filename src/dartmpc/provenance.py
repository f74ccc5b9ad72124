"""What a result depends on besides its inputs: the code and the installed numerics.

``provenance()`` is stored in every ``result.json``; ``fingerprint_id()`` keys the run caches
of campaigns and ``dartmpc experiment paper`` (:mod:`dartmpc.experiments.campaign`), so a
cached run made by other code or another install is recomputed, never reused:

- ``code``: a SHA-256 of every file of the installed ``dartmpc`` package (source, built-in
  scenarios, tracks, the shipped policy), compiled caches excluded;
- ``backends``: the optional packages that change numerics when present — ``numba`` (the
  compiled linearisation kernel of the ``fast`` extra: equal to roundoff, not bit for bit)
  and ``pydrake`` (IRIS regions of the ``iris`` extra instead of the built-in half-planes);
- ``versions``: the numerical dependencies whose releases can move results (numpy, scipy,
  osqp, onnxruntime, numba, drake).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import json
from functools import lru_cache
from pathlib import Path
from typing import Any

_SKIP_SUFFIXES = (".pyc", ".nbi", ".nbc", ".tmp")
_NUMERIC_DISTS = ("numpy", "scipy", "osqp", "onnxruntime", "numba", "drake")
_BACKENDS = ("numba", "pydrake")


@lru_cache(maxsize=1)
def code_hash() -> str:
    """SHA-256 (hex) over the relative paths and bytes of every file of the package."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if not p.is_file() or "__pycache__" in p.parts or p.name.endswith(_SKIP_SUFFIXES):
            continue
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(p.read_bytes())
    return h.hexdigest()


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


@lru_cache(maxsize=1)
def _provenance() -> str:
    from dartmpc import __version__

    info = {
        "dartmpc": __version__,
        "code": code_hash(),
        "backends": {m: importlib.util.find_spec(m) is not None for m in _BACKENDS},
        "versions": {d: _version(d) for d in _NUMERIC_DISTS},
    }
    return json.dumps(info, sort_keys=True)


def provenance() -> dict[str, Any]:
    """``{dartmpc, code, backends, versions}`` of this process (see the module docstring)."""
    return json.loads(_provenance())


def fingerprint_id() -> str:
    """16 hex digits identifying :func:`provenance` (code + backends + versions)."""
    return hashlib.sha256(_provenance().encode()).hexdigest()[:16]


def file_digest(path: str | Path) -> str | None:
    """SHA-256 (hex, 16 digits) of a file's bytes, or None when it is not a readable file."""
    p = Path(path)
    try:
        return hashlib.sha256(p.read_bytes()).hexdigest()[:16] if p.is_file() else None
    except OSError:
        return None
