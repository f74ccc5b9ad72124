"""The tube MPC's quadratic program (one fixed-pattern sparse OSQP problem)."""
