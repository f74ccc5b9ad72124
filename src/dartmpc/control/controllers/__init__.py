"""The controllers (each implements :class:`dartmpc.control.base.Controller`): Plan A,
Plan B (and the policy alone, ``le-only``), pure pursuit. No controller imports another."""
