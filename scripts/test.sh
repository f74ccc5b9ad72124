#!/usr/bin/env bash
# Quick start, command 2: set up (all extras) and run the test suite (quick tier).
#   scripts/test.sh            quick tier (default, what CI runs)
#   scripts/test.sh -m slow    experiment-scale tests
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh all
exec .venv/bin/python -m pytest -n 2 "$@"
