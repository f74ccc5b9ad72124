"""Refit the built-in ``paper`` computation-delay model to the racing traces and print it.

Usage: ``.venv/bin/python scripts/fit_paper_delay_model.py [DATA_DIR]`` (default:
``../shared/data`` next to the repository). Prints the target statistics of the traces, the
fitted constants (to paste into ``dartmpc.delay.paper_model.PAPER_MODEL``) and the statistics
of a long simulated path of the fitted model.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from dartmpc.delay.paper_model import fit_paper_model, trace_stats
from dartmpc.delay.traces import load_trace


def main() -> None:
    default = Path(__file__).resolve().parents[1].parent / "shared" / "data"
    data = Path(sys.argv[1]) if len(sys.argv) > 1 else default
    files = sorted((data / "reference-traces").glob("racing*.csv"))
    if not files:
        sys.exit(f"no racing*.csv traces under {data / 'reference-traces'}")
    seqs = [load_trace(f) for f in files]
    fmt = "mean {mean:.4f} s  std {std:.4f} s  p95 {p95:.3f} s  lag1 {lag1:.3f}"
    print(f"traces: {len(files)} files, {sum(map(len, seqs))} cycles")
    print("data:   " + fmt.format(**trace_stats(seqs)))
    model = fit_paper_model(seqs, seed=0)
    print(f"PAPER_MODEL = PaperDelayModel(mu={model.mu:.4f}, sigma={model.sigma:.4f}, "
          f"phi={model.phi:.4f})")
    sim = model.simulate(200_000, np.random.default_rng(1))
    print("model:  " + fmt.format(**trace_stats([sim])))


if __name__ == "__main__":
    main()
