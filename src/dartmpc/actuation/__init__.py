"""dartmpc.actuation: online estimation of the actuation delay t_a and the steering lag K_delta.

Same shape as :mod:`dartmpc.delay`: a protocol (:class:`ActuationEstimator`), a registry
(:func:`make_actuation_estimator`), one scoring function (:func:`score_actuation`), and an
offline runner on logs (:func:`identify_log`). Times in s, angles in rad, K_delta in 1/s.
"""

from dartmpc.actuation.estimators import (
    DEFAULT_METHOD,
    METHODS,
    STATUSES,
    ActuationEstimate,
    ActuationEstimator,
    CrossCorrelation,
    LagFit,
    PriorOnly,
    make_actuation_estimator,
)
from dartmpc.actuation.log import ActuationLog, identify_log, load_actuation_log, run_on_log
from dartmpc.actuation.scoring import score_actuation

__all__ = [
    "DEFAULT_METHOD", "METHODS", "STATUSES", "ActuationEstimate", "ActuationEstimator",
    "ActuationLog", "CrossCorrelation", "LagFit", "PriorOnly", "identify_log",
    "load_actuation_log", "make_actuation_estimator", "run_on_log", "score_actuation",
]
