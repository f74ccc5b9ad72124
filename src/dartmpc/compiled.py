"""The ``fast`` extra's compiled (numba) kernel modules, where they can be used: every numpy
path that has a compiled twin asks here first, so one switch turns them all off
(``DARTMPC_NO_NUMBA=1``)."""

from __future__ import annotations

import importlib
import os
from types import ModuleType


def kernel_module(name: str) -> ModuleType | None:
    """The kernel module ``name`` (e.g. ``"dartmpc.planning.kernels"``), imported (numba
    compiles or loads its cache lazily), or None: without numba (extra ``fast``) or with
    ``DARTMPC_NO_NUMBA`` set (forces the numpy paths)."""
    if os.environ.get("DARTMPC_NO_NUMBA"):
        return None
    try:
        return importlib.import_module(name)
    except ImportError:
        return None
