"""The ``dartmpc`` command line (thin: parse options, call the library, print).

Contract (see README): ``--json`` prints exactly one JSON object on stdout; progress and logs go
to stderr; exit code 0 on success, 2 on bad input with one line naming the problem.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import typer
from rich.console import Console

from dartmpc.errors import DartError

app = typer.Typer(
    name="dartmpc",
    help="Delay-Aware Robust Tube MPC: delay-aware safe control for autonomous and race cars.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
err = Console(stderr=True)


@app.callback()
def _root() -> None:
    """Delay-Aware Robust Tube MPC: delay-aware safe control for autonomous and race cars."""


def _clean(obj: Any) -> Any:
    """Make ``obj`` JSON-safe: numpy scalars/arrays to Python, NaN/inf to null."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _clean(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def emit_json(obj: dict[str, Any]) -> None:
    """Print one JSON object on stdout (the only thing a ``--json`` command prints there)."""
    sys.stdout.write(json.dumps(_clean(obj)) + "\n")
    sys.stdout.flush()


# --- commands -------------------------------------------------------------------------------
# Each command stays a few lines: options -> library call -> emit_json / rich output on stderr.
# Library imports stay inside the command bodies: the CLI starts fast and one command's heavy
# dependencies never slow down (or break) another.


@app.command()
def version() -> None:
    """Print the dartmpc version."""
    from dartmpc import __version__

    typer.echo(__version__)



def main() -> None:
    """Console-script entry point: run the app, turning :class:`DartError` into exit code 2."""
    try:
        app()
    except DartError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        err.print(f"[bold red]error:[/] {type(exc).__name__}: {msg}", highlight=False)
        sys.exit(2)


if __name__ == "__main__":
    main()
