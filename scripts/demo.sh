#!/usr/bin/env bash
# Quick start, command 1: set up and run the main job on the built-in default: the paper's
# experiments in their quick variant (closed-loop runs of Plan A and Plan B with and without
# delay compensation) -> out/paper/report.md with tables and figures.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh core
.venv/bin/dartmpc experiment paper --quick --out out/paper
echo "report: out/paper/report.md" >&2
