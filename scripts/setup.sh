#!/usr/bin/env bash
# Create .venv (if missing) and install dartmpc into it.
#   scripts/setup.sh          core install (numpy, scipy, osqp, matplotlib, typer, rich, ...)
#   scripts/setup.sh all      every extra: learn (torch CPU), iris (drake), cluster (dask),
#                             bench (casadi, TUM's trajectory-planning-helpers), dev (pytest),
#                             docs (pdoc: scripts/build_docs.py, the API reference)
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-core}"
py="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$py" -m venv .venv
fi
pip=".venv/bin/python -m pip"
$pip install -q --upgrade pip >&2
if [ "$extras" = "all" ]; then
  # torch first and pinned: its CPU build is what this machine provides; an unpinned torch
  # would pull a multi-GB CUDA build.
  $pip install -q "torch==2.13.0" >&2
  $pip install -q -e ".[all]" >&2
  # TUM's reference racing-line implementation, for benchmarks/bench_raceline.py only. It pins
  # quadprog 0.1.7, which does not build/import on Python 3.11: install it without deps and keep
  # the quadprog 0.1.14 of the bench extra.
  $pip install -q --no-deps "trajectory-planning-helpers==0.79" >&2
else
  $pip install -q -e . >&2
fi
