"""dartmpc.delay: computation-delay sources, traces and online delay-bound estimators.

All times are in seconds (scores report milliseconds where the key says ``_ms``).
"""

from dartmpc.delay.estimators import (
    DEFAULT_ESTIMATOR,
    METHODS,
    AciBound,
    BoundEstimator,
    EstimatorSpec,
    EwmaBound,
    FixedBound,
    InfluenceEstimator,
    LastValue,
    WindowMax,
    make_estimator,
)
from dartmpc.delay.paper_model import PAPER_MODEL, PaperDelayModel
from dartmpc.delay.scoring import (
    estimator_bounds,
    run_estimator,
    score_bounds,
    score_estimator_bounds,
    score_trace,
)
from dartmpc.delay.sources import ComputeDelaySource, parse_compute_delay
from dartmpc.delay.traces import load_trace

__all__ = [
    "DEFAULT_ESTIMATOR", "METHODS", "PAPER_MODEL", "AciBound", "BoundEstimator",
    "ComputeDelaySource", "EstimatorSpec", "EwmaBound", "FixedBound", "InfluenceEstimator",
    "LastValue", "PaperDelayModel", "WindowMax", "estimator_bounds", "load_trace",
    "make_estimator", "parse_compute_delay", "run_estimator", "score_bounds",
    "score_estimator_bounds", "score_trace",
]
