"""The exception hierarchy of dartmpc.

Every error that bad input can cause is a :class:`DartError`; the CLI turns it into one line on
stderr and exit code 2. Anything else escaping is a bug.
"""


class DartError(Exception):
    """Base class of every error dartmpc raises on purpose."""


class TrackError(DartError):
    """A track file or track definition is invalid (too few points, NaN, bad widths, ...)."""


class ConfigError(DartError):
    """A configuration value, CLI option or spec string is invalid."""


class ScenarioError(ConfigError):
    """A scenario name or scenario file is invalid."""


class TraceError(DartError):
    """A computation-delay trace file is missing or malformed."""


class SolverError(DartError):
    """An optimisation problem could not be set up or solved where no fallback exists."""


class PolicyError(DartError):
    """A learned policy (ONNX file, callable, torch module) is unusable."""
