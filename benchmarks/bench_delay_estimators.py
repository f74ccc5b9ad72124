"""Per-update cost of every delay-bound estimator (runs every control cycle).

Prints ONE JSON line: per method the median and p99 of the per-update time (us, measured over
blocks of 1000 updates on the paper delay model) and the ratio of the median to the
``last`` baseline (the cheapest possible estimator), measured in the same process.
"""

from __future__ import annotations

import json
import time

import numpy as np

from dartmpc.delay import DEFAULT_ESTIMATOR, METHODS, PAPER_MODEL, make_estimator

BLOCK, BLOCKS = 1000, 200


def _per_update_us(method: str, params: dict, seq: np.ndarray) -> np.ndarray:
    est = make_estimator(method, **params)
    vals = seq.tolist()
    out = np.empty(BLOCKS)
    for b in range(BLOCKS):
        chunk = vals[b * BLOCK:(b + 1) * BLOCK]
        t0 = time.perf_counter()
        for t in chunk:
            est.update(t)
        out[b] = (time.perf_counter() - t0) / BLOCK * 1e6
    return out


def main() -> None:
    seq = PAPER_MODEL.simulate(BLOCK * BLOCKS, np.random.default_rng(0))
    cases = {m: (m, {}) for m in METHODS}
    cases["default"] = (DEFAULT_ESTIMATOR.method, DEFAULT_ESTIMATOR.kwargs)
    res = {name: _per_update_us(m, p, seq) for name, (m, p) in cases.items()}
    base = float(np.median(res["last"]))
    print(json.dumps({"bench": "delay_estimators", "unit": "us_per_update",
                      "methods": {k: {"median": round(float(np.median(v)), 3),
                                      "p99": round(float(np.percentile(v, 99)), 3),
                                      "ratio_vs_last": round(float(np.median(v)) / base, 2)}
                                  for k, v in res.items()}}))


if __name__ == "__main__":
    main()
