"""The controller model declared once: state and input roles, parameters, dynamics.

Everything else about the model is instantiated or generated from this module:

- the state and input layouts (:data:`STATES`, :data:`INPUTS`, gathered in :data:`MODEL`),
  which the QP, the tube and the guard read their index roles from (``MODEL.index.VX``);
- the parameters, :class:`ControllerParams` (the one list of them: the fields marked
  :data:`IN_MODEL` are what :func:`rhs` reads, :data:`DERIVED_PARAMS` the constants derived
  from them) and their packed vector, :data:`PACKED` (:data:`PARAM_NAMES`, built by
  ``dynamics._kernel_params``), which the compiled kernels take;
- the right-hand side :func:`rhs` (the equations of :mod:`dartmpc.control.model.dynamics`'s
  docstring), written once against a small set of operations (``sin``, ``cos``, ``atan``,
  ``sqrt``, ``where`` and the primitives below) that :func:`instantiate` binds to plain floats
  (:data:`SCALAR_OPS`, ``math``), numpy arrays (:data:`NUMPY_OPS`) or numba (the same scalar
  source, compiled by :mod:`dartmpc.control.model.kernels`);
- its linearisation ``[∂f/∂x, ∂f/∂u, f − A x − B u]``, differentiated symbolically from this
  same :func:`rhs` by :mod:`dartmpc.control.model.generate` (sympy, at build time; the
  generated code is :mod:`dartmpc.control.model._linearisation`, instantiated like
  :func:`rhs`).

Where the linearisation deliberately is not the exact derivative, the primitive declares its
own slope, which the generator uses: :func:`floor_at` (``max(v, lo)``, slope 1 above the floor
and 0 at or below it), :func:`tyre` (slope floored at ``TANGENT_FLOOR`` times the zero-slip
stiffness beyond the peak) and :func:`scale` (pedal slope faded out within ``KINK_BAND`` of
coasting). Their reasons are in the docstrings of :mod:`dartmpc.control.model.dynamics`.
"""

from __future__ import annotations

import math
import types
from collections import namedtuple
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from dartmpc.errors import ConfigError

V_MIN = 1.0  # m/s, floor of the speed used in the lateral dynamics
ONE_MINUS_KE_MIN = 0.05   # floor of 1 − κ e1 in ṡ
TANGENT_FLOOR = 0.05   # share of the zero-slip stiffness kept as the tangent beyond the peak
LOAD_FLOOR = 0.05   # smallest axle load ratio of the combined-slip scaling
ELLIPSE_FLOOR = 0.1  # share of an axle's (load-scaled) lateral curve always kept
KINK_BAND = 0.1     # model pedal band around coasting in which the pedal slopes fade out
RK4_REACH = 2.0     # |h λ| an RK4 sub-step may take (RK4 is stable on the real axis to 2.785)


def roles(kind: str, names: tuple[str, ...]) -> Any:
    """A named tuple of the indices of ``names``: ``roles.VX`` is the index of ``"vx"``
    (an ``int``; a global named tuple is a compile-time constant for numba), ``len(roles)``
    their number."""
    return namedtuple(kind, [name.upper() for name in names])(*range(len(names)))


STATE_NAMES = ("e1", "de1", "e2", "de2", "vx", "s", "delta")
INPUT_NAMES = ("delta", "pedal")
STATES = roles("StateIdx", STATE_NAMES)
"""Controller state: lateral offset e1 (m, + left) and its rate ė1 (m/s), heading error e2
(rad) and its rate ė2 (rad/s), longitudinal speed v_x (m/s), arc length s (m), actual front
steering angle δ_a (rad)."""
INPUTS = roles("InputIdx", INPUT_NAMES)
"""Controller input: steering command δ (rad), pedal p in [-1, 1]."""


@dataclass(frozen=True)
class ModelLayout:
    """The model's layout: ``index`` (state roles), ``input`` (input roles), ``nx``, ``nu``."""

    index: Any
    input: Any

    @property
    def nx(self) -> int:
        return len(self.index)

    @property
    def nu(self) -> int:
        return len(self.input)


MODEL = ModelLayout(STATES, INPUTS)


#: ``metadata`` of the :class:`ControllerParams` fields that :func:`rhs` reads (packed into
#: :data:`PACKED` under their field names, in field order).
IN_MODEL: Mapping[str, bool] = types.MappingProxyType({"in_model": True})


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of the controller's model (identified, not read from the plant).

    m: mass (kg); Iz: yaw inertia (kg m²); lf, lr: CoG to front / rear axle (m);
    Cf, Cr: linear cornering stiffness per axle (N/rad); K_delta: steering actuator bandwidth
    (1/s); K_p: acceleration per unit pedal (m/s²); K_f: speed damping (1/s);
    delta_max (rad), delta_rate_max (rad/s): steering limits; width, length: footprint (m);
    Fyf_max, Fyr_max: peak lateral force per axle (N) and shape_f, shape_r the magic-formula
    shape factors (−) of the saturating tyres, or all None for the paper's linear tyres
    (see :func:`~dartmpc.control.model.dynamics.axle_force`); h_cg: CoG height (m), drive_front_share, brake_front_share:
    front axle's share of the drive / brake force (−) for combined slip
    (:func:`~dartmpc.control.model.dynamics.combined_scales`), all three or none, only with saturating tyres.
    """

    m: float = field(metadata=IN_MODEL)
    Iz: float = field(metadata=IN_MODEL)
    lf: float = field(metadata=IN_MODEL)
    lr: float = field(metadata=IN_MODEL)
    Cf: float = field(metadata=IN_MODEL)
    Cr: float = field(metadata=IN_MODEL)
    K_delta: float = field(metadata=IN_MODEL)
    K_p: float = field(metadata=IN_MODEL)
    K_f: float = field(metadata=IN_MODEL)
    delta_max: float
    delta_rate_max: float
    width: float
    length: float
    Fyf_max: float | None = field(default=None, metadata=IN_MODEL)
    Fyr_max: float | None = field(default=None, metadata=IN_MODEL)
    shape_f: float | None = field(default=None, metadata=IN_MODEL)
    shape_r: float | None = field(default=None, metadata=IN_MODEL)
    h_cg: float | None = None
    drive_front_share: float | None = None
    brake_front_share: float | None = None

    def __post_init__(self) -> None:
        tyre = (self.Fyf_max, self.Fyr_max, self.shape_f, self.shape_r)
        if any(v is None for v in tyre) and any(v is not None for v in tyre):
            raise ConfigError("ControllerParams: give all of Fyf_max, Fyr_max, shape_f, "
                              "shape_r (saturating tyres) or none")
        comb = (self.h_cg, self.drive_front_share, self.brake_front_share)
        if any(v is None for v in comb) and any(v is not None for v in comb):
            raise ConfigError("ControllerParams: give all of h_cg, drive_front_share, "
                              "brake_front_share (combined slip) or none")
        if comb[0] is not None and not self.saturating:
            raise ConfigError("ControllerParams: combined slip needs the saturating tyres")
        for fld in fields(self):
            v = getattr(self, fld.name)
            if v is None and fld.default is None:
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ConfigError(f"ControllerParams.{fld.name} must be a finite number, got {v!r}")
        for name in ("m", "Iz", "lf", "lr", "Cf", "Cr", "K_delta", "K_p", "delta_max",
                     "delta_rate_max", "width", "length", "Fyf_max", "Fyr_max", "shape_f",
                     "shape_r"):
            if getattr(self, name) is not None and getattr(self, name) <= 0:
                raise ConfigError(f"ControllerParams.{name} must be > 0, got {getattr(self, name)}")
        if self.K_f < 0:
            raise ConfigError(f"ControllerParams.K_f must be >= 0, got {self.K_f}")
        if self.h_cg is not None:
            if self.h_cg < 0:
                raise ConfigError(f"ControllerParams.h_cg must be >= 0, got {self.h_cg}")
            for name in ("drive_front_share", "brake_front_share"):
                if not 0 <= getattr(self, name) <= 1:
                    raise ConfigError(f"ControllerParams.{name} must lie in [0, 1]")

    @property
    def saturating(self) -> bool:
        """True when the lateral tyre forces saturate (magic formula), False for linear tyres."""
        return self.Fyf_max is not None

    @property
    def combined(self) -> bool:
        """True when the pedal scales the lateral tyre curves (combined slip, load transfer)."""
        return self.h_cg is not None

    @classmethod
    def from_identification(cls, identified: Any, *, saturating: bool = False,
                            **overrides: float) -> ControllerParams:
        """Build from an identification result (a mapping or an object with these field names).

        ``identified`` must provide every required field of this class (e.g. the merged output
        of ``dartmpc.vehicle.identify``); with ``saturating`` the saturating tyres' parameters
        are taken when it has all of them (else the paper's linear tyres); ``overrides`` replace
        single values (e.g. the combined-slip spec values ``h_cg``, ``drive_front_share``,
        ``brake_front_share``, which identification does not provide).
        """
        values: dict[str, float | None] = {}
        for fld in fields(cls):
            if fld.name in overrides:
                values[fld.name] = float(overrides[fld.name])
                continue
            if isinstance(identified, Mapping):
                v = identified.get(fld.name)
            else:
                v = getattr(identified, fld.name, None)
            if fld.default is None:   # optional (saturating tyres)
                values[fld.name] = float(v) if saturating and v is not None else None
                continue
            if v is None:
                raise ConfigError(f"identification result lacks '{fld.name}'")
            values[fld.name] = float(v)
        tyre = ("Fyf_max", "Fyr_max", "shape_f", "shape_r")
        if any(values[k] is None for k in tyre):
            values.update(dict.fromkeys(tyre + ("h_cg", "drive_front_share", "brake_front_share")))
        return cls(**values)


#: The combined-slip constants :func:`rhs` reads besides the fields of :class:`ControllerParams`,
#: derived from them by ``dynamics._combined_constants``: ``load_*`` the load-ratio slope per
#: unit pedal, ``gain_*`` the longitudinal share of the axle's peak per unit pedal (drive,
#: brake), front / rear; 0 without combined slip.
DERIVED_PARAMS = ("load_f", "load_r", "gain_drive_f", "gain_drive_r", "gain_brake_f",
                  "gain_brake_r")
MODEL_FIELDS = tuple(f.name for f in fields(ControllerParams) if f.metadata.get("in_model"))
"""The :class:`ControllerParams` fields :func:`rhs` reads, in field order."""
PARAM_NAMES = MODEL_FIELDS + DERIVED_PARAMS
PACKED = roles("Packed", PARAM_NAMES)
"""The model's parameters as :func:`rhs` reads them (float64 vector): :data:`MODEL_FIELDS`
(the tyre entries 0 for linear tyres), then :data:`DERIVED_PARAMS`."""


# --- operations: each backend binds these names ---------------------------------------------
def _where_scalar(c: Any, a: Any, b: Any) -> Any:
    return a if c else b


SCALAR_OPS: dict[str, Any] = {"sin": math.sin, "cos": math.cos, "atan": math.atan,
                              "sqrt": math.sqrt, "where": _where_scalar}
NUMPY_OPS: dict[str, Any] = {"sin": np.sin, "cos": np.cos, "atan": np.arctan, "sqrt": np.sqrt,
                             "where": np.where}
# The module's own operation names are numpy's (the functions below run on arrays as written);
# instantiate rebinds them.
sin, cos, atan, sqrt, where = np.sin, np.cos, np.arctan, np.sqrt, np.where
PRIMITIVES = ("floor_at", "above", "tyre_pair", "tyre", "scale_pair", "scale", "slip_angles")
"""Functions of this module that :func:`instantiate` binds per backend (in this order: each
calls only operations and the ones before it)."""


def instantiate(func: Callable[..., Any], ops: Mapping[str, Any], tag: str) -> Callable[..., Any]:
    """``func``'s code with the names in ``ops`` bound to ``ops``'s values (the same source
    for floats, numpy arrays or numba); ``tag`` names the copy (``__qualname__`` suffix,
    which also keeps numba's cache entries of the copies apart)."""
    glob = dict(func.__globals__)
    glob.update(ops)
    fn = types.FunctionType(func.__code__, glob, func.__name__, func.__defaults__,
                            func.__closure__)
    fn.__qualname__ = f"{func.__qualname__}_{tag}"
    fn.__doc__ = func.__doc__
    return fn


def backend(ops: Mapping[str, Any], tag: str,
            wrap: Callable[[Callable[..., Any]], Callable[..., Any]] = lambda fn: fn
            ) -> dict[str, Any]:
    """``ops`` with this module's :data:`PRIMITIVES` and :func:`rhs` instantiated on them
    (each passed through ``wrap``, e.g. numba's ``njit``)."""
    ns = dict(ops)
    for name in (*PRIMITIVES, "rhs"):
        ns[name] = wrap(instantiate(globals()[name], ns, tag))
    return ns


def rk4_substeps(h_step: float, max_step: float, vx: float, ped: float, pv: Any) -> int:
    """RK4 sub-steps for a step of ``h_step`` seconds from the speed ``vx`` (m/s) under the
    model pedal ``ped``: ``ceil(h_step / max_step)``, or more where the lateral dynamics are
    stiffer than RK4 can follow. Their rates ``(C_f + C_r)/(m V)`` and
    ``(l_f² C_f + l_r² C_r)/(I_z V)`` (1/s) grow as ``V = max(v_x, V_MIN)`` falls; near a
    standstill (race car: below ~4 m/s at 0.01 s) a sub-step beyond ``RK4_REACH`` / their sum
    makes the rollout diverge (e1 ~ 1e6 m within 0.1 s), which a braking plan's delay
    prediction then hands to the QP as its initial state. ``V`` is the lower of the step's
    start speed and its Euler estimate at the step's end (a non-finite speed counts as
    ``V_MIN``: the count stays finite, the state's NaN propagates as before); a step of no
    length takes one. Plain floats (compiled by :mod:`dartmpc.control.model.kernels` as well)."""
    if not h_step > 0.0:
        return 1
    P = PACKED
    v_end = vx + (pv[P.K_P] * ped - pv[P.K_F] * vx) * h_step
    V = min(vx, v_end)
    if not V > V_MIN:   # (NaN too)
        V = V_MIN
    lat = ((pv[P.CF] + pv[P.CR]) / pv[P.M]
           + (pv[P.CF] * pv[P.LF] ** 2 + pv[P.CR] * pv[P.LR] ** 2) / pv[P.IZ]) / V
    return max(1, math.ceil(h_step / max_step - 1e-9), math.ceil(h_step * lat / RK4_REACH - 1e-9))


# --- primitives ---------------------------------------------------------------------------
def floor_at(v: Any, lo: Any) -> Any:
    """``max(v, lo)`` (NaN passes); the linearisation's slope is :func:`above`."""
    return where(v < lo, lo, v)


def above(v: Any, lo: Any) -> Any:
    """The slope of :func:`floor_at` in ``v``: 1 where ``v > lo``, else 0 (the one-sided
    derivative at the floor)."""
    return where(v > lo, 1.0, 0.0)


def tyre_pair(alpha: Any, C: Any, D: Any, shape: Any) -> tuple[Any, Any]:
    """Simplified magic formula ``F = D sin(shape · atan(C/(shape D) α))`` (N) with zero-slip
    stiffness ``C`` (N/rad), peak ``D`` (N), and the slope the linearisation uses (N/rad):
    ``dF/dα`` floored at ``TANGENT_FLOOR · C``."""
    B = C / (shape * D)
    ba = B * alpha
    theta = shape * atan(ba)
    return D * sin(theta), floor_at(C * cos(theta) / (1.0 + ba * ba),
                                    TANGENT_FLOOR * C)


def tyre(alpha: Any, C: Any, D: Any, shape: Any) -> Any:
    """The force of :func:`tyre_pair` (N)."""
    return tyre_pair(alpha, C, D, shape)[0]


def scale_pair(P: Any, load: Any, gain_drive: Any, gain_brake: Any) -> tuple[Any, Any]:
    """``(λ, dλ/dp)``: one axle's combined-slip scale of its lateral curve at model pedal
    ``P`` (``ρ = max(1 + load P, LOAD_FLOOR)``, ``X = gain |P|`` with the drive or brake gain,
    ``λ = sqrt(max(ρ² − X², (ELLIPSE_FLOOR ρ)²))``) and its slope, faded linearly to zero
    within ``|P| < KINK_BAND``."""
    rho_raw = 1.0 + load * P
    rho = floor_at(rho_raw, LOAD_FLOOR)
    drho = where(rho_raw > LOAD_FLOOR, load, 0.0)
    gain = where(P >= 0, gain_drive, gain_brake)
    X = gain * abs(P)
    lam2 = rho * rho - X * X
    floor2 = (ELLIPSE_FLOOR * rho) ** 2
    on = lam2 > floor2
    lam = sqrt(where(on, lam2, floor2))
    sign = where(P > 0, 1.0, where(P < 0, -1.0, 0.0))
    dlam = where(on, rho * drho - X * gain * sign, ELLIPSE_FLOOR**2 * rho * drho)
    fade = where(abs(P) < KINK_BAND, abs(P) / KINK_BAND, 1.0)
    return lam, dlam * fade / lam


def scale(P: Any, load: Any, gain_drive: Any, gain_brake: Any) -> Any:
    """The scale λ of :func:`scale_pair`."""
    return scale_pair(P, load, gain_drive, gain_brake)[0]


def slip_angles(de1: Any, e2: Any, de2: Any, da: Any, V: Any, kappa: Any, lf: Any, lr: Any
                ) -> tuple[Any, Any]:
    """Small-angle axle slip angles (rad): ``α_f = δ_a − (ė1 + lf ė2)/V + e2 − lf κ``,
    ``α_r = −(ė1 − lr ė2)/V + e2 + lr κ``."""
    return da - (de1 + lf * de2) / V + e2 - lf * kappa, -(de1 - lr * de2) / V + e2 + lr * kappa


# --- the dynamics -------------------------------------------------------------------------
def rhs(x: Any, u: Any, kappa: Any, pv: Any, saturating: bool, combined: bool
        ) -> tuple[tuple[Any, ...], tuple[Any, Any]]:
    """``(dx/dt, (F_f, F_r))`` of the controller model: the state derivative in the order
    of :data:`STATES` (units of x per second) and the lateral axle forces (N).

    ``x``: the states indexable by :data:`STATES` (``x[STATES.VX]``), ``u`` the inputs by
    :data:`INPUTS`, ``kappa`` the reference curvature at ``s`` (1/m), ``pv`` the parameters by
    :data:`PACKED`; ``saturating``: magic-formula tyres (else linear), ``combined``: the pedal
    scales the lateral curves (only with ``saturating``).
    """
    I, J, P = STATES, INPUTS, PACKED
    e1, de1, e2, de2, vx, da = x[I.E1], x[I.DE1], x[I.E2], x[I.DE2], x[I.VX], x[I.DELTA]
    d, ped = u[J.DELTA], u[J.PEDAL]
    m, Iz, lf, lr, Cf, Cr = pv[P.M], pv[P.IZ], pv[P.LF], pv[P.LR], pv[P.CF], pv[P.CR]
    V = floor_at(vx, V_MIN)
    one = floor_at(1 - kappa * e1, ONE_MINUS_KE_MIN)
    af, ar = slip_angles(de1, e2, de2, da, V, kappa, lf, lr)
    if saturating:
        Ff = tyre(af, Cf, pv[P.FYF_MAX], pv[P.SHAPE_F])
        Fr = tyre(ar, Cr, pv[P.FYR_MAX], pv[P.SHAPE_R])
        if combined:
            Ff = scale(ped, pv[P.LOAD_F], pv[P.GAIN_DRIVE_F], pv[P.GAIN_BRAKE_F]) * Ff
            Fr = scale(ped, pv[P.LOAD_R], pv[P.GAIN_DRIVE_R], pv[P.GAIN_BRAKE_R]) * Fr
        dde1 = (Ff + Fr) / m - V * V * kappa
        dde2 = (lf * Ff - lr * Fr) / Iz
    else:
        a, b, c = Cf + Cr, Cf * lf - Cr * lr, Cf * lf**2 + Cr * lr**2
        dde1 = (-a * de1 / V + a * e2 - b * de2 / V + Cf * da) / m - (b / m + V * V) * kappa
        dde2 = (-b * de1 / V + b * e2 - c * de2 / V + Cf * lf * da) / Iz - c * kappa / Iz
        Ff, Fr = Cf * af, Cr * ar
    dx = (de1, dde1, de2, dde2, pv[P.K_P] * ped - pv[P.K_F] * vx,
          (vx - de1 * sin(e2)) / (cos(e2) * one), pv[P.K_DELTA] * (d - da))
    return dx, (Ff, Fr)
