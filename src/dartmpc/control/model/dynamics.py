"""The controller's error-state model (paper eq. "dynamic_eqn", derived from Rajamani ch. 2).

State ``x = [e1, ė1, e2, ė2, v_x, s, δ_a]``, input ``u = [δ, p]`` (the roles, parameters and
right-hand side are declared once in :mod:`dartmpc.control.model.declaration`; this module
holds their numpy and scalar forms, the generated linearisation's use, the discretisation and
the rollout):

- ``e1`` lateral offset from the reference line (m, + left), ``ė1`` its rate (m/s);
- ``e2 = ψ − ψ_ref(s)`` heading error (rad), ``ė2 = r − ψ̇_des`` (rad/s) with the road yaw rate
  ``ψ̇_des = V κ``;
- ``v_x`` longitudinal body speed (m/s), ``s`` arc length along the reference (m);
- ``δ_a`` actual (lagged) front steering angle (rad); ``δ`` the steering command (rad),
  ``p`` the pedal in [-1, 1].

Implemented dynamics (``Cf``, ``Cr`` are **per-axle** linear cornering stiffnesses, N/rad, i.e.
Rajamani's ``2 C_αf``, ``2 C_αr``; ``V = max(v_x, 1 m/s)`` is the speed used in the lateral
dynamics; ``a = Cf + Cr``, ``b = Cf lf − Cr lr``, ``c = Cf lf² + Cr lr²``)::

    d e1  = ė1
    d ė1  = (−a ė1 / V + a e2 − b ė2 / V + Cf δ_a) / m − (b / m + V²) κ
    d e2  = ė2
    d ė2  = (−b ė1 / V + b e2 − c ė2 / V + Cf lf δ_a) / Iz − c κ / Iz
    d v_x = K_p p − K_f v_x
    d s   = (v_x − ė1 sin e2) / (cos e2 · max(1 − κ e1, 0.05))
    d δ_a = K_δ (δ − δ_a)

Differences from the printed matrix of the paper, each a typo there (checked against the
derivation ``m(ë1 + V ψ̇_des) = F_yf + F_yr``, ``Iz (ë2 + ψ̈_des) = lf F_yf − lr F_yr``):

- the ``δ_a`` term of the ë2 row (``Cf lf δ_a / Iz``) is missing in the paper: included;
- the ë1 row's ``δ_a`` gain is printed as ``2·2C_f/m``; the derivation gives ``2C_αf/m``
  (= ``Cf/m`` per axle): implemented;
- the ë1 row's ``ė2`` coefficient is printed with the opposite sign; the derivation gives
  ``−(2C_αf lf − 2C_αr lr)/(m V)``: implemented;
- ``ṡ`` is printed as ``v_x − ė1 e2``; the exact Frenet kinematics with
  ``v_y = (ė1 − v_x sin e2)/cos e2`` give ``ṡ = (v_x cos e2 − v_y sin e2)/(1 − κ e1)
  = (v_x − ė1 sin e2)/(cos e2 (1 − κ e1))``, whose small-angle form is the paper's expression
  divided by ``1 − κ e1``: the exact form is implemented (``1 − κ e1`` floored at 0.05).

Saturating tyres (``ControllerParams.Fyf_max``, ``Fyr_max``, ``shape_f``, ``shape_r`` set,
identified on the plant): the axle forces ``Cf α_f``, ``Cr α_r`` above become magic-formula
forces ``F(α)`` with the same zero-slip stiffnesses (:func:`axle_force`)
of the small-angle slip angles of :func:`slip_angles`; the linearisation then uses each
axle's slope at the linearisation point (``a, b, c`` and the ``δ_a`` gains from the slopes) and
the tangent lines' offsets ``F − F' α`` enter the affine term. Without them the rows above are
the paper's model exactly.

Combined slip (``ControllerParams.h_cg``, ``drive_front_share``, ``brake_front_share`` set from
the spec sheet, with saturating tyres): the planned pedal's longitudinal force ``m K_p p``
moves load between the axles (``Fz ∝ 1 ∓ h_cg K_p p / (g l)``) and takes its share of each
axle's friction ellipse, so each axle's whole lateral curve is scaled,
``F(α, p) = λ(p) F(α)``, ``λ = sqrt(max(ρ² − X², (0.1 ρ)²))`` with ``ρ`` the load ratio and ``X``
the axle's longitudinal force over its static peak (:func:`combined_scales`) — the plant's
friction ellipse with load transfer. The pedal then enters the lateral rows: ``∂F/∂p = λ' F``.

Neglected, as in the paper: ``ψ̈_des`` (curvature changes along s and speed changes), and the
actuator's rate limit (the MPC enforces it as the linear input constraint
``|K_δ (δ − δ_a)| ≤ δ̇_max``). The pedal is linear: the identified ``K_p`` (m/s² per unit pedal)
and ``K_f`` (1/s) lump drive, brake, drag and rolling resistance.

Discretisation (:func:`discretize`): zero-order hold of the affine linearisation at
``(x̄, ū, κ)``, exact via the matrix exponential of the augmented matrix
``[[A, B, r], [0, 0, 0]]`` with ``r = f(x̄, ū) − A x̄ − B ū`` — so that
``x⁺ ≈ Ad x + Bd u + cd`` over one step ``dt`` with ``u`` held constant. ``A``, ``B`` and ``r``
are generated from the declaration's right-hand side (:func:`augmented`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

from dartmpc.angles import wrap_angle
from dartmpc.compiled import kernel_module
from dartmpc.control.model import _linearisation as _LIN
from dartmpc.control.model.declaration import (
    MODEL,
    MODEL_FIELDS,
    NUMPY_OPS,
    PACKED,
    PARAM_NAMES,
    RK4_REACH,
    SCALAR_OPS,
    V_MIN,
    ControllerParams,
    backend,
    instantiate,
    rk4_substeps,
)
from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import G

_NP = backend(NUMPY_OPS, "numpy")     # the declaration instantiated for numpy arrays
_PY = backend(SCALAR_OPS, "scalar")   # ... and for plain floats
# its generated linearisation, for numpy arrays
_NP_LIN = {name: instantiate(getattr(_LIN, name), _NP, "numpy") for name in _LIN.ENTRIES}


def slip_angles(e1d: ArrayLike, e2: ArrayLike, e2d: ArrayLike, da: ArrayLike, V: ArrayLike,
                kappa: ArrayLike, p: ControllerParams) -> tuple[NDArray, NDArray]:
    """Small-angle axle slip angles (rad) of the error model: ``α_f = δ_a − (ė1 + lf ė2)/V
    + e2 − lf κ``, ``α_r = −(ė1 − lr ė2)/V + e2 + lr κ`` (``Cf α_f + Cr α_r`` and
    ``lf Cf α_f − lr Cr α_r`` are the linear model's ë1 / ë2 force terms)."""
    return _NP["slip_angles"](*(np.asarray(v, dtype=float) for v in (e1d, e2, e2d, da, V, kappa)),
                              p.lf, p.lr)


def axle_force(alpha: ArrayLike, C: float, D: float | None, shape: float | None = None
               ) -> tuple[NDArray, NDArray]:
    """Lateral axle force (N) and the slope used for linearisation (N/rad) at slip ``alpha``.

    ``D`` None: linear tyre ``C α``. Otherwise the simplified magic formula with zero-slip
    stiffness ``C``, peak ``D`` and shape ``shape`` (:func:`dartmpc.control.model.declaration.tyre_pair`);
    the slope is floored at ``TANGENT_FLOOR · C`` (beyond the peak it would turn negative):
    a saturated axle keeps a small, conservative control authority in the linearisation.
    """
    a = np.asarray(alpha, dtype=float)
    if D is None:
        return C * a, np.full(a.shape, float(C))
    return _NP["tyre_pair"](a, C, D, shape)


def combined_scales(ped: ArrayLike, p: ControllerParams
                    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``(λ_f, λ_r, dλ_f/dp, dλ_r/dp)``: scale of each axle's lateral curve at model pedal ``p``.

    The longitudinal force ``F_x = m K_p p`` (N, + drive) transfers load,
    ``ρ_f = 1 − h_cg K_p p / (g lr)``, ``ρ_r = 1 + h_cg K_p p / (g lf)`` (floored at
    ``LOAD_FLOOR``), and takes ``X = share · m K_p |p| / F_y,max`` of the axle's ellipse
    (``share``: ``drive_front_share`` for p > 0, ``brake_front_share`` for p < 0, the rear the
    rest); ``λ = sqrt(max(ρ² − X², (ELLIPSE_FLOOR ρ)²))``. Ones (and zero slopes) without
    combined slip.

    λ has a kink at p = 0 (``|p|`` and the switch of the shares): light drive loads the rear
    axle more than it uses of it, braking unloads it and uses it, so a tangent taken at one
    side of the kink and extrapolated across it promises lateral force the axle does not have
    (``docs/tuning.md``, "Controller model"). The slopes are therefore faded linearly to zero within
    ``|p| < KINK_BAND``: there the linearisation is the pure-slip one at the scaled curve.
    """
    ped = np.asarray(ped, dtype=float)
    if not p.combined:
        one = np.ones(ped.shape)
        return one, one, np.zeros(ped.shape), np.zeros(ped.shape)
    pv, P = _kernel_params(p), PACKED
    lam_f, dlam_f = _NP["scale_pair"](ped, pv[P.LOAD_F], pv[P.GAIN_DRIVE_F], pv[P.GAIN_BRAKE_F])
    lam_r, dlam_r = _NP["scale_pair"](ped, pv[P.LOAD_R], pv[P.GAIN_DRIVE_R], pv[P.GAIN_BRAKE_R])
    return lam_f, lam_r, dlam_f, dlam_r


@lru_cache(maxsize=16)
def _combined_constants(p: ControllerParams) -> tuple[NDArray, NDArray, NDArray]:
    """(front, rear) load-ratio slopes (1 per unit pedal) and longitudinal shares of the axle
    peaks per unit pedal under drive and under braking, for :func:`combined_scales`."""
    load = np.array([-p.h_cg * p.K_p / (G * p.lr), p.h_cg * p.K_p / (G * p.lf)])
    peaks = np.array([p.Fyf_max, p.Fyr_max])
    gain_drive = np.array([p.drive_front_share, 1.0 - p.drive_front_share]) * p.m * p.K_p / peaks
    gain_brake = np.array([p.brake_front_share, 1.0 - p.brake_front_share]) * p.m * p.K_p / peaks
    for a in (load, gain_drive, gain_brake):
        a.setflags(write=False)
    return load, gain_drive, gain_brake


def f(x: ArrayLike, u: ArrayLike, kappa: ArrayLike, p: ControllerParams) -> NDArray:
    """Continuous-time ``dx/dt`` (units of x per second); broadcasts over leading axes.

    ``x`` (..., 7), ``u`` (..., 2), ``kappa`` (...) the reference curvature at ``s`` (1/m).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    kappa = np.asarray(kappa, dtype=float)
    dx, _ = _NP["rhs"](np.moveaxis(x, -1, 0), np.moveaxis(u, -1, 0), kappa, _kernel_params(p),
                       p.saturating, p.combined)
    return np.stack(np.broadcast_arrays(*dx), axis=-1)


def _f_scalar(x: NDArray, d: float, ped: float, kappa: float, p: ControllerParams) -> NDArray:
    """Same as :func:`f` for one state, in plain floats (the rollout's hot path)."""
    dx, _ = _PY["rhs"](x.tolist(), (d, ped), kappa, _scalar_params(p), p.saturating, p.combined)
    return np.array(dx)


def _variant(p: ControllerParams) -> str:
    """The tyre variant of ``p``: a key of :data:`dartmpc.control.model._linearisation.ENTRIES`."""
    return "combined" if p.combined else "saturating" if p.saturating else "linear"


def augmented(x: ArrayLike, u: ArrayLike, kappa: ArrayLike, p: ControllerParams
              ) -> tuple[NDArray, NDArray, NDArray]:
    """``([[A, B, r], [0, 0, 0]], F_f, F_r)`` at ``(x, u, κ)``: the continuous-time affine
    linearisation ``ẋ ≈ A x + B u + r`` (``A = ∂f/∂x``, ``B = ∂f/∂u``, ``r = f − A x − B u``)
    generated from the declaration (:mod:`dartmpc.control.model.generate`; the primitives'
    declared slopes where the derivative is one-sided or floored) and the lateral axle forces
    (N). Broadcasts over leading axes: ``x`` (..., 7), ``u`` (..., 2), ``kappa`` (...) →
    (..., 10, 10), (...), (...)."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    kappa = np.asarray(kappa, dtype=float)
    lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1], kappa.shape)
    name = _variant(p)
    vals = _NP_LIN[name](np.moveaxis(x, -1, 0), np.moveaxis(u, -1, 0), kappa, _kernel_params(p))
    M = np.zeros((*lead, _AUG, _AUG))
    for (i, j), v in zip(_LIN.ENTRIES[name][:-2], vals[:-2], strict=True):
        M[..., i, j] = v
    Ff, Fr = (np.broadcast_to(v, lead) for v in vals[-2:])
    return M, Ff, Fr


def jacobians(x: ArrayLike, u: ArrayLike, kappa: ArrayLike,
              p: ControllerParams) -> tuple[NDArray, NDArray]:
    """``(A, B) = (∂f/∂x, ∂f/∂u)`` of :func:`augmented`; shapes (..., 7, 7) and (..., 7, 2).

    Where ``v_x < 1 m/s`` (speed floor) or ``1 − κ e1 < 0.05`` the corresponding one-sided
    derivative (zero) is used.
    """
    M = augmented(x, u, kappa, p)[0]
    return M[..., :MODEL.nx, :MODEL.nx], M[..., :MODEL.nx, MODEL.nx:MODEL.nx + MODEL.nu]


def discretize(x: ArrayLike, u: ArrayLike, kappa: ArrayLike, p: ControllerParams,
               dt: float) -> tuple[NDArray, NDArray, NDArray]:
    """ZOH discretisation of the affine linearisation at ``(x, u, κ)`` over ``dt`` seconds.

    Returns ``(Ad, Bd, cd)`` with ``x⁺ ≈ Ad x + Bd u + cd`` (exact for the affine model);
    broadcasts over leading axes: (..., 7, 7), (..., 7, 2), (..., 7).
    """
    if not dt > 0:
        raise ConfigError(f"dt must be > 0, got {dt}")
    E = expm(augmented(x, u, kappa, p)[0] * dt)
    return _zoh_blocks(E)


_AUG = MODEL.nx + MODEL.nu + 1   # augmented [x, u, 1] dimension of the ZOH exponential


def _zoh_blocks(E: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """``(Ad, Bd, cd)``: the state, input and affine column blocks of the state rows of the
    augmented exponential ``E`` (..., ≥ nx, nx + nu + 1)."""
    nx, nu = MODEL.nx, MODEL.nu
    return E[..., :nx, :nx], E[..., :nx, nx:nx + nu], E[..., :nx, -1]


def _dynamics_pattern() -> tuple[tuple[int, ...], ...]:
    """Entries of ``[Ad | Bd]`` that can be nonzero: the structural nonzeros of the
    generated ``[A, B]`` of any tyre variant, closed under the products of the exponential."""
    M = np.eye(_AUG, dtype=bool)
    for entries in _LIN.ENTRIES.values():
        for i, j in entries[:-2]:
            M[i, j] = True
    for _ in range(_AUG):
        M = (M.astype(int) @ M.astype(int)) > 0
    return tuple(tuple(int(v) for v in row[:MODEL.nx + MODEL.nu]) for row in M[:MODEL.nx])


# Entries of the discrete dynamics [Ad | Bd] (7 × 9: states, then inputs δ, p) that can be
# nonzero at some linearisation point; the others are exact zeros of discretize_batch (roundoff
# in discretize): s drives nothing, v_x and δ_a are first-order lags of their own command, and
# e1 enters only ṡ. The MPCs leave the zeros out of their constraint matrix.
DYNAMICS_PATTERN = _dynamics_pattern()


@lru_cache(maxsize=1)
def _compiled_kernel() -> Callable[..., None] | None:
    """:func:`dartmpc.control.model.kernels.augmented_entries`, or None without numba (extra
    ``fast``); ``DARTMPC_NO_NUMBA=1`` forces the numpy path."""
    kernels = _kernels()
    return None if kernels is None else kernels.augmented_entries


@lru_cache(maxsize=1)
def _compiled_exponential() -> Callable[..., None] | None:
    """:func:`dartmpc.control.model.kernels.zoh_exponential`, or None (as :func:`_compiled_kernel`)."""
    kernels = _kernels()
    return None if kernels is None else kernels.zoh_exponential


@lru_cache(maxsize=1)
def _compiled_rollout() -> Callable[..., None] | None:
    """:func:`dartmpc.control.model.kernels.rollout_steps`, or None (as :func:`_compiled_kernel`)."""
    kernels = _kernels()
    return None if kernels is None else kernels.rollout_steps


def _kernels() -> Any:
    return kernel_module("dartmpc.control.model.kernels")


@lru_cache(maxsize=1)
def compiled_replay() -> Callable[..., None] | None:
    """:func:`dartmpc.control.model.kernels.replay_steps` (the delay shift's replay of the low-level
    law), or None (as :func:`_compiled_kernel`)."""
    kernels = _kernels()
    return None if kernels is None else kernels.replay_steps


@lru_cache(maxsize=1)
def compiled_replay_inputs() -> Callable[..., None] | None:
    """:func:`dartmpc.control.model.kernels.replay_inputs` (the delay shift's look-ups of the
    plans in force at its ticks), or None (as :func:`_compiled_kernel`)."""
    kernels = _kernels()
    return None if kernels is None else kernels.replay_inputs


@lru_cache(maxsize=1)
def compiled_shift() -> Callable[..., None] | None:
    """:func:`dartmpc.control.model.kernels.shift_predictions` (the delay shift's two
    predictions of ``full`` mode in one call), or None (as :func:`_compiled_kernel`)."""
    kernels = _kernels()
    return None if kernels is None else kernels.shift_predictions


@lru_cache(maxsize=1)
def compiled_traction_bounds() -> Callable[..., None] | None:
    """:func:`dartmpc.control.model.kernels.traction_bounds` (Plan A's traction limits), or None
    (as :func:`_compiled_kernel`)."""
    kernels = _kernels()
    return None if kernels is None else kernels.traction_bounds


@lru_cache(maxsize=1)
def compiled_qp_vectors() -> Callable[..., int] | None:
    """:func:`dartmpc.control.model.kernels.qp_vectors` (Plan A's QP data of a cycle), or None
    (as :func:`_compiled_kernel`)."""
    kernels = _kernels()
    return None if kernels is None else kernels.qp_vectors


@lru_cache(maxsize=1)
def compiled_policy_rollout() -> Callable[..., bool] | None:
    """:func:`dartmpc.control.model.kernels.policy_rollout_mlp` (Plan B's policy rollout with an MLP
    policy), or None (as :func:`_compiled_kernel`)."""
    kernels = _kernels()
    return None if kernels is None else kernels.policy_rollout_mlp


def compiled_model_args(p: ControllerParams) -> tuple[NDArray, bool, bool]:
    """``(pv, saturating, combined)``: ``p`` as the compiled kernels take it."""
    return _kernel_params(p), p.saturating, p.combined


def warm_up(p: ControllerParams, kappa: TrackCurvature | None = None) -> None:
    """Compile (or load from numba's cache) the kernels a cycle calls, for the argument types
    it calls them with: a controller does this when it is built, because with
    ``--compute-delay measured`` the first cycle's wall-clock time is its computation delay
    (a compile there, seconds, left the car without a plan long enough to leave the road).
    A no-op without the ``fast`` extra."""
    if _kernels() is None:
        return
    x = np.zeros(MODEL.nx)
    x[MODEL.index.VX] = 10.0
    u = np.zeros((1, MODEL.nu))
    rollout(x, u, 0.0, p, 0.01)
    if kappa is not None and kappa.tables is not None:
        rollout(x, u, kappa, p, 0.01)
    discretize_batch(x[None], u, np.zeros(1), p, 0.05, forces=True)
    compiled_traction_bounds()(np.zeros(1), np.zeros(1), np.zeros((1, 6)), 1.0,
                               np.empty(1), np.empty(1))
    if kappa is not None and kappa.tables is not None:
        nx = MODEL.nx
        X = np.empty((2, nx))
        compiled_replay()(x, 0.0, 0.01, 0.01, 0.0, np.zeros(1, dtype=np.int64), u,
                          np.zeros((1, 2, nx)), np.zeros((1, nx)),
                          np.array([[-np.inf, np.inf]]), np.zeros(nx), 0.0,
                          p.delta_max, -1.0, np.ones(2), -1.0, 1e-9, *kappa.tables,
                          *compiled_model_args(p), X)
        compiled_replay_inputs()(0.0, 0.01, 0.0, False, 1e-9, _WARM_UP_PLAN, u,
                                 np.zeros((1, nx)), np.zeros((1, 2, nx)), u,
                                 np.empty(1, dtype=np.int64), np.empty((1, 2)),
                                 np.empty((1, 2, nx)), np.empty((1, nx)), np.empty((1, 2)))
        compiled_shift()(0.0, x, 0.01, 0.01, 0.0, 0.01, _WARM_UP_PLAN, u, np.zeros((1, nx)),
                         np.zeros((1, 2, nx)), u, 0.0, p.delta_max, -1.0, np.ones(2), -1.0,
                         1e-9, *kappa.tables, *compiled_model_args(p), np.empty((2, nx)))


#: one buffered plan without commands (dt 1 s, no feedback): the look-ups' warm-up brakes on it
_WARM_UP_PLAN = np.array([[0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 0.0, -1.0, 0.0, -1.0]])


def linearisation_backend() -> str:
    """``"numba"`` when :func:`discretize_batch` runs the compiled kernel, else ``"numpy"``."""
    return "numpy" if _compiled_kernel() is None else "numba"



def _kernel_params(p: ControllerParams) -> NDArray:
    """``p`` packed in the order of :data:`dartmpc.control.model.declaration.PACKED` (what
    the declaration's right-hand side and the compiled kernels read); the last parameters'
    packing kept by identity (hashing the parameters for the cache costs more than a cycle's
    look-up of the same object)."""
    last = _LAST_PACKED
    if last[0] is p:
        return last[1]
    pv = _packed_params(p)
    last[0], last[1] = p, pv
    return pv


#: [parameters, their packing] of the last :func:`_kernel_params` call
_LAST_PACKED: list[Any] = [None, None]


@lru_cache(maxsize=16)
def _packed_params(p: ControllerParams) -> NDArray:
    """:func:`_kernel_params` (cached by value)."""
    values = {name: getattr(p, name) for name in MODEL_FIELDS}   # None: linear tyres
    if p.combined:
        for name, (front, rear) in zip(("load", "gain_drive", "gain_brake"),
                                       _combined_constants(p), strict=True):
            values[f"{name}_f"], values[f"{name}_r"] = front, rear
    pv = np.array([float(values.get(name) or 0.0) for name in PARAM_NAMES], dtype=float)
    pv.setflags(write=False)
    return pv


@lru_cache(maxsize=16)
def _scalar_params(p: ControllerParams) -> tuple[float, ...]:
    """:func:`_kernel_params` as plain floats (the scalar right-hand side's)."""
    return tuple(_kernel_params(p).tolist())


def discretize_batch(X: ArrayLike, U: ArrayLike, kappa: ArrayLike, p: ControllerParams,
                     dt: float, squarings: int = 3, order: int = 4, *, forces: bool = False
                     ) -> tuple[NDArray, ...]:
    """ZOH discretisation of the affine linearisation at each ``(X[k], U[k], κ_k)`` (fast path).

    Same model as :func:`discretize` (the exponential of :func:`augmented` ``· dt``),
    evaluated by scaling and squaring (``dt / 2^squarings``) with a Taylor series of degree
    ``order`` (Horner form) — batched over the horizon, the generated entries evaluated in
    the compiled loop of :mod:`dartmpc.control.model.kernels` (extra ``fast``; numpy without
    it), and with it the Taylor polynomial and squarings too
    (:func:`~dartmpc.control.model.kernels.zoh_exponential`, the same arithmetic on the 7 rows
    that are not the identity's: ~0.05 instead of ~0.1 ms per call for 30 steps); relative
    error ~1e-6 at dt = 0.05 s, 10-30× faster than :func:`discretize` (``scipy.linalg.expm``).

    Shapes: ``X`` (n, 7) (or longer: the first n rows are used), ``U`` (n, 2), ``kappa`` (n,)
    (1/m) → (n, 7, 7), (n, 7, 2), (n, 7); ``dt`` in s. With ``forces`` the lateral axle forces
    ``F_f``, ``F_r`` (n,) (N, as :func:`augmented`) at the same points follow.
    """
    if not dt > 0:
        raise ConfigError(f"dt must be > 0, got {dt}")
    U = np.asarray(U, dtype=float)
    n = U.shape[0]
    X = np.asarray(X, dtype=float)[:n]
    kap = np.asarray(kappa, dtype=float)
    h = dt / 2**squarings
    kernel = _compiled_kernel()
    if kernel is None:
        M, Ff, Fr = augmented(X, U, np.broadcast_to(kap, (n,)), p)
        M *= h
    else:
        M = np.zeros((n, _AUG, _AUG))
        F = np.empty((2, n))
        kap_n = kap if kap.shape == (n,) else np.broadcast_to(kap, (n,))
        kernel(np.ascontiguousarray(X), np.ascontiguousarray(U),
               np.ascontiguousarray(kap_n), _kernel_params(p),
               p.saturating, p.combined, h, M, F)
        Ff, Fr = F
        E = np.empty((n, MODEL.nx, _AUG))
        _compiled_exponential()(M, order, squarings, E)
        return _zoh_blocks(E) + ((Ff, Fr) if forces else ())
    # Taylor polynomial of exp(M h) of degree q = order in Horner form, scaled by q! so that no
    # step divides: G_q = q I + Mh, G_j = (q!/(j-1)!) I + Mh G_{j+1}, exp(M h) ≈ G_1 / q!
    E = M.copy()
    gamma = float(order)
    E.reshape(n, -1)[:, ::_AUG + 1] += gamma         # + γ I (strided view of the diagonals)
    for j in range(order - 1, 0, -1):
        gamma *= j
        E = M @ E
        E.reshape(n, -1)[:, ::_AUG + 1] += gamma
    E *= 1.0 / gamma
    for _ in range(squarings):
        E = E @ E
    return _zoh_blocks(E) + ((Ff, Fr) if forces else ())


def zoh_squarings(vx: ArrayLike, p: ControllerParams, dt: float, squarings: int = 3) -> int:
    """Squarings for :func:`discretize_batch` of steps of ``dt`` seconds linearised at the
    speeds ``vx`` (m/s): ``squarings``, or more where the lateral dynamics are stiffer than
    its Taylor polynomial can follow. The polynomial of degree 4 is RK4's stability function,
    so the reach is :data:`~dartmpc.control.model.declaration.RK4_REACH` over the rates'
    sum ``((C_f + C_r)/m + (l_f² C_f + l_r² C_r)/I_z) / V`` (1/s, the linear tyres' slope,
    the largest the linearisation takes) at the slowest ``V = max(v_x, V_MIN)``, as in
    :func:`~dartmpc.control.model.declaration.rk4_substeps`. Near a standstill (race car:
    below ~2.5 m/s at 0.05 s) 3 squarings gave a discrete model whose lateral block has
    spectral radius ~46 instead of 1 (entries off by 35), so every QP on it planned on a
    model exploding over the horizon (Plan B's guard at rest: 10 000 OSQP iterations,
    docs/tuning.md, "Plan B at rest"). A non-finite or empty ``vx`` counts as ``V_MIN``."""
    v = np.asarray(vx, dtype=float)
    V = float(np.min(v)) if v.size else V_MIN
    if not V > V_MIN:   # (NaN too)
        V = V_MIN
    lat = ((p.Cf + p.Cr) / p.m + (p.Cf * p.lf**2 + p.Cr * p.lr**2) / p.Iz) / V
    need = math.ceil(math.log2(max(dt * lat / RK4_REACH, 1.0)) - 1e-9)
    return max(int(squarings), need)


class TrackCurvature:
    """``κ(s)`` (1/m) of a reference Track at an unwrapped arc length ``s`` (m), as a callable
    (``reference.curvature(reference.wrap(s))``) that :func:`rollout` also evaluates inside
    its compiled loop (extra ``fast``; the spline tables of ``Track.curvature_tables``;
    ``tables`` is None for a reference without them, which then runs in Python)."""

    def __init__(self, reference: Any) -> None:
        self.reference = reference
        self.tables: tuple[NDArray, float, float, bool] | None = None
        if hasattr(reference, "curvature_tables"):
            dseg, h = reference.curvature_tables()
            self.tables = (np.ascontiguousarray(dseg, dtype=float), float(h),
                           float(reference.length), bool(reference.closed))

    def __call__(self, s: float) -> float:
        ref = self.reference
        return float(np.asarray(ref.curvature(ref.wrap(s))).reshape(-1)[0])


KappaSpec = float | ArrayLike | Callable[[float], float]
_NO_KAPPA = np.empty(0)
_NO_SPLINE = (np.zeros((1, 4, 2)), 1.0, 1.0, True)


def _kappa_at(kappa: KappaSpec, k: int, s: float) -> float:
    if callable(kappa):
        return float(kappa(s))
    arr = np.asarray(kappa, dtype=float)
    if arr.ndim == 0:
        return float(arr)
    return float(arr[min(k, arr.size - 1)])


def rollout(x0: ArrayLike, u_seq: ArrayLike, kappa: KappaSpec, p: ControllerParams, dt: float,
            *, duration: float | None = None, max_step: float = 0.01) -> NDArray:
    """Integrate the nonlinear model (fixed-step RK4) under piecewise-constant inputs.

    ``u_seq`` (N, 2): input ``k`` is held on ``[k dt, (k+1) dt)``; ``kappa``: a scalar, a
    sequence (value ``k`` used on step ``k``, the last one beyond its end) or a callable
    ``κ(s)`` evaluated at the start of each RK4 sub-step. Each step of ``dt`` is split into
    ``ceil(dt / max_step)`` RK4 sub-steps, more near a standstill where the lateral dynamics
    are stiff (:func:`~dartmpc.control.model.declaration.rk4_substeps`). With the ``fast``
    extra the loop is compiled
    (:func:`dartmpc.control.model.kernels.rollout_steps`) for a scalar or sequence ``kappa`` and for
    a :class:`TrackCurvature`; other callables run in Python (same arithmetic).

    Returns ``X`` with ``X[k]`` the state at ``k dt``: shape (N + 1, 7) when ``duration`` is None;
    otherwise the integration stops at ``duration`` seconds (≤ N dt): ``ceil(duration / dt)``
    steps, the last one fractional, ``X[-1]`` the state at exactly ``duration``.
    """
    if not dt > 0:
        raise ConfigError(f"dt must be > 0, got {dt}")
    x = np.array(x0, dtype=float).reshape(MODEL.nx)
    U = np.asarray(u_seq, dtype=float).reshape(-1, MODEL.nu)
    n = U.shape[0]
    if duration is None:
        steps = [dt] * n
    else:
        if duration < 0 or duration > n * dt + 1e-12:
            raise ConfigError(f"rollout duration {duration} s outside [0, {n * dt}] s")
        full = math.floor(duration / dt + 1e-9)
        rest = duration - full * dt
        steps = [dt] * full + ([rest] if rest > 1e-12 else [])
    X = np.empty((len(steps) + 1, MODEL.nx))
    kernel = _compiled_rollout()
    spline = isinstance(kappa, TrackCurvature) and kappa.tables is not None
    if kernel is not None and (spline or not callable(kappa)):
        if spline:
            kap, spline = _NO_KAPPA, kappa.tables
        else:
            kap, spline = np.asarray(kappa, dtype=float).reshape(-1), _NO_SPLINE
        kernel(x, np.ascontiguousarray(U), np.asarray(steps, dtype=float), float(max_step), kap,
               *spline, _kernel_params(p), p.saturating, p.combined, X)
        return X
    X[0] = x
    pv = _kernel_params(p)
    for k, h_step in enumerate(steps):
        d, ped = float(U[k, 0]), float(U[k, 1])
        m = rk4_substeps(h_step, max_step, float(x[MODEL.index.VX]), ped, pv)
        h = h_step / m
        for _ in range(m):
            kap = _kappa_at(kappa, k, float(x[MODEL.index.S]))
            k1 = _f_scalar(x, d, ped, kap, p)
            k2 = _f_scalar(x + 0.5 * h * k1, d, ped, kap, p)
            k3 = _f_scalar(x + 0.5 * h * k2, d, ped, kap, p)
            k4 = _f_scalar(x + h * k3, d, ped, kap, p)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        X[k + 1] = x
    return X


def linearize_along(X: ArrayLike, U: ArrayLike, kappa_seq: ArrayLike, p: ControllerParams,
                    dt: float) -> tuple[NDArray, NDArray, NDArray]:
    """Vectorised :func:`discretize` at the points ``(X[k], U[k], κ_k)``, k < N.

    ``X`` (≥ N, 7), ``U`` (N, 2), ``kappa_seq`` (N,) or scalar. Returns (N, 7, 7), (N, 7, 2),
    (N, 7).
    """
    U = np.asarray(U, dtype=float).reshape(-1, MODEL.nu)
    n = U.shape[0]
    X = np.asarray(X, dtype=float)[:n]
    kap = np.broadcast_to(np.asarray(kappa_seq, dtype=float), (n,))
    return discretize(X, U, kap, p, dt)


def linearize_horizon(x0: ArrayLike, u_seq: ArrayLike, kappa: KappaSpec, p: ControllerParams,
                      dt: float, *, return_states: bool = False):
    """LTV model along the nominal trajectory: rollout of :func:`f` from ``x0`` under ``u_seq``.

    ``kappa`` as in :func:`rollout` (a callable ``κ(s)`` is evaluated at the rolled-out ``s_k``).
    Returns ``(A, B, c)`` of shapes (N, 7, 7), (N, 7, 2), (N, 7) with
    ``x_{k+1} ≈ A[k] x_k + B[k] u_k + c[k]``; with ``return_states`` also the rollout
    ``X`` (N + 1, 7) as a fourth element.
    """
    U = np.asarray(u_seq, dtype=float).reshape(-1, MODEL.nu)
    X = rollout(x0, U, kappa, p, dt)
    n = U.shape[0]
    if callable(kappa):
        kap = np.array([float(kappa(s)) for s in X[:n, MODEL.index.S]])
    else:
        arr = np.asarray(kappa, dtype=float)
        kap = np.full(n, float(arr)) if arr.ndim == 0 else arr[np.minimum(np.arange(n), arr.size - 1)]
    A, B, c = linearize_along(X, U, kap, p, dt)
    return (A, B, c, X) if return_states else (A, B, c)


def state_from_plant(plant_state: ArrayLike, reference_track: Any,
                     kappa: float | None = None) -> NDArray:
    """Controller state (7,) from a plant state (PlantState layout) and a reference line.

    ``reference_track`` provides ``to_frenet``, ``heading`` and ``curvature`` (a Track, e.g.
    ``RacingLine.as_reference()``). ``e1, s`` from the Frenet projection of (X, Y);
    ``e2 = wrap(ψ − ψ_ref(s))``; ``ė1 = v_x sin e2 + v_y cos e2`` (body-frame velocities);
    ``ė2 = r − v_x κ`` (the model's road yaw rate, ``κ = κ_ref(s)`` unless given);
    ``v_x`` and ``δ_a`` copied.
    """
    st = np.asarray(plant_state, dtype=float).reshape(-1)
    s_arr, e_arr = reference_track.to_frenet(st[[0, 1]].reshape(1, 2))
    s = float(np.asarray(s_arr).reshape(-1)[0])
    e1 = float(np.asarray(e_arr).reshape(-1)[0])
    psi_ref = float(np.asarray(reference_track.heading(s)).reshape(-1)[0])
    e2 = wrap_angle(st[2] - psi_ref)
    return _state_from_frenet(st, s, e1, e2, reference_track, kappa)


def state_from_observation(obs: Any, reference_track: Any) -> NDArray:
    """Controller state (7,) of an Observation whose ``s, e1, e2`` are already w.r.t. the
    reference line (as the simulator's observer provides them): no second projection."""
    st = np.asarray(obs.state, dtype=float).reshape(-1)
    return _state_from_frenet(st, float(obs.s), float(obs.e1), float(obs.e2), reference_track,
                              None)


def _state_from_frenet(st: NDArray, s: float, e1: float, e2: float, reference_track: Any,
                       kappa: float | None) -> NDArray:
    VX, VY, R, DELTA = 3, 4, 5, 6  # PlantState layout (dartmpc.vehicle)
    if kappa is None:
        kappa = float(np.asarray(reference_track.curvature(s)).reshape(-1)[0])
    vx, vy = st[VX], st[VY]
    x, I = np.empty(MODEL.nx), MODEL.index
    x[I.E1], x[I.DE1], x[I.E2], x[I.DE2] = e1, vx * math.sin(e2) + vy * math.cos(e2), e2, \
        st[R] - vx * kappa
    x[I.VX], x[I.S], x[I.DELTA] = vx, s, st[DELTA]
    return x
