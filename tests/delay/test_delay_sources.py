"""Computation-delay sources: spec parsing, sampling, the fitted paper model."""

from __future__ import annotations

import numpy as np
import pytest

from dartmpc.delay import PAPER_MODEL, load_trace, parse_compute_delay
from dartmpc.delay.paper_model import fit_paper_model, trace_stats
from dartmpc.errors import ConfigError, TraceError


def _draw(spec: str, n: int, measured: float = 0.01, seed: int = 0) -> np.ndarray:
    src = parse_compute_delay(spec)
    rng = np.random.default_rng(seed)
    return np.array([src.sample(measured, rng) for _ in range(n)])


def test_measured_scaled_and_const():
    assert _draw("measured", 3, 0.012).tolist() == [0.012] * 3
    assert _draw("measured*2.5", 2, 0.01).tolist() == pytest.approx([0.025] * 2)
    assert _draw("const:0.05", 2, 0.3).tolist() == [0.05, 0.05]


def test_normal_is_truncated_at_zero_and_seeded():
    x = _draw("normal:0.01,0.02", 20_000)
    assert x.min() >= 0.0
    assert np.array_equal(x, _draw("normal:0.01,0.02", 20_000))
    y = _draw("normal:0.05,0.005", 20_000)
    assert y.mean() == pytest.approx(0.05, abs=2e-4) and y.std() == pytest.approx(0.005, rel=0.05)


def test_trace_source_replays_and_cycles(tmp_path):
    f = tmp_path / "t.txt"
    f.write_text("0.01\n0.02\n0.03\n")
    src = parse_compute_delay(f"trace:{f}")
    rng = np.random.default_rng(0)
    assert [src.sample(0.0, rng) for _ in range(5)] == [0.01, 0.02, 0.03, 0.01, 0.02]
    src.reset()
    assert src.sample(0.0, rng) == 0.01


def test_trace_source_with_column(shared_data):
    f = shared_data / "reference-traces" / "racingA_lap.csv"
    x = _draw(f"trace:{f}:3", 4)
    np.testing.assert_array_equal(x, load_trace(f, 3)[:4])


@pytest.mark.parametrize("spec,exc", [
    ("bogus", ConfigError), ("const:", ConfigError), ("const:-1", ConfigError),
    ("const:abc", ConfigError), ("normal:1", ConfigError), ("normal:0.1,-1", ConfigError),
    ("measured*0", ConfigError), ("measured*x", ConfigError), ("trace:", ConfigError),
    ("trace:/no/such/file.csv", TraceError), ("normal:nan,1", ConfigError),
])
def test_bad_specs(spec, exc):
    with pytest.raises(exc) as info:
        parse_compute_delay(spec)
    assert "\n" not in str(info.value)


def test_paper_source_is_quantised_clipped_and_resettable():
    src = parse_compute_delay("paper")
    a = [src.sample(0.0, np.random.default_rng(4)) for _ in range(1)]
    rng = np.random.default_rng(4)
    src.reset()
    x = np.array([src.sample(0.0, rng) for _ in range(5000)])
    assert x[0] == a[0]
    ticks = x / 0.02
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-9)
    assert x.min() >= 0.02 and x.max() <= 0.1


def test_paper_source_matches_the_racing_traces(shared_data):
    seqs = [load_trace(f) for f in sorted((shared_data / "reference-traces").glob("racing*.csv"))]
    data = trace_stats(seqs)
    src = parse_compute_delay("paper")
    rng = np.random.default_rng(11)
    sim = trace_stats([np.array([src.sample(0.0, rng) for _ in range(40_000)])])
    assert sim["mean"] == pytest.approx(data["mean"], abs=0.002)
    assert sim["std"] == pytest.approx(data["std"], abs=0.002)
    assert sim["p95"] == pytest.approx(data["p95"], abs=1e-9)
    assert sim["lag1"] == pytest.approx(data["lag1"], abs=0.05)


@pytest.mark.slow
def test_refit_reproduces_the_kept_constants(shared_data):
    seqs = [load_trace(f) for f in sorted((shared_data / "reference-traces").glob("racing*.csv"))]
    m = fit_paper_model(seqs, seed=0)
    assert m.mu == pytest.approx(PAPER_MODEL.mu, abs=1e-3)
    assert m.sigma == pytest.approx(PAPER_MODEL.sigma, abs=1e-3)
    assert m.phi == pytest.approx(PAPER_MODEL.phi, abs=1e-3)
