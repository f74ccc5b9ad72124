"""Fault injection: typed, validated faults a scenario (``faults:``) or a sweep axis adds to a run.

Every fault has a ``kind``, a ``level`` (level 0 injects nothing: the run is the fault-free
run, same seed, same trajectory) and an onset, either a time ``t`` (s of simulation time) or a
centre-line position ``s`` (m: the first tick at which the car's centre-line progress passes
it). Kinds and what their level means:

================== ======================================================================
kind               level (units) and extra keys
================== ======================================================================
compute_spike      m (-): the next ``cycles`` (k, default 5) cycles from the onset take
                   t_c = max(sampled t_c, m x the mean t_c of the run's cycles so far)
dropped_cycles     k (cycles): the plans of the next k cycles never reach the buffer
measurement_dropout k (ticks, 100 Hz by default): no new measurement for k ticks from the
                   onset (every observation repeats the last one measured before it)
localisation_jump  d (m): the measured position jumps d m to the left of the car's heading
                   at the onset (negative: right) for ``duration`` s (default 2)
process_noise      sigma (m/s^2): white body-frame acceleration noise ax = ay = sigma,
                   yaw = 0.5 sigma rad/s^2, for ``duration`` s (default: to the end), on top
                   of the scenario's ``process_noise`` (root sum of squares)
actuation_delay    dt (s): the plant's actuation delay is dt longer than the controller
                   believes for ``duration`` s (default: to the end)
friction_drop      f (0..0.95): the road's friction is mu (1 - f) on the ``length`` m
                   (default 100) of centre line from ``s`` (every lap); onset by ``s`` only
steer_rate_limit   f (0..0.95): the steering actuator's rate limit is (1 - f) x the
                   calibrated one for ``duration`` s (default: to the end)
solver_failure     k (cycles): the controller's next k solves fail (its fallback ladder
                   runs); controllers with ``inject_solver_failures`` (plan-a)
================== ======================================================================

The controller is never told: faults act on the plant, the clock, the measurement or the
solver only. :class:`FaultInjector` is the simulator's side (activation, the perturbation,
one counter per fault); :func:`fault_records` turns it into ``result.json``'s ``faults`` list.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dartmpc.errors import ConfigError, ScenarioError

#: kind -> (unit of the level, largest level, unit of the injection counter, extra keys)
KINDS: dict[str, tuple[str, float, str, tuple[str, ...]]] = {
    "compute_spike": ("x mean t_c", 1000.0, "cycles", ("cycles",)),
    "dropped_cycles": ("cycles", 10_000.0, "cycles", ()),
    "measurement_dropout": ("ticks", 100_000.0, "observations", ()),
    "localisation_jump": ("m", 100.0, "observations", ("duration",)),
    "process_noise": ("m/s^2", 100.0, "ticks", ("duration",)),
    "actuation_delay": ("s", 2.0, "commands", ("duration",)),
    "friction_drop": ("fraction of mu", 0.95, "ticks", ("length",)),
    "steer_rate_limit": ("fraction of the rate limit", 0.95, "ticks", ("duration",)),
    "solver_failure": ("cycles", 10_000.0, "cycles", ()),
}
_COUNT_KINDS = ("dropped_cycles", "measurement_dropout", "solver_failure")
_LEFT_KINDS = ("dropped_cycles", "solver_failure")
#: Kinds that change the plant's physics (need a plant with ``set_conditions``).
PLANT_KINDS = ("friction_drop", "steer_rate_limit", "process_noise")
PLANT_CONDITION = {"friction_drop": "mu", "steer_rate_limit": "rate", "process_noise": "noise"}
"""Per kind in :data:`PLANT_KINDS` the plant condition it changes: the name a plant must list
in its ``fault_conditions`` to take that fault."""
YAW_PER_AY = 0.5
"""process_noise: yaw-acceleration noise per unit of lateral-acceleration noise (rad/m)."""


@dataclass(frozen=True)
class Fault:
    """One fault (module docstring: the kinds and their levels). ``t`` (s) or ``s`` (m) is
    the onset; ``cycles`` (compute_spike), ``duration`` (s, None = to the end of the run)
    and ``length`` (m, friction_drop) are the kind's extra settings."""

    kind: str
    level: float
    t: float | None = None
    s: float | None = None
    cycles: int = 5
    duration: float | None = None
    length: float = 100.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ScenarioError(f"fault kind {self.kind!r} unknown (known: {', '.join(KINDS)})")
        unit, hi, _, _ = KINDS[self.kind]
        if not (math.isfinite(self.level) and 0.0 <= abs(self.level) <= hi):
            raise ScenarioError(f"fault {self.kind}: level must lie in [0, {hi:g}] ({unit}), "
                                f"got {self.level!r}")
        if self.level < 0 and self.kind != "localisation_jump":
            raise ScenarioError(f"fault {self.kind}: level must be >= 0, got {self.level!r}")
        if self.kind in _COUNT_KINDS and self.level != int(self.level):
            raise ScenarioError(f"fault {self.kind}: level is a count ({unit}), "
                                f"got {self.level!r}")
        if (self.t is None) == (self.s is None):
            raise ScenarioError(f"fault {self.kind}: give exactly one onset, 't' (s) or 's' (m)")
        if self.kind == "friction_drop" and self.s is None:
            raise ScenarioError("fault friction_drop: the onset is a track position 's' (m)")
        for key, v in (("t", self.t), ("s", self.s)):
            if v is not None and not (math.isfinite(v) and 0.0 <= v <= 1e6):
                raise ScenarioError(f"fault {self.kind}: '{key}' must lie in [0, 1e6], got {v!r}")
        if not 1 <= self.cycles <= 10_000:
            raise ScenarioError(f"fault {self.kind}: 'cycles' must lie in [1, 10000], "
                                f"got {self.cycles!r}")
        if self.duration is not None and not (math.isfinite(self.duration)
                                              and 0.0 < self.duration <= 1e5):
            raise ScenarioError(f"fault {self.kind}: 'duration' must lie in (0, 1e5] s, "
                                f"got {self.duration!r}")
        if not (math.isfinite(self.length) and 0.0 < self.length <= 1e5):
            raise ScenarioError(f"fault {self.kind}: 'length' must lie in (0, 1e5] m, "
                                f"got {self.length!r}")

    @property
    def active_level(self) -> bool:
        """False for a level-0 fault (it injects nothing)."""
        return self.level != 0.0

    def as_dict(self) -> dict[str, Any]:
        """The fault as the YAML mapping it was parsed from (only the keys that apply)."""
        out: dict[str, Any] = {"kind": self.kind, "level": self.level}
        out["t" if self.t is not None else "s"] = self.t if self.t is not None else self.s
        extras = KINDS[self.kind][3]
        if "cycles" in extras:
            out["cycles"] = self.cycles
        if "duration" in extras and self.duration is not None:
            out["duration"] = self.duration
        if "length" in extras:
            out["length"] = self.length
        return out

    @property
    def label(self) -> str:
        """The fault without its level (``kind`` and its settings): the report's row name."""
        d = self.as_dict()
        d.pop("level")
        kind = d.pop("kind")
        return kind + "".join(f" {k}={v:g}" for k, v in d.items())


_NUM = (int, float)


def parse_fault(d: Any, where: str) -> Fault:
    """A :class:`Fault` from one YAML mapping (ScenarioError naming ``where`` and the key)."""
    if not isinstance(d, Mapping):
        raise ScenarioError(f"{where}: a fault must be a mapping, got {d!r}")
    kind = d.get("kind")
    if not isinstance(kind, str):
        raise ScenarioError(f"{where}: 'kind' (one of {', '.join(KINDS)}) is required")
    if kind not in KINDS:
        raise ScenarioError(f"{where}: fault kind {kind!r} unknown (known: {', '.join(KINDS)})")
    allowed = {"kind", "level", "t", "s", *KINDS[kind][3]}
    for k in d:
        if k not in allowed:
            raise ScenarioError(f"{where}: unknown key {k!r} for fault {kind} "
                                f"(allowed: {', '.join(sorted(allowed))})")
    if "level" not in d:
        raise ScenarioError(f"{where}: fault {kind} needs a 'level' ({KINDS[kind][0]})")
    kw: dict[str, Any] = {"kind": kind}
    for key in ("level", "t", "s", "duration", "length"):
        if key in d and d[key] is not None:
            v = d[key]
            if isinstance(v, bool) or not isinstance(v, _NUM):
                raise ScenarioError(f"{where}: fault {kind} '{key}' must be a number, got {v!r}")
            kw[key] = float(v)
    if "cycles" in d:
        v = d["cycles"]
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(f"{where}: fault {kind} 'cycles' must be an integer, got {v!r}")
        kw["cycles"] = v
    try:
        return Fault(**kw)
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def parse_fault_option(text: str) -> dict[str, Any]:
    """The CLI's ``--fault KIND,level=L,t=T|s=S[,KEY=V...]`` as a fault mapping (validated by
    :func:`parse_fault`; ScenarioError naming the option otherwise)."""
    where = f"--fault {text!r}"
    kind, *pairs = str(text).split(",")
    out: dict[str, Any] = {"kind": kind.strip()}
    for pair in pairs:
        key, eq, val = pair.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ScenarioError(f"{where}: expected KEY=VALUE, got {pair!r}")
        try:
            out[key] = int(val) if key == "cycles" else float(val)
        except ValueError:
            raise ScenarioError(f"{where}: {key!r} must be a number, got {val!r}") from None
    parse_fault(out, where)
    return out


def parse_faults(value: Any, where: str) -> tuple[Fault, ...]:
    """The ``faults:`` list of a scenario (None or [] = no faults)."""
    if value is None:
        return ()
    if isinstance(value, tuple):
        value = list(value)
    if not isinstance(value, list):
        raise ScenarioError(f"{where}: 'faults' must be a list of mappings, got {value!r}")
    if len(value) > 100:
        raise ScenarioError(f"{where}: at most 100 faults, got {len(value)}")
    return tuple(f if isinstance(f, Fault) else parse_fault(f, f"{where}: faults[{i}]")
                 for i, f in enumerate(value))


class FaultInjector:
    """The simulator's side of a run's faults (see the module docstring).

    Called by :class:`~dartmpc.sim.simulator.Simulation`: :meth:`on_tick` once per low-level
    tick (activation by time or centre-line progress, the plant's conditions), then
    :meth:`measure` on every observation, :meth:`compute_time` and :meth:`drop_plan` per
    submitted cycle, :meth:`extra_actuation_delay` per issued command and
    :meth:`solver_failures_due` per cycle start. ``counts[i]`` is how often fault i acted
    (in the unit of :data:`KINDS`); ``onset_t[i]`` / ``onset_state[i]`` the time (s) and
    true plant state at its onset (None until then). ``tick`` (s) is the low-level period
    (measurement_dropout's unit), ``base_noise`` the scenario's own process noise.
    """

    def __init__(self, faults: Sequence[Fault], plant, *, track_length: float, closed: bool,
                 tick: float, base_noise: Mapping[str, float] | None = None) -> None:
        self.faults = tuple(f for f in faults)
        self.plant = plant
        self._L, self._closed = float(track_length), bool(closed)
        self._base_noise = dict(base_noise or {})
        n = len(self.faults)
        self.counts = [0] * n
        self.onset_t: list[float | None] = [None] * n
        self.onset_state: list[np.ndarray | None] = [None] * n
        self._left = [int(f.level) if f.kind in _LEFT_KINDS else f.cycles
                      for f in self.faults]
        self._held: dict[int, np.ndarray] = {}
        self._last_meas: np.ndarray | None = None
        self._jump: dict[int, np.ndarray] = {}
        self._tc_sum, self._tc_n = 0.0, 0
        self._s0: float | None = None
        self._tick = float(tick)
        base = tuple(self._base_noise.get(k, 0.0) for k in ("ax", "ay", "yaw"))
        self._conditions = (1.0, 1.0, *base)
        live = [f for f in self.faults if f.active_level and f.kind in PLANT_KINDS]
        self._plant_faults = bool(live)
        can = getattr(plant, "fault_conditions", ())
        for f in live:
            if PLANT_CONDITION[f.kind] not in can:
                raise ConfigError(f"fault {f.kind} needs a plant that can change its "
                                  f"{PLANT_CONDITION[f.kind]} (the dartmpc plant), not "
                                  f"{getattr(plant, 'name', plant)}")

    # --- activation ---------------------------------------------------------------------
    def _active(self, i: int, t: float) -> bool:
        t0 = self.onset_t[i]
        if t0 is None or not self.faults[i].active_level:
            return False
        d = self.faults[i].duration
        return d is None or t < t0 + d

    def _in_zone(self, f: Fault, s_c: float) -> bool:
        ds = s_c - f.s
        if self._closed:
            ds %= self._L
        return 0.0 <= ds < f.length

    def on_tick(self, t: float, state: np.ndarray, s_c: float, s_unw: float) -> None:
        """Activate the faults whose onset has come (time ``t`` s, true ``state``, wrapped
        centre-line ``s_c`` m and unwrapped progress ``s_unw`` m) and set the plant's
        conditions for the next interval."""
        if self._s0 is None:
            self._s0 = s_unw
        for i, f in enumerate(self.faults):
            if self.onset_t[i] is not None:
                continue
            if f.t is not None:
                due = t + 1e-9 >= f.t
            else:
                target = f.s if (not self._closed or f.s >= self._s0) else f.s + self._L
                due = s_unw >= target
            if due:
                self.onset_t[i], self.onset_state[i] = t, np.array(state, dtype=float)
                if f.kind == "measurement_dropout" and self._last_meas is not None:
                    self._held[i] = self._last_meas
                if f.kind == "localisation_jump":
                    psi = float(state[2])
                    self._jump[i] = f.level * np.array([-math.sin(psi), math.cos(psi)])
        self._set_conditions(t, s_c)

    def _set_conditions(self, t: float, s_c: float) -> None:
        if not self._plant_faults:
            return
        mu, rate = 1.0, 1.0
        ax, ay, yaw = (self._base_noise.get(k, 0.0) ** 2 for k in ("ax", "ay", "yaw"))
        for i, f in enumerate(self.faults):
            if f.kind == "friction_drop" and self._in_zone(f, s_c) and self._active(i, t):
                mu *= 1.0 - f.level
                self.counts[i] += 1
            elif f.kind == "steer_rate_limit" and self._active(i, t):
                rate *= 1.0 - f.level
                self.counts[i] += 1
            elif f.kind == "process_noise" and self._active(i, t):
                ax, ay = ax + f.level ** 2, ay + f.level ** 2
                yaw += (YAW_PER_AY * f.level) ** 2
                self.counts[i] += 1
        cond = (mu, rate, math.sqrt(ax), math.sqrt(ay), math.sqrt(yaw))
        if cond != self._conditions:
            self.plant.set_conditions(mu_scale=mu, rate_scale=rate, noise=cond[2:])
            self._conditions = cond

    # --- perturbations ------------------------------------------------------------------
    def measure(self, t: float, meas: np.ndarray) -> np.ndarray:
        """The measured state (PlantState layout) the controller sees at ``t`` (s)."""
        out = meas
        for i, f in enumerate(self.faults):
            if not self._active(i, t):
                continue
            if f.kind == "measurement_dropout":
                if t < self.onset_t[i] + f.level * self._tick - 1e-9:
                    out = self._held.setdefault(i, meas.copy()).copy()
                    self.counts[i] += 1
            elif f.kind == "localisation_jump":
                out = out.copy()
                out[:2] += self._jump[i]
                self.counts[i] += 1
        if out is meas:
            self._last_meas = meas.copy()
        return out

    def compute_time(self, t: float, t_c: float) -> float:
        """The cycle started at ``t`` (s) takes this long (s) instead of the sampled ``t_c``."""
        out = t_c
        for i, f in enumerate(self.faults):
            if f.kind == "compute_spike" and self._active(i, t) and self._left[i] > 0:
                mean = self._tc_sum / self._tc_n if self._tc_n else t_c
                out = max(out, f.level * mean)
                self._left[i] -= 1
                self.counts[i] += 1
        self._tc_sum += t_c
        self._tc_n += 1
        return out

    def drop_plan(self, t: float) -> bool:
        """True when the plan of the cycle started at ``t`` (s) is lost."""
        for i, f in enumerate(self.faults):
            if f.kind == "dropped_cycles" and self._active(i, t) and self._left[i] > 0:
                self._left[i] -= 1
                self.counts[i] += 1
                return True
        return False

    def extra_actuation_delay(self, t: float) -> float:
        """Actuation delay (s) the plant adds, unbeknown to the controller, at ``t`` (s)."""
        extra = 0.0
        for i, f in enumerate(self.faults):
            if f.kind == "actuation_delay" and self._active(i, t):
                extra += f.level
                self.counts[i] += 1
        return extra

    def solver_failures_due(self, t: float) -> int:
        """Solves the controller must fail from the cycle starting at ``t`` (s) on (handed
        over once, at the first cycle after the onset)."""
        n = 0
        for i, f in enumerate(self.faults):
            if f.kind == "solver_failure" and self._active(i, t) and self._left[i] > 0:
                n += self._left[i]
                self._left[i] = 0
        return n


def fault_records(inj: FaultInjector | None, infos: Sequence[Mapping] = ()) -> list[dict]:
    """``result.json``'s ``faults``: per fault its settings, ``unit`` of the level, the onset
    time (s, None: never reached), the true speed there (m/s) and ``injected`` (how often it
    acted, in ``injected_unit``; for solver_failure the controller's fallback cycles whose
    reason is ``injected_solver_failure``)."""
    if inj is None:
        return []
    out = []
    injected_solves = sum(1 for i in infos
                          if i.get("fallback_reason") == "injected_solver_failure")
    for i, f in enumerate(inj.faults):
        st = inj.onset_state[i]
        n = injected_solves if f.kind == "solver_failure" else inj.counts[i]
        out.append({**f.as_dict(), "label": f.label, "unit": KINDS[f.kind][0],
                    "onset_t_s": inj.onset_t[i],
                    "onset_speed_mps": None if st is None else float(math.hypot(st[3], st[4])),
                    "injected": int(n), "injected_unit": KINDS[f.kind][2]})
    return out


G = 9.81
"""Gravitational acceleration (m/s^2) of the physics check."""


def reaction_time(f: Fault) -> float:
    """The time (s) after the onset by which ``f`` delays every command's effect on the car:
    the extra actuation delay of an ``actuation_delay`` fault, else 0. Information faults
    (spikes, dropped cycles, dropouts, jumps, solver failures) leave the world as the last
    plan expected it, and that plan is still in the buffer: physically they cost nothing."""
    return f.level if f.kind == "actuation_delay" else 0.0


def physics_check(f: Fault, onset_state: np.ndarray | None, *, track, reference, mu: float,
                  t_a: float, half_width: float = 0.0,
                  half_length: float = 0.0) -> dict[str, Any] | None:
    """Was a departure avoidable at all once ``f`` struck? A point-mass check at the onset's
    true state (speed v0 m/s, heading), with friction ``mu`` (the plant's, x (1 - f) in a
    friction_drop's zone) and the reaction time T = ``t_a`` (the plant's actuation delay, s)
    + :func:`reaction_time`:

    - stopping: v0 T + v0^2 / (2 mu g) against the straight-ahead distance to the track
      boundary ``free_m`` (the ray along the heading, for the car's footprint: the boundary
      moved in by ``half_width`` m and the distance shortened by ``half_length`` m, as the
      run's violations count a footprint corner past the boundary);
    - swerving / following: along the racing line from the onset, at v0 for T, then braking at
      mu g, the lateral acceleration v^2 |kappa| must stay <= mu g (the friction circle's
      coupling is ignored, so the check is optimistic: it calls a case unavoidable only when
      even this idealised car fails).

    Unavoidable when both fail. ``min_impact_speed_mps`` is then the lower of the speed left
    at the boundary straight ahead and the speed at the first point of the line the car can no
    longer follow. None when the fault never struck."""
    if onset_state is None:
        return None
    x, y, psi, vx, vy = (float(v) for v in onset_state[:5])
    v0 = math.hypot(vx, vy)
    heading = psi + math.atan2(vy, vx) if v0 > 0.1 else psi
    T = t_a + reaction_time(f)
    drop = f.level if f.kind == "friction_drop" else 0.0

    def mu_at(s_c: np.ndarray) -> np.ndarray:
        out = np.full(np.shape(s_c), mu)
        if drop:
            ds = np.asarray(s_c) - f.s
            if track.closed:
                ds = ds % float(track.length)
            out[(ds >= 0) & (ds < f.length)] = mu * (1.0 - drop)
        return out

    # straight ahead: the first point of the ray outside the track
    r = np.arange(0.0, 600.0, 0.5)
    pts = np.column_stack((x + r * math.cos(heading), y + r * math.sin(heading)))
    s_ray, e_ray = (np.asarray(v, dtype=float) for v in track.to_frenet(pts))
    s_ray = np.asarray(track.wrap(s_ray), dtype=float)
    out_ray = (e_ray > np.asarray(track.width_left(s_ray)) - half_width) | (
        -e_ray > np.asarray(track.width_right(s_ray)) - half_width)
    free = max(0.0, (float(r[int(np.argmax(out_ray))]) if out_ray.any() else float(r[-1]))
               - half_length)
    mu0 = float(mu_at(np.array([s_ray[0]]))[0])
    stop = v0 * T + v0 * v0 / (2.0 * mu0 * G)
    v_wall2 = v0 * v0 - 2.0 * mu0 * G * max(0.0, free - v0 * T)
    # along the racing line from the onset
    s_r0 = float(np.asarray(reference.to_frenet(np.array([[x, y]]))[0]).reshape(-1)[0])
    ds = 1.0
    d = np.arange(0.0, stop + 20.0, ds)
    s_line = np.asarray(reference.wrap(s_r0 + d), dtype=float)
    kappa = np.abs(np.asarray(reference.curvature(s_line), dtype=float))
    centre = np.asarray(track.to_frenet(np.asarray(reference.position(s_line)).reshape(-1, 2))[0])
    mus = mu_at(np.asarray(track.wrap(centre), dtype=float))
    v2 = np.empty_like(d)
    cur = v0 * v0
    for k, dk in enumerate(d):
        if dk > v0 * T:
            cur = max(0.0, cur - 2.0 * mus[k] * G * ds)
        v2[k] = cur
    bad = v2 * kappa > mus * G
    follow_ok = not bool(bad.any())
    v_fail = None if follow_ok else math.sqrt(float(v2[int(np.argmax(bad))]))
    unavoidable = stop > free and not follow_ok
    min_impact = (min(math.sqrt(max(0.0, v_wall2)), v_fail) if unavoidable else 0.0)
    return {"speed_mps": v0, "reaction_time_s": T, "mu": mu0,
            "stopping_distance_m": stop, "free_m": free, "can_stop": stop <= free,
            "can_follow_line": follow_ok, "unavoidable": unavoidable,
            "min_impact_speed_mps": min_impact}


def impact_speed(t: np.ndarray, state: np.ndarray, depth: np.ndarray, gaps: np.ndarray,
                 onset_t: float | None) -> float | None:
    """Speed (m/s) of the first tick at or after ``onset_t`` (s) with a footprint corner past
    the boundary (``depth`` > 0, m) or an overlap with an opponent (``gaps`` <= 0); None if
    there is none (or the fault never struck)."""
    if onset_t is None or len(t) == 0:
        return None
    hit = (np.asarray(depth) > 0.0)
    if gaps is not None and np.size(gaps):
        hit = hit | (np.asarray(gaps) <= 0.0).any(axis=1)
    hit &= np.asarray(t) >= onset_t - 1e-9
    if not hit.any():
        return None
    k = int(np.argmax(hit))
    return float(math.hypot(state[k, 3], state[k, 4]))
