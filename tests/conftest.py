"""Shared test fixtures: the shared real data folder and an in-process CLI runner."""

from __future__ import annotations

import importlib.util
import io
import json
import os
import sys
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path

import pytest

SHARED_DATA = Path(
    os.environ.get("DARTMPC_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data")
)


def load_repo_script(relpath: str):
    """The repository's script ``relpath`` (``scripts/...``, ``benchmarks/...``: not part of
    the package) imported as a module named after its file, registered in ``sys.modules``."""
    path = Path(__file__).resolve().parents[1] / relpath
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` (real tracks and reference traces); skip when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data folder {SHARED_DATA} is absent (tests on real data skipped)")
    return SHARED_DATA


@dataclass
class CliResult:
    code: int
    stdout: str
    stderr: str

    def json(self) -> dict:
        return json.loads(self.stdout)


def run_cli(*args: str) -> CliResult:
    """Run ``dartmpc ARGS`` in-process through the real entry point (error handling included)."""
    from dartmpc.cli import main

    out, errb = io.StringIO(), io.StringIO()
    old_argv = sys.argv
    sys.argv = ["dartmpc", *map(str, args)]
    code = 0
    try:
        with redirect_stdout(out), redirect_stderr(errb):
            try:
                main()
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = old_argv
    return CliResult(code, out.getvalue(), errb.getvalue())


@pytest.fixture
def cli():
    """Fixture form of :func:`run_cli`."""
    return run_cli
