"""Plan A's robust tube MPC as one fixed-pattern sparse OSQP problem.

The QP is built once (:class:`TubeMPC`); every cycle only the numeric data change (``q``, ``l``,
``u`` and the data array ``Ax`` of the constraint matrix, through a precomputed index map), and
OSQP is warm-started from the shifted previous solution.

Decision vector ``z = [x̄_0 … x̄_N, ū_0 … ū_{N−1}, σ_e, σ_c, σ_x]``:

- ``x̄_k`` nominal controller states (layout of :mod:`dartmpc.control.model.dynamics`, 7 each),
  at times ``k dt`` after the plan's start;
- ``ū_k = [δ (rad), p (−1..1)]`` nominal commands, held on ``[k dt, (k+1) dt)``;
- slacks (≥ 0): ``σ_e[k−1]`` softens the lateral bounds on ``e1`` of ``x̄_k`` (k = 1..N),
  ``σ_c[k]`` the lane-CBF rows of step k (k = 0..N−1), ``σ_x[k−1]`` all extra rows of step k
  (k = 1..N; one slack per step keeps the problem small: the penalty is on the step's worst
  violation). They carry an exact ℓ1 penalty plus a small quadratic one.

Cost: Σ_{k<N} (x̄_k − x_ref,k)ᵀ Q (x̄_k − x_ref,k) + ū_kᵀ R ū_k + Δū_kᵀ R_Δ Δū_k
+ (x̄_N − x_ref,N)ᵀ Q_N (x̄_N − x_ref,N) + slack penalties, with Δū_0 = ū_0 − u_prev.

Constraints (all per-cycle data are already tightened by the caller, see
:mod:`dartmpc.control.controllers.plan_a`):

- LTV dynamics ``x̄_{k+1} = A_k x̄_k + B_k ū_k + c_k`` (the 7×7 / 7×2 blocks' entries of
  ``cfg.dynamics_pattern`` in the pattern: dense by default, the model's structural nonzeros
  in Plan A);
- initial condition ``x̄_0 = x_init`` (the paper's ``x_init ∈ x̄_0 ⊕ Z`` is realised with the
  nominal start on the (shifted) measured state: the tube then starts at zero error);
- input box ``u_lb ≤ ū_k ≤ u_ub`` and rate ``|ū_k − ū_{k−1}| ≤ du_max`` (``ū_{−1} = u_prev``);
- steering-actuator rate: ``|δ_k − δ_a(x̄_k)| ≤ steer_lag_max_k`` (k = 0..N−1), i.e. the
  model's ``δ̇_a = K_δ (δ − δ_a)`` stays within the actuator's rate limit;
- hard state box on ``cfg.box_states`` of ``x̄_1..x̄_N`` (default e2 and v_x);
- soft lateral bounds ``−e1_right_k − σ ≤ e1(x̄_k) ≤ e1_left_k + σ`` (k = 1..N);
- soft lane CBF (paper eq. ``lane_cbf_B``) ``−L_r − σ ≤ (ë1 + λ ė1 + λ² e1)/λ² ≤ L_l + σ`` with
  ``ë1_k = (ė1_{k+1} − ė1_k)/dt`` — exactly the LTV model's prediction of ë1 over the step,
  since x̄_{k+1} is tied to x̄_k by the dynamics rows (constant coefficients, k = 0..N−1);
- up to ``cfg.max_extra_rows`` soft affine rows per step ``a_{k,j}ᵀ x̄_k ≤ b_{k,j}`` (k = 1..N),
  e.g. IRIS half-planes in (s, e1) or linearised collision CBFs; unused rows have a = 0 and
  b = +inf so the sparsity pattern never changes. Only the states of ``cfg.extra_states``
  (default e1 and s) are columns of these rows: a smaller KKT system to factorise.

Warm start: the primal from the caller (the previous plan shifted), the dual from the previous
solve moved by ``warm_shift`` steps in every per-step constraint block (zero after a failed
solve or :meth:`TubeMPC.reset_warm_start`, so that equal calls give equal solves).

Progress origin: :meth:`TubeMPC.solve` poses the QP in progress relative to the start,
``s ← s − s(x_init)`` (dynamics offsets, references, boxes and extra rows translated exactly),
and adds ``s(x_init)`` back to the plan. OSQP stops when the residuals are below
``eps_abs + eps_rel · max(|Ax|, |z|, ...)``; in absolute progress the largest ``|Ax|`` is the
initial-condition row of s, the car's distance from the start line, so the tolerance on every
row (lane bounds included) would loosen along the lap (0.5 m at s = 5 km with eps_rel = 1e-4):
how exactly a cycle's QP is solved would depend on where the car is on the circuit.
"""

from __future__ import annotations

import enum
import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from importlib.metadata import version as _dist_version

import numpy as np
import osqp
import scipy.sparse as sp
from osqp import SolverStatus

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import compiled_qp_vectors
from dartmpc.errors import ConfigError

NX, NU = MODEL.nx, MODEL.nu   # the controller model's state / input sizes
_INF = np.inf
_NO_TIME_LIMIT = 1e10  # s, OSQP's own "no limit"


_HUGE = 1e20  # beyond this a datum is a diverged state, not a number OSQP can work with


def _sane(v: np.ndarray, allow_inf: bool = False) -> bool:
    """No NaN and no huge finite value (infinite only where ``allow_inf``: one-sided bounds)."""
    if not allow_inf:
        return bool(v.size == 0 or max(v.max(), -v.min()) < _HUGE)   # False on NaN and inf too
    w = np.abs(v)
    return bool(((w < _HUGE) | (w == _INF)).all())  # NaN fails both


_NO_EXTRA_A = np.zeros((0, 0, NX))   # the compiled data's "no extra rows"
_NO_EXTRA_B = np.zeros((0, 0))
_NO_INDEX = np.zeros(0, dtype=np.int64)


MAX_HORIZON = 400
"""Longest MPC horizon N (steps): beyond it one QP takes seconds."""


@dataclass(frozen=True)
class MPCConfig:
    """Horizon, weights and solver settings of :class:`TubeMPC`.

    Weights are per state ``[e1, ė1, e2, ė2, v_x, s, δ_a]`` (units: 1/m², s²/m², 1/rad², ...)
    and per input ``[δ, p]``; ``R_rate`` weighs the change of the command per step.
    ``Q_N`` (row-major 7×7 tuple) is the terminal weight; ``None`` means ``terminal_scale · Q``.
    ``stage_weights`` (N + 1 factors ≥ 0, None: all 1) scale Q at x_k (k < N) and Q_N at x_N.
    """

    N: int = 30
    dt: float = 0.05
    Q: tuple[float, ...] = (2.0, 0.05, 20.0, 0.1, 1.0, 0.0, 0.0)
    R: tuple[float, float] = (1.0, 0.05)
    R_rate: tuple[float, float] = (100.0, 1.0)
    Q_N: tuple[tuple[float, ...], ...] | None = None
    terminal_scale: float = 5.0
    cbf_lambda: float = 3.0          # 1/s, lane-CBF rate (paper's λ)
    # slack penalties: exact ℓ1 part + small quadratic part; larger ones only slow OSQP down
    # (docs/tuning.md, "QP solver settings")
    slack_l1: float = 100.0          # per m of lateral slack
    slack_l2: float = 10.0           # per m² of lateral slack
    extra_slack_l1: float = 1000.0   # per unit of violation of an extra row
    extra_slack_l2: float = 100.0
    max_extra_rows: int = 8
    # states an extra row may weigh (the pattern's columns; other entries of extra_A must be
    # 0): the CBF / region rows of dartmpc.control.traffic.cbf use e1 and s only
    extra_states: tuple[int, ...] = (MODEL.index.E1, MODEL.index.S)
    box_states: tuple[int, ...] = (MODEL.index.E2, MODEL.index.VX)
    # OSQP's stopping tolerances: eps_abs + eps_rel * max(|Ax|, |z|, ...); 1e-3 is too loose
    # for the obstacle scenarios (docs/tuning.md, "QP solver settings")
    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 4000
    # OSQP checks the stopping rule every this many iterations (its default 25): earlier
    # stops, same accuracy (docs/tuning.md, "QP solver settings")
    check_termination: int = 5
    # a slack above this (m or row units) counts as a softened row (MPCSolution.soft_active,
    # the runs' infeasible_cycles); below it is OSQP's stopping tolerance, not infeasibility
    # (docs/tuning.md, "QP solver settings")
    soft_tol: float = 1e-2
    time_limit: float = 0.0          # s, 0 = none
    inaccurate_ok: float = 1e-2      # accept "solved inaccurate" below this residual
    # OSQP's Ruiz equilibration passes, recomputed at every Ax update: 2 do what its default
    # 10 do at half the update time (docs/tuning.md, "QP solver settings")
    scaling: int = 2
    # OSQP's ADMM step size: starts at rho and adapts; a fixed rho or OSQP's own start cost
    # iterations (docs/tuning.md, "QP solver settings")
    rho: float = 0.02
    adaptive_rho: bool = True
    # OSQP adapts rho (every 25 iterations) only when its estimate differs from the current
    # one by more than this factor (OSQP's default 5); the guard's QP with collision rows
    # adapts at 3 (docs/tuning.md, "Plan B")
    adaptive_rho_tolerance: float = 5.0
    # entries of the dynamics blocks [A_k | B_k] (7 × 9 of 0/1, row-major) that may be nonzero;
    # the others are left out of the constraint matrix (fewer nonzeros to scale, factorise and
    # multiply: ~50 µs per Plan A cycle with model.DYNAMICS_PATTERN). None: dense
    dynamics_pattern: tuple[tuple[int, ...], ...] | None = None
    stage_weights: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not 2 <= self.N <= MAX_HORIZON:
            raise ConfigError(f"MPC horizon N must lie in [2, {MAX_HORIZON}], got {self.N}")
        if not (0 < self.dt <= 1.0 and math.isfinite(self.dt)):
            raise ConfigError(f"MPC step dt must lie in (0, 1] s, got {self.dt}")
        if not 1 <= self.max_iter <= 10**6:
            raise ConfigError(f"MPC max_iter must lie in [1, 1e6], got {self.max_iter}")
        if len(self.Q) != NX or len(self.R) != NU or len(self.R_rate) != NU:
            raise ConfigError("MPC weights need 7 state weights and 2 input weights")
        if min(self.Q) < 0 or min(self.R) < 0 or min(self.R_rate) < 0:
            raise ConfigError("MPC weights must be >= 0")
        if self.cbf_lambda <= 0 or self.max_extra_rows < 0:
            raise ConfigError("cbf_lambda must be > 0 and max_extra_rows >= 0")
        if not set(self.extra_states) <= set(range(NX)) or len(set(self.extra_states)) != len(
                self.extra_states):
            raise ConfigError(f"extra_states must be distinct state indices, got {self.extra_states}")
        if self.scaling < 0:
            raise ConfigError(f"MPC scaling (Ruiz passes) must be >= 0, got {self.scaling}")
        if not (self.rho > 0 and math.isfinite(self.rho)):
            raise ConfigError(f"MPC rho (OSQP step size) must be > 0, got {self.rho}")
        if not (self.adaptive_rho_tolerance >= 1 and math.isfinite(self.adaptive_rho_tolerance)):
            raise ConfigError(f"MPC adaptive_rho_tolerance must be a finite factor >= 1, got "
                              f"{self.adaptive_rho_tolerance!r}")
        if self.check_termination < 1:
            raise ConfigError(f"MPC check_termination must be >= 1, got {self.check_termination}")
        if not (self.soft_tol >= 0 and math.isfinite(self.soft_tol)):
            raise ConfigError(f"MPC soft_tol must be >= 0, got {self.soft_tol}")
        if self.dynamics_pattern is not None and np.shape(self.dynamics_pattern) != (NX, NX + NU):
            raise ConfigError(f"MPC dynamics_pattern must be {NX} x {NX + NU} (0/1), got shape "
                              f"{np.shape(self.dynamics_pattern)}")

        if self.stage_weights is not None and (
                len(self.stage_weights) != self.N + 1
                or not all(w >= 0 and math.isfinite(w) for w in self.stage_weights)):
            raise ConfigError(f"MPC stage_weights must be N + 1 = {self.N + 1} finite factors "
                              ">= 0")

    def stage_factors(self) -> np.ndarray:
        """(N + 1,) the factors of Q at x_0..x_{N-1} and of Q_N at x_N."""
        if self.stage_weights is None:
            return np.ones(self.N + 1)
        return np.asarray(self.stage_weights, dtype=float)

    def terminal_weight(self) -> np.ndarray:
        """Q_N as a symmetric (7, 7) array."""
        if self.Q_N is None:
            return self.terminal_scale * np.diag(self.Q)
        qn = np.asarray(self.Q_N, dtype=float).reshape(NX, NX)
        return 0.5 * (qn + qn.T)


@dataclass
class QPData:
    """Numeric data of one MPC cycle (shapes for horizon N, M = max extra rows).

    Attributes:
        x_init: (7,) initial nominal state (controller frame).
        A, B, c: (N, 7, 7), (N, 7, 2), (N, 7) LTV discrete dynamics per step.
        x_ref: (N + 1, 7) reference states (only the weighted components matter).
        u_lb, u_ub: (N, 2) tightened input bounds [rad, pedal].
        u_prev: (2,) command in force just before the plan starts.
        du_max: (2,) maximum command change per step [rad, pedal].
        steer_lag_max: (N,) bound on |δ_k − δ_a,k| (rad), e.g. δ̇_max / K_δ (tightened).
        e1_left, e1_right: (N,) tightened lateral room (m) of x̄_1..x̄_N: −right ≤ e1 ≤ left.
        cbf_left, cbf_right: (N,) tightened lane-CBF bounds (m) for steps 0..N−1.
        box_lb, box_ub: (N, len(cfg.box_states)) hard bounds on those states of x̄_1..x̄_N.
        extra_A, extra_b: (N, M, 7), (N, M) extra rows ``a ᵀ x̄_k ≤ b`` for k = 1..N
            (``None`` = no extra rows this cycle).
    """

    x_init: np.ndarray
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    x_ref: np.ndarray
    u_lb: np.ndarray
    u_ub: np.ndarray
    u_prev: np.ndarray
    du_max: np.ndarray
    steer_lag_max: np.ndarray
    e1_left: np.ndarray
    e1_right: np.ndarray
    cbf_left: np.ndarray
    cbf_right: np.ndarray
    box_lb: np.ndarray
    box_ub: np.ndarray
    extra_A: np.ndarray | None = None
    extra_b: np.ndarray | None = None


class QPRefusal(enum.Enum):
    """Why a QP was not handed to OSQP (the :attr:`MPCSolution.status` of such a cycle);
    the value is the message."""

    NON_FINITE_DATA = "non-finite data"   # NaN, or a finite value beyond 1e20
    EMPTY_BOUNDS = "empty bounds"         # l > u somewhere, or a bound at +inf / -inf
    INVALID_DATA = "invalid QP data"      # refused by the caller's own check (guard)
    BUDGET_SPENT = "cycle budget spent"   # no wall-clock time left for the solve


#: OSQP's statuses of a QP it proved infeasible (primal: no point meets the constraints;
#: dual: the cost is unbounded below on them), accurate or not.
INFEASIBLE_STATUSES = frozenset({
    SolverStatus.OSQP_PRIMAL_INFEASIBLE, SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
    SolverStatus.OSQP_DUAL_INFEASIBLE, SolverStatus.OSQP_DUAL_INFEASIBLE_INACCURATE})
_CAPPED_STATUSES = frozenset({SolverStatus.OSQP_MAX_ITER_REACHED,
                              SolverStatus.OSQP_TIME_LIMIT_REACHED})


@dataclass(frozen=True)
class MPCSolution:
    """Result of :meth:`TubeMPC.solve`.

    ``ok`` is False when the solver did not deliver a usable solution (then ``x``/``u`` are
    None). ``status`` is OSQP's :class:`osqp.SolverStatus` of the solve, or a
    :class:`QPRefusal` when OSQP was not run; compare it by value (``is`` / ``in``), never by
    its text. ``message`` is the human-readable text (OSQP's ``info.status``, or the
    refusal's value) for logs and ``Plan.info``. ``slack_max`` (m or row units) and
    ``soft_active`` (number of softened rows whose slack exceeds ``MPCConfig.soft_tol``)
    describe how much the soft constraints had to give; ``extra_soft_active`` counts the
    steps among them whose extra rows (``QPData.extra_A``: collision, region) were softened.
    """

    ok: bool
    status: SolverStatus | QPRefusal
    x: np.ndarray | None
    u: np.ndarray | None
    iterations: int
    solve_ms: float
    slack_max: float = 0.0
    soft_active: int = 0
    extra_soft_active: int = 0
    objective: float = field(default=float("nan"))
    capped: bool = False   # the solve hit its iteration cap or time limit (then ok is False)
    message: str = ""

    @classmethod
    def refused(cls, why: QPRefusal, *, capped: bool = False) -> MPCSolution:
        """The result of a QP that was not solved (no iterations, no time)."""
        return cls(False, why, None, None, 0, 0.0, capped=capped, message=why.value)

    @property
    def infeasible(self) -> bool:
        """OSQP proved the QP infeasible (:data:`INFEASIBLE_STATUSES`)."""
        return self.status in INFEASIBLE_STATUSES


def _version_tuple(text: str) -> tuple[int, int, int]:
    """(major, minor, patch) of a release string such as ``1.1.3`` or ``1.2.0rc1``."""
    m = re.match(r"(\d+)\.(\d+)(?:\.(\d+))?", text)
    return (0, 0, 0) if m is None else (int(m[1]), int(m[2]), int(m[3] or 0))


#: osqp releases whose wrapper keeps its compiled solver at ``OSQP._solver`` with the methods
#: below (read in osqp-python 1.0.3 to 1.1.x's ``interface.py``; the pin in pyproject.toml).
#: Outside this range, or without those methods, :class:`_OSQPSession` uses the public API.
_FAST_PATH_OSQP = ((1, 0, 3), (2, 0, 0))
_FAST_PATH_METHODS = ("update_data_vec", "update_data_mat", "warm_start", "solve")


def _fast_path_supported() -> bool:
    try:
        v = _version_tuple(_dist_version("osqp"))
    except Exception:  # noqa: BLE001 - no metadata: take the public path
        return False
    return _FAST_PATH_OSQP[0] <= v < _FAST_PATH_OSQP[1]


class _OSQPSession:
    """One set-up :class:`osqp.OSQP` problem, updated and solved once per cycle.

    Public path: ``OSQP.update`` / ``warm_start`` / ``solve(raise_error=False)``. Fast path
    (``fast``, only on the osqp range :data:`_FAST_PATH_OSQP` and when the wrapper's compiled
    solver object has the methods it uses): the same calls on that object directly, which
    skips ~0.1 ms of the wrapper's per-cycle Python bookkeeping (a derivative cache and the
    copy of every info field into a namespace, for derivatives this class never uses). Both
    paths pass the solver the same numbers (tested: equal solutions).
    """

    def __init__(self, prob: osqp.OSQP, fast: bool = True) -> None:
        self.prob = prob
        self.infty = float(prob.constant("OSQP_INFTY"))
        raw = getattr(prob, "_solver", None) if fast and _fast_path_supported() else None
        ok = raw is not None and all(callable(getattr(raw, m, None))
                                     for m in _FAST_PATH_METHODS)
        self._raw = raw if ok else None

    @property
    def fast(self) -> bool:
        """Whether the per-cycle calls go to the compiled solver object directly."""
        return self._raw is not None

    def update(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, Ax: np.ndarray) -> None:
        """New ``q``, bounds and constraint values (``lo`` / ``hi`` may be clipped in place
        to OSQP's infinity, as ``OSQP.update`` does)."""
        raw = self._raw
        if raw is None:
            self.prob.update(q=q, l=lo, u=hi, Ax=Ax)
            return
        big = self.infty
        raw.update_data_vec(q=q, l=np.maximum(lo, -big, out=lo), u=np.minimum(hi, big, out=hi))
        raw.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)

    def update_cost(self, Px: np.ndarray) -> None:
        """New values of the cost matrix P (its upper triangle's CSC data, same pattern)."""
        if self._raw is None:
            self.prob.update(Px=Px)
        else:
            self._raw.update_data_mat(P_x=Px, P_i=None, A_x=None, A_i=None)

    def warm_start(self, x: np.ndarray, y: np.ndarray) -> None:
        (self._raw or self.prob).warm_start(x, y)

    def solve(self) -> tuple[object, np.ndarray, np.ndarray]:
        """Solve; returns (info with ``status_val``, ``status``, ``iter``, ``prim_res``,
        ``dual_res``, ``obj_val``; x copied; y copied)."""
        raw = self._raw
        if raw is None:
            res = self.prob.solve(raise_error=False)
            return res.info, np.array(res.x, dtype=float), np.array(res.y, dtype=float)
        raw.solve()
        sol = raw.solution
        return raw.info, np.array(sol.x, dtype=float), np.array(sol.y, dtype=float)


class TubeMPC:
    """The fixed-pattern OSQP problem of Plan A (built once, updated every cycle).

    Build with :class:`MPCConfig`; call :meth:`solve` with a :class:`QPData` every cycle.
    The OSQP setup happens at construction, on the pattern with placeholder data (the
    symbolic factorisation, once); every :meth:`solve` only ``update``s the vectors and ``Ax``
    in place, which redoes the scaling, the constraint types and the numeric factorisation on
    that cycle's data (the first solve equals a fresh setup's). The per-cycle calls go
    through :class:`_OSQPSession`: OSQP's public API, or on the pinned osqp range its
    compiled solver object directly (``fast_path``; False forces the public API).
    """

    def __init__(self, cfg: MPCConfig | None = None, *, fast_path: bool = True) -> None:
        self.cfg = cfg = cfg or MPCConfig()
        N, M = cfg.N, cfg.max_extra_rows
        self.nb = len(cfg.box_states)
        self._extra_cols = np.asarray(cfg.extra_states, dtype=int)
        self._extra_off = np.setdiff1d(np.arange(NX), self._extra_cols)
        pat = (np.ones((NX, NX + NU), dtype=bool) if cfg.dynamics_pattern is None
               else np.asarray(cfg.dynamics_pattern, dtype=bool))
        # flat indices into A (N, 7, 7) and B (N, 7, 2) raveled: kept entries, left-out ones
        step = np.arange(N)[:, None]
        self._dyn_in = tuple((NX * w * step + np.flatnonzero(blk)).ravel()
                             for w, blk in ((NX, pat[:, :NX]), (NU, pat[:, NX:])))
        self._dyn_out = tuple((name, (NX * w * step + np.flatnonzero(~blk)).ravel())
                              for name, w, blk in (("A", NX, pat[:, :NX]), ("B", NU, pat[:, NX:]))
                              if not blk.all())
        # variable offsets
        self.ox = 0
        self.ou = NX * (N + 1)
        self.ose = self.ou + NU * N
        self.osc = self.ose + N
        self.osx = self.osc + N
        self.n = self.osx + (N if M else 0)
        self._build_pattern()
        self._P = self._build_cost_matrix()
        self._build_templates()
        self._shapes = (
            ("x_init", (NX,)), ("A", (N, NX, NX)), ("B", (N, NX, NU)), ("c", (N, NX)),
            ("x_ref", (N + 1, NX)), ("u_lb", (N, NU)), ("u_ub", (N, NU)), ("u_prev", (NU,)),
            ("du_max", (NU,)), ("steer_lag_max", (N,)), ("e1_left", (N,)), ("e1_right", (N,)),
            ("cbf_left", (N,)), ("cbf_right", (N,)), ("box_lb", (N, self.nb)),
            ("box_ub", (N, self.nb)))
        self._layout = np.array([self.ox, self.ou, self.r_dyn, self.r_init, self.r_u,
                                 self.r_rate, self.r_lag, self.r_box, self.r_e1, self.r_cbf,
                                 self.r_extra, self._nconst], dtype=np.int64)
        S = MODEL.index.S
        self._s_box = cfg.box_states.index(S) if S in cfg.box_states else -1
        out = dict(self._dyn_out)
        self._dyn_out_idx = tuple(out.get(name, _NO_INDEX) for name in ("A", "B"))
        self._prob = self._setup()
        self._osqp = _OSQPSession(self._prob, fast=fast_path)
        kernel = compiled_qp_vectors()
        if kernel is not None:   # compiled (or loaded from numba's cache) now, not in a cycle
            self._compiled_data(kernel, self._placeholder())
        self._time_limit = cfg.time_limit
        self._rate_weight = tuple(float(r) for r in cfg.R_rate)
        self._rate_cache: tuple[np.ndarray, np.ndarray] | None = None
        self._y_prev: np.ndarray | None = None
        self._shift_maps: dict[int, np.ndarray] = {}

    # --- pattern --------------------------------------------------------------------------
    def _xi(self, k: int | np.ndarray, i: int | np.ndarray) -> np.ndarray:
        return self.ox + NX * np.asarray(k) + np.asarray(i)

    def _ui(self, k: int | np.ndarray, j: int | np.ndarray) -> np.ndarray:
        return self.ou + NU * np.asarray(k) + np.asarray(j)

    def _build_pattern(self) -> None:
        cfg = self.cfg
        N, M, lam, dt = cfg.N, cfg.max_extra_rows, cfg.cbf_lambda, cfg.dt
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []
        r = 0

        def add(rr, cc, vv) -> None:
            rr, cc = np.broadcast_arrays(np.asarray(rr), np.asarray(cc))
            rows.append(rr.ravel())
            cols.append(cc.ravel())
            vals.append(np.broadcast_to(np.asarray(vv, dtype=float), rr.shape).ravel().copy())

        k = np.arange(N)
        # dynamics: x_{k+1} - A_k x_k - B_k u_k = c_k   (rows 7k + i)
        self.r_dyn = r
        i = np.arange(NX)
        add(r + NX * k[:, None] + i[None, :], self._xi(k[:, None] + 1, i[None, :]), 1.0)
        # variable blocks appended later in a fixed order: -A, -B, extra
        # (the entries of cfg.dynamics_pattern only, step-major)
        keep_A, keep_B = self._dyn_in
        kk, ii, jj = np.meshgrid(k, i, i, indexing="ij")             # (N, 7, 7)
        self._var_A = ((r + NX * kk + ii).ravel()[keep_A], self._xi(kk, jj).ravel()[keep_A])
        kk2, ii2, jj2 = np.meshgrid(k, i, np.arange(NU), indexing="ij")  # (N, 7, 2)
        self._var_B = ((r + NX * kk2 + ii2).ravel()[keep_B], self._ui(kk2, jj2).ravel()[keep_B])
        r += NX * N
        # initial condition
        self.r_init = r
        add(r + i, self._xi(0, i), 1.0)
        r += NX
        # input box
        self.r_u = r
        add(r + np.arange(NU * N), self.ou + np.arange(NU * N), 1.0)
        r += NU * N
        # input rate: row (k, j): u_k,j - u_{k-1},j
        self.r_rate = r
        add(r + np.arange(NU * N), self.ou + np.arange(NU * N), 1.0)
        add(r + NU + np.arange(NU * (N - 1)), self.ou + np.arange(NU * (N - 1)), -1.0)
        r += NU * N
        # steering lag rows: delta_k - delta_a(x_k)
        self.r_lag = r
        add(r + k, self._ui(k, 0), 1.0)
        add(r + k, self._xi(k, MODEL.index.DELTA), -1.0)
        r += N
        # state box on x_1..x_N
        self.r_box = r
        if self.nb:
            bs = np.asarray(cfg.box_states)
            add(r + self.nb * k[:, None] + np.arange(self.nb)[None, :],
                self._xi(k[:, None] + 1, bs[None, :]), 1.0)
        r += self.nb * N
        # soft e1 bounds on x_1..x_N: e1 - σ ≤ left ; e1 + σ ≥ -right
        self.r_e1 = r
        e1c = self._xi(k + 1, MODEL.index.E1)
        add(r + 2 * k, e1c, 1.0)
        add(r + 2 * k, self.ose + k, -1.0)
        add(r + 2 * k + 1, e1c, 1.0)
        add(r + 2 * k + 1, self.ose + k, 1.0)
        r += 2 * N
        # soft lane CBF, steps 0..N-1: h = e1_k + (λ - 1/dt)/λ² ė1_k + 1/(dt λ²) ė1_{k+1}
        self.r_cbf = r
        coef = np.array([1.0, (lam - 1.0 / dt) / lam**2, 1.0 / (dt * lam**2)])
        for side, sgn in ((0, -1.0), (1, 1.0)):
            rr = r + 2 * k + side
            add(rr, self._xi(k, MODEL.index.E1), coef[0])
            add(rr, self._xi(k, MODEL.index.DE1), coef[1])
            add(rr, self._xi(k + 1, MODEL.index.DE1), coef[2])
            add(rr, self.osc + k, sgn)
        r += 2 * N
        # extra rows (k = 1..N, j < M): a·x_k - σ ≤ b
        self.r_extra = r
        if M:
            ie = np.asarray(cfg.extra_states, dtype=int)
            ke, je, ie = np.meshgrid(k, np.arange(M), ie, indexing="ij")  # (N, M, n_extra)
            self._var_E = (r + M * ke + je, self._xi(ke + 1, ie))
            add(r + M * k[:, None] + np.arange(M)[None, :], self.osx + k[:, None], -1.0)
        r += M * N
        # slacks >= 0
        self.r_slack = r
        ns = self.n - self.ose
        add(r + np.arange(ns), self.ose + np.arange(ns), 1.0)
        r += ns
        self.m = r

        const_rows, const_cols = np.concatenate(rows), np.concatenate(cols)
        self._const_vals = np.concatenate(vals)
        var_rows = [self._var_A[0].ravel(), self._var_B[0].ravel()]
        var_cols = [self._var_A[1].ravel(), self._var_B[1].ravel()]
        if M:
            var_rows.append(self._var_E[0].ravel())
            var_cols.append(self._var_E[1].ravel())
        all_rows = np.concatenate([const_rows, *var_rows])
        all_cols = np.concatenate([const_cols, *var_cols])
        nnz = all_rows.size
        # CSC with placeholder values = COO index + 1, to recover the permutation
        tag = sp.csc_matrix((np.arange(1, nnz + 1, dtype=float), (all_rows, all_cols)),
                            shape=(self.m, self.n))
        tag.sort_indices()
        if tag.nnz != nnz:
            raise ConfigError("internal: duplicate entries in the MPC constraint pattern")
        self._perm = tag.data.astype(np.int64) - 1           # csc position -> coo entry
        self._A_indices, self._A_indptr = tag.indices.copy(), tag.indptr.copy()
        self._coo_vals = np.zeros(nnz)
        self._coo_vals[: self._const_vals.size] = self._const_vals
        self._nconst = self._const_vals.size

    def _build_cost_matrix(self, R_rate: Sequence[float] | None = None) -> sp.csc_matrix:
        cfg = self.cfg
        N = cfg.N
        P = sp.lil_matrix((self.n, self.n))
        Q = np.diag(cfg.Q)
        w = cfg.stage_factors()
        for k in range(N):
            s = self._xi(k, 0)
            P[s:s + NX, s:s + NX] = 2.0 * w[k] * Q
        s = self._xi(N, 0)
        P[s:s + NX, s:s + NX] = 2.0 * w[N] * cfg.terminal_weight()
        R, Rd = np.asarray(cfg.R), np.asarray(cfg.R_rate if R_rate is None else R_rate)
        for k in range(N):
            for j in range(NU):
                a = self._ui(k, j)
                diag = 2.0 * (R[j] + Rd[j] * (2.0 if k < N - 1 else 1.0))
                P[a, a] = diag
                if k < N - 1:
                    b = self._ui(k + 1, j)
                    P[a, b] = -2.0 * Rd[j]
                    P[b, a] = -2.0 * Rd[j]
        ns_lat = 2 * N
        lat = np.arange(self.ose, self.ose + ns_lat)
        P[lat, lat] = 2.0 * cfg.slack_l2
        ext = np.arange(self.osx, self.n)
        if ext.size:
            P[ext, ext] = 2.0 * cfg.extra_slack_l2
        return sp.triu(P.tocsc(), format="csc")

    def _build_templates(self) -> None:
        """Constant parts of q, l, u (filled once; :meth:`matrices` copies and fills in)."""
        cfg = self.cfg
        N, M = cfg.N, cfg.max_extra_rows
        w = cfg.stage_factors()
        self._Q2 = -2.0 * w[:N, None] * np.asarray(cfg.Q, dtype=float)[None, :]
        self._QN2 = -2.0 * w[N] * cfg.terminal_weight()
        self._Rd2 = -2.0 * np.asarray(cfg.R_rate, dtype=float)
        q = np.zeros(self.n)
        q[self.ose:self.osx] = cfg.slack_l1
        q[self.osx:] = cfg.extra_slack_l1
        lo = np.zeros(self.m)
        hi = np.zeros(self.m)
        a = self.r_e1
        lo[a:a + 2 * N:2], hi[a + 1:a + 2 * N:2] = -_INF, _INF
        a = self.r_cbf
        lo[a:a + 2 * N:2], hi[a + 1:a + 2 * N:2] = -_INF, _INF
        a = self.r_extra
        lo[a:a + M * N], hi[a:a + M * N] = -_INF, _INF
        lo[self.r_slack:], hi[self.r_slack:] = 0.0, _INF
        self._q0, self._lh0 = q, np.stack([lo, hi])

    def _setup(self) -> osqp.OSQP:
        """OSQP on the pattern: constant entries, zero variable blocks, template q, l, u."""
        cfg = self.cfg
        A = sp.csc_matrix((self._coo_vals.take(self._perm), self._A_indices, self._A_indptr),
                          shape=(self.m, self.n))
        prob = osqp.OSQP()
        extra = {"time_limit": cfg.time_limit} if cfg.time_limit > 0 else {}
        prob.setup(self._P, self._q0, A, self._lh0[0], self._lh0[1], warm_starting=True,
                   polishing=False, verbose=False, eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel,
                   max_iter=cfg.max_iter, check_termination=cfg.check_termination, rho=cfg.rho,
                   adaptive_rho=cfg.adaptive_rho, adaptive_rho_interval=25,
                   adaptive_rho_tolerance=cfg.adaptive_rho_tolerance,
                   scaling=cfg.scaling, **extra)
        return prob

    def _dual_shift_map(self, shift: int) -> np.ndarray:
        """Row permutation moving each per-step constraint block ``shift`` steps earlier
        (the last step repeated into the tail; initial-condition rows kept)."""
        N = self.cfg.N
        shift = min(shift, N - 1)
        if shift not in self._shift_maps:
            idx = np.arange(self.m)
            ns = self.n - self.ose
            blocks = [(self.r_dyn, NX), (self.r_u, NU), (self.r_rate, NU), (self.r_lag, 1),
                      (self.r_box, self.nb), (self.r_e1, 2), (self.r_cbf, 2),
                      (self.r_extra, self.cfg.max_extra_rows)]
            blocks += [(self.r_slack + j * N, 1) for j in range(ns // N)]
            src = np.minimum(np.arange(N) + shift, N - 1)
            for r0, w in blocks:
                if w:
                    rows = r0 + w * np.arange(N)[:, None] + np.arange(w)[None, :]
                    idx[rows] = r0 + w * src[:, None] + np.arange(w)[None, :]
            self._shift_maps[shift] = idx
        return self._shift_maps[shift]

    # --- per-cycle data -------------------------------------------------------------------
    def _check(self, d: QPData) -> None:
        N, M = self.cfg.N, self.cfg.max_extra_rows
        shapes = self._shapes
        if d.extra_A is not None:
            shapes += (("extra_A", (N, M, NX)), ("extra_b", (N, M)))
        for name, shape in shapes:
            v = getattr(d, name)
            got = v.shape if type(v) is np.ndarray else np.shape(v)
            if got != shape:
                raise ConfigError(f"QPData.{name} has shape {got}, expected {shape}")
        if d.extra_A is not None and np.any(d.extra_A[:, :, self._extra_off]):
            raise ConfigError(f"QPData.extra_A weighs states outside MPCConfig.extra_states "
                              f"{self.cfg.extra_states}")

    def _left_out_finite(self, d: QPData) -> bool:
        """True when the A / B entries outside ``cfg.dynamics_pattern`` are zero, False when one
        is not finite; :class:`ConfigError` when one is a finite nonzero (data the QP would
        drop)."""
        finite = True
        for name, idx in self._dyn_out:
            w = np.reshape(getattr(d, name), -1).take(idx)
            if w.any():
                if np.isfinite(w).all():
                    raise ConfigError(f"QPData.{name} has nonzero entries outside "
                                      f"MPCConfig.dynamics_pattern")
                finite = False
        return finite

    def matrices(self, d: QPData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Assemble (Ax, q, l, u) of the QP for ``d`` (Ax in the fixed CSC order)."""
        Ax, q, lh = self._assemble(d)
        return Ax, q, lh[0], lh[1]

    def _assemble(self, d: QPData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Ax, q, lh): new arrays each call; ``lh`` (2, m) stacks the bounds l and u."""
        cfg = self.cfg
        N, M = cfg.N, cfg.max_extra_rows
        v = self._coo_vals
        o = self._nconst
        for blk, keep in zip((d.A, d.B), self._dyn_in):
            np.negative(np.reshape(blk, -1).take(keep), out=v[o:o + keep.size])
            o += keep.size
        if M:
            v[o:] = 0.0 if d.extra_A is None else d.extra_A[:, :, self._extra_cols].reshape(-1)
        Ax = v.take(self._perm)

        q = self._q0.copy()
        xr = d.x_ref
        np.multiply(self._Q2, xr[:N], out=q[self.ox:self.ox + NX * N].reshape(N, NX))
        a = self.ox + NX * N          # x_N
        q[a:a + NX] = self._QN2 @ xr[N]
        q[self.ou:self.ou + NU] = self._Rd2 * d.u_prev

        lh = self._lh0.copy()
        lo, hi = lh
        a, b = self.r_dyn, self.r_init
        lh[:, a:b] = np.reshape(d.c, -1)
        lh[:, b:b + NX] = d.x_init
        a = self.r_u
        lo[a:a + NU * N], hi[a:a + NU * N] = d.u_lb.reshape(-1), d.u_ub.reshape(-1)
        a = self.r_rate
        du = np.asarray(d.du_max, dtype=float)
        lo[a:a + NU * N].reshape(N, NU)[:] = -du
        hi[a:a + NU * N].reshape(N, NU)[:] = du
        lo[a:a + NU] += d.u_prev
        hi[a:a + NU] += d.u_prev
        a = self.r_lag
        lo[a:a + N], hi[a:a + N] = -d.steer_lag_max, d.steer_lag_max
        a = self.r_box
        lo[a:a + self.nb * N], hi[a:a + self.nb * N] = d.box_lb.reshape(-1), d.box_ub.reshape(-1)
        a = self.r_e1
        hi[a:a + 2 * N:2], lo[a + 1:a + 2 * N:2] = d.e1_left, -d.e1_right
        a = self.r_cbf
        hi[a:a + 2 * N:2], lo[a + 1:a + 2 * N:2] = d.cbf_left, -d.cbf_right
        if d.extra_b is not None:
            hi[self.r_extra:self.r_extra + M * N] = d.extra_b.reshape(-1)
        return Ax, q, lh

    def _relative_to_start(self, d: QPData) -> tuple[QPData, float]:
        """``d`` translated along progress so that ``x_init``'s s is 0, and that s (m).

        Exact for any data: with ``s = s' + s0``, ``x_{k+1} = A_k x_k + B_k u_k + c_k`` becomes
        ``x'_{k+1} = A_k x'_k + B_k u_k + c_k + s0 (A_k e_s − e_s)`` (no change when s only
        integrates, as in Plan A's model); the cost sees ``x − x_ref`` and the boxes and extra
        rows move with s."""
        S = MODEL.index.S
        s0 = float(d.x_init[S])
        if s0 == 0.0 or not abs(s0) < _HUGE:   # a diverged s is refused by the sanity check
            return d, 0.0
        x_init = d.x_init.copy()
        x_init[S] = 0.0
        x_ref = d.x_ref.copy()
        x_ref[:, S] -= s0
        c = d.c + s0 * d.A[:, :, S]
        c[:, S] -= s0
        box_lb, box_ub = d.box_lb, d.box_ub
        if S in self.cfg.box_states:
            j = self.cfg.box_states.index(S)
            box_lb, box_ub = box_lb.copy(), box_ub.copy()
            box_lb[:, j] -= s0
            box_ub[:, j] -= s0
        extra_b = None if d.extra_b is None else d.extra_b - s0 * d.extra_A[:, :, S]
        return replace(d, x_init=x_init, x_ref=x_ref, c=c, box_lb=box_lb, box_ub=box_ub,
                       extra_b=extra_b), s0

    def _placeholder(self) -> QPData:
        """Zero data of this QP's shapes, with extra rows when it has them."""
        N, M = self.cfg.N, self.cfg.max_extra_rows
        data = {name: np.zeros(shape) for name, shape in self._shapes}
        if M:
            data.update(extra_A=np.zeros((N, M, NX)), extra_b=np.zeros((N, M)))
        return QPData(**data)

    def _numpy_data(self, d: QPData) -> tuple[np.ndarray, np.ndarray, np.ndarray, float,
                                              QPRefusal | None]:
        """``(Ax, q, lh, s0, refusal)`` of :meth:`solve`: the data posed relative to the start
        (:meth:`_relative_to_start`, ``s0``) and assembled, and why OSQP must not see them
        (None: it may); :class:`ConfigError` from :meth:`_left_out_finite`."""
        rel, s0 = self._relative_to_start(d)
        Ax, q, lh = self._assemble(rel)
        lo, hi = lh
        if not (_sane(Ax) and _sane(q) and _sane(lh, allow_inf=True)
                and self._left_out_finite(d)):
            return Ax, q, lh, s0, QPRefusal.NON_FINITE_DATA
        if lo.max() == _INF or hi.min() == -_INF or (lo > hi).any():
            return Ax, q, lh, s0, QPRefusal.EMPTY_BOUNDS
        return Ax, q, lh, s0, None

    def _compiled_data(self, kernel, d: QPData) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                         float, QPRefusal | None]:
        """:meth:`_numpy_data` in one compiled call
        (:func:`dartmpc.control.model.kernels.qp_vectors`: the same arithmetic, the same
        checks in the same order); equal arrays, refusals and errors (tested)."""
        from dartmpc.control.model import kernels as kn

        S, N = MODEL.index.S, self.cfg.N
        s0 = float(d.x_init[S])
        rel = s0 != 0.0 and abs(s0) < _HUGE
        if not rel:
            s0 = 0.0
        xN = np.array(d.x_ref[N], dtype=float)
        xN[S] -= s0
        f = np.ascontiguousarray
        if d.extra_A is None:
            extra_A, extra_b = _NO_EXTRA_A, _NO_EXTRA_B
        else:
            extra_A, extra_b = f(d.extra_A, dtype=float), f(d.extra_b, dtype=float)
        Ax = np.empty(self._perm.size)
        q = self._q0.copy()
        lh = self._lh0.copy()
        flags = kernel(
            f(d.x_init, dtype=float), f(d.A, dtype=float), f(d.B, dtype=float),
            f(d.c, dtype=float), f(d.x_ref, dtype=float), f(d.u_lb, dtype=float),
            f(d.u_ub, dtype=float), f(d.u_prev, dtype=float), f(d.du_max, dtype=float),
            f(d.steer_lag_max, dtype=float), f(d.e1_left, dtype=float),
            f(d.e1_right, dtype=float), f(d.cbf_left, dtype=float), f(d.cbf_right, dtype=float),
            f(d.box_lb, dtype=float), f(d.box_ub, dtype=float), extra_A, extra_b,
            self._QN2 @ xN, rel, s0, self._s_box, *self._dyn_in, *self._dyn_out_idx,
            self._extra_cols, self._layout, self._Q2, self._Rd2, self._coo_vals, self._perm,
            Ax, q, lh[0], lh[1])
        refusal = None
        if flags & (kn.QP_AX | kn.QP_Q | kn.QP_BOUNDS):
            refusal = QPRefusal.NON_FINITE_DATA
        elif flags & (kn.QP_OUT_A | kn.QP_OUT_B):
            name = "A" if flags & kn.QP_OUT_A else "B"
            raise ConfigError(f"QPData.{name} has nonzero entries outside "
                              f"MPCConfig.dynamics_pattern")
        elif flags & kn.QP_OUT_NONFINITE:
            refusal = QPRefusal.NON_FINITE_DATA
        elif flags & kn.QP_EMPTY:
            refusal = QPRefusal.EMPTY_BOUNDS
        return Ax, q, lh, s0, refusal

    # --- solve ----------------------------------------------------------------------------
    def reset_warm_start(self) -> None:
        """Forget the previous solve's multipliers: the next warm start's dual is zero."""
        self._y_prev = None

    @property
    def rate_weight(self) -> tuple[float, float]:
        """The weights of the command changes in force (``MPCConfig.R_rate`` until
        :meth:`set_rate_weight`)."""
        return self._rate_weight

    def set_rate_weight(self, R_rate: Sequence[float]) -> None:
        """Weigh the command changes by ``R_rate`` (per input, >= 0) from the next solve on:
        the cost matrix's values and the ``u_-1`` term of ``q`` change, its pattern not (a
        weight 0 where ``MPCConfig.R_rate`` has none > 0 keeps explicit zeros); the warm
        start is kept. OSQP refactorises the KKT system every solve anyway (new ``Ax``), so
        a changed weight costs no extra factorisation. :class:`ConfigError` on a weight that
        is negative or not finite, or > 0 where ``MPCConfig.R_rate``'s is 0 (not in the
        pattern)."""
        Rd = tuple(float(r) for r in R_rate)
        if Rd == self._rate_weight:
            return
        if len(Rd) != NU or not all(math.isfinite(r) and r >= 0.0 for r in Rd):
            raise ConfigError(f"R_rate must be {NU} finite weights >= 0, got {R_rate!r}")
        if any(r > 0.0 and r0 == 0.0 for r, r0 in zip(Rd, self.cfg.R_rate)):
            raise ConfigError(f"R_rate {Rd} weighs an input whose MPCConfig.R_rate is 0 "
                              f"(outside the cost matrix's pattern)")
        # P is affine in R_rate on the pattern of cfg.R_rate: P(Rd) = P(0) + Σ_j Rd_j P_j
        base, unit = self._rate_basis()
        Px = base + unit @ np.asarray(Rd)
        self._osqp.update_cost(Px)
        self._P = sp.csc_matrix((Px, self._P.indices, self._P.indptr), shape=self._P.shape)
        self._Rd2 = -2.0 * np.asarray(Rd, dtype=float)
        self._rate_weight = Rd

    def _rate_basis(self) -> tuple[np.ndarray, np.ndarray]:
        """(P's CSC values at R_rate 0 (nnz,), their change per unit of R_rate (nnz, NU)) on
        the pattern of the matrix built with ``MPCConfig.R_rate``."""
        if self._rate_cache is None:
            P0 = self._P   # OSQP's order of the values (the set-up matrix's pattern)
            rows = P0.indices
            cols = np.repeat(np.arange(P0.shape[1]), np.diff(P0.indptr))

            def on_pattern(Rd: tuple[float, float]) -> np.ndarray:
                M = self._build_cost_matrix(Rd).tocsr()
                if M.nnz > P0.nnz:
                    raise ConfigError("internal: rate weights outside the cost pattern")
                return np.asarray(M[rows, cols]).ravel()

            base = on_pattern((0.0, 0.0))
            unit = np.column_stack([on_pattern(tuple(float(i == j) for i in range(NU))) - base
                                    for j in range(NU)])
            self._rate_cache = (base, unit)
        return self._rate_cache

    def solve(self, d: QPData, warm_x: np.ndarray | None = None,
              warm_u: np.ndarray | None = None, warm_shift: int = 0,
              time_limit: float | None = None) -> MPCSolution:
        """Solve one cycle. ``warm_x`` (N+1, 7) / ``warm_u`` (N, 2) warm-start the primal.

        ``warm_shift``: steps of ``dt`` from the grid of the previous successful solve to this
        one; its dual (multipliers) warm-starts this solve moved by that many steps per
        constraint block (0: as it is). ``time_limit`` (s, > 0): OSQP's wall-clock limit for
        this solve (None: ``MPCConfig.time_limit``; 0 there = none). A solve stopped by
        ``max_iter`` or the time limit is not ok and ``capped``. Raises :class:`ConfigError`
        on mis-shaped data or a negative ``warm_shift``; solver trouble is reported through
        ``MPCSolution.ok`` / ``status`` (never raised).
        """
        self._check(d)
        if warm_shift < 0:
            raise ConfigError(f"warm_shift must be >= 0, got {warm_shift}")
        kernel = compiled_qp_vectors()
        if kernel is not None and (d.extra_A is None) == (d.extra_b is None):
            Ax, q, lh, s0, refusal = self._compiled_data(kernel, d)
        else:
            Ax, q, lh, s0, refusal = self._numpy_data(d)
        if refusal is not None:
            # OSQP rejects empty bounds (printing to stdout) and would solve the stale problem
            self._y_prev = None
            return MPCSolution.refused(refusal)
        lo, hi = lh
        t0 = time.perf_counter()
        limit = self.cfg.time_limit if time_limit is None else float(time_limit)
        if limit != self._time_limit:
            self._prob.update_settings(time_limit=limit if limit > 0 else _NO_TIME_LIMIT)
            self._time_limit = limit
        session = self._osqp
        session.update(q, lo, hi, Ax)
        if warm_x is not None and warm_u is not None:
            z = np.zeros(self.n)
            z[self.ox:self.ou] = np.asarray(warm_x).reshape(-1)
            z[self.ox + MODEL.index.S:self.ou:NX] -= s0
            z[self.ou:self.ose] = np.asarray(warm_u).reshape(-1)
            y = self._y_prev
            if y is None:     # not OSQP's last iterate: a failed or unrelated solve's
                y = np.zeros(self.m)
            elif warm_shift:
                y = y.take(self._dual_shift_map(warm_shift))
            session.warm_start(z, y)
        info, z, y = session.solve()
        solve_ms = (time.perf_counter() - t0) * 1e3
        st = SolverStatus(int(info.status_val))
        ok = st is SolverStatus.OSQP_SOLVED or (
            st is SolverStatus.OSQP_SOLVED_INACCURATE
            and max(info.prim_res, info.dual_res) < self.cfg.inaccurate_ok)
        if ok and not (math.isfinite(float(np.add.reduce(z))) or np.isfinite(z).all()):
            ok = False   # (a finite sum: every entry finite; else each entry decides)
        if not ok:
            self._y_prev = None
            return MPCSolution(False, st, None, None, int(info.iter), solve_ms,
                               capped=st in _CAPPED_STATUSES, message=str(info.status))
        self._y_prev = y
        slacks = z[self.ose:]
        z[self.ox + MODEL.index.S:self.ou:NX] += s0
        return MPCSolution(
            True, st,
            z[self.ox:self.ou].reshape(self.cfg.N + 1, NX),
            z[self.ou:self.ose].reshape(self.cfg.N, NU),
            int(info.iter), solve_ms,
            slack_max=float(max(0.0, slacks.max(initial=0.0))),
            soft_active=int(np.count_nonzero(slacks > self.cfg.soft_tol)),
            extra_soft_active=int(np.count_nonzero(z[self.osx:] > self.cfg.soft_tol)),
            objective=float(info.obj_val),
            message=str(info.status),
        )
