#!/usr/bin/env bash
# Quick start, command 1: set up and run the main job on the built-in default.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh core
mkdir -p out
.venv/bin/dartmpc raceline --out out/raceline.csv --plot out/raceline.png
echo "wrote out/raceline.csv and out/raceline.png" >&2
