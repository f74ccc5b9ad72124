"""The delay-compensation modes, in one place (no imports: the CLI lists them in ``--help``
without loading the library)."""

COMPENSATION_MODES: tuple[str, ...] = ("none", "fixed", "computation", "full")
"""``none`` (delay-unaware), ``fixed`` (a constant cycle period t_h), ``computation`` (the
bound on the computation time) and ``full`` (computation and actuation delay, steering lag):
:class:`~dartmpc.control.compensation.DelayCompensation`."""
