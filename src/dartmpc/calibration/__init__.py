"""dartmpc.calibration — calibration as data, made on the car (``dartmpc calibrate``).

- :class:`Calibration` (the data: identified model, W per speed bin and model variant,
  provenance; YAML via :meth:`Calibration.save` / :func:`load_calibration`);
- :func:`calibrate_on_plant` (the paper's manoeuvres through the plant protocol),
  :func:`calibration_for` (the same, cached by content hash), :class:`LazyCalibration`;
- :func:`calibrate_from_log` (the same fits from a logged drive, documented columns).
"""

from dartmpc.calibration.calibration import Calibration, load_calibration, model_key
from dartmpc.calibration.fromlog import LOG_COLUMNS, calibrate_from_log
from dartmpc.calibration.onplant import (
    LazyCalibration,
    calibrate_on_plant,
    calibration_for,
    default_models,
)

__all__ = [
    "LOG_COLUMNS",
    "Calibration",
    "LazyCalibration",
    "calibrate_from_log",
    "calibrate_on_plant",
    "calibration_for",
    "default_models",
    "load_calibration",
    "model_key",
]
