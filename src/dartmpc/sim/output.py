"""Run folders that never mix two runs, and runs that stop cleanly on SIGINT / SIGTERM.

- :func:`clear_run_folder` deletes the previous run's files (``result.json`` first, so a
  folder never claims a run it no longer holds, then every file it listed) before a new run
  writes there; :func:`atomic_write_text` writes each file under a temporary name and
  renames it, so a killed process leaves no half-written file under a run file's name.
  ``result.json`` is written last: a folder with a ``result.json`` holds that run and nothing
  else.
- :func:`stop_on_signals`: while active, the first SIGINT or SIGTERM only sets a flag (the
  simulation stops at its next cycle and the run is written as a partial one, ``"partial":
  true`` and ``stop_reason`` ``"interrupted"``); a second SIGINT raises KeyboardInterrupt.
"""

from __future__ import annotations

import json
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder + rename."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, p)
    finally:
        tmp.unlink(missing_ok=True)


def clear_run_folder(out: Path, names: Iterable[str]) -> None:
    """Remove a previous run from ``out``: its ``result.json``, the files it lists and
    ``names`` (the files every run writes). Other files are left alone."""
    result = out / "result.json"
    listed: list[str] = []
    try:
        listed = [str(f) for f in json.loads(result.read_text()).get("files", [])]
    except (OSError, ValueError, AttributeError):
        pass
    result.unlink(missing_ok=True)
    for f in [*listed, *names]:
        p = Path(f)
        p = p if p.is_absolute() or p.parent != Path(".") else out / p
        if p.parent.resolve() == out.resolve() and p.is_file():
            p.unlink()


@contextmanager
def stop_on_signals() -> Iterator[Callable[[], bool]]:
    """Yield ``stopped()``: True once SIGINT or SIGTERM arrived (handlers restored on exit;
    outside the main thread signals cannot be caught and ``stopped`` stays False)."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield flag.is_set
        return

    def handler(signum: int, _frame: object) -> None:
        if flag.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt
        flag.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag.is_set
    finally:
        for s, h in old.items():
            signal.signal(s, h)
