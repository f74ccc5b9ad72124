"""Scenarios: strictly validated YAML describing one closed-loop run.

Schema (every key optional; unknown keys raise ScenarioError naming the key; types checked):

```yaml
name: lap                  # default: the file stem
description: ""
track: null                # built-in name or track file path; null = DEFAULT_TRACK
vehicle: race-car          # preset (race-car, passenger-car, sedan, f1tenth) or spec-sheet YAML
                           #   (schema in dartmpc.vehicle.spec)
plant: dartmpc             # plant SPEC: dartmpc | commonroad-MODEL[:SET][,servo=K][,steer_rate=R][,slip_control=0]
                           #   (dartmpc.plants)
calibration: null          # calibration YAML (dartmpc calibrate); null = calibrate on the plant
                           #   (cached by content hash)
controller: plan-a         # a name registered in dartmpc.control.registry
compensation: full         # none | fixed | computation | full
compute_delay: paper       # compute-delay SPEC (measured, measured*K, const:S, normal:M,S, paper,
                           #   trace:PATH[:COLUMN])
actuation_delay: 0.03      # t_a (s, >= 0): the plant's true actuation delay
assumed_actuation_delay: null  # what the controller assumes: s, auto (estimated online by
                           #   dartmpc.actuation) or null (= actuation_delay, told the truth)
actuation_delay_schedule: null  # steps of the true t_a during the run: [{t: 20.0, delay: 0.1}]
steering_lag: null         # the plant's true K_delta (1/s, > 0); null = the vehicle preset's
assumed_steering_lag: null # what the controller assumes: 1/s, auto, or null (= identified
                           #   on the plant offline, as the paper does)
steering_measured: true    # false: the car has no steering-angle sensor (the controller models
                           #   the angle from its commands; auto estimates from the yaw rate)
actuation_estimator: null  # {method: lag-fit|xcorr|prior, ...parameters} for auto
laps: 1
seed: 0
t_max: null                # s; null = max(60, 2.5 x racing-line lap time x laps)
low_level_hz: 100.0
plant_dt: 0.002            # RK4 step (s)
cycle_period: null         # s; null = next cycle when the previous finishes
measurement_noise: null    # 7 std devs (PlantState layout, SI) or null
process_noise: null        # {ax: m/s^2, ay: m/s^2, yaw: rad/s^2} or null
start: {s: 0.0, e: null, v: null}
                           # s on the centre line (m); e lateral offset from the centre line
                           # (m, + left; null = on the racing line, heading along it);
                           # v (m/s; null = racing-line speed there: a flying start)
controller_config: {}      # the controller's settings (its factory's ``config``): flat keys
                           #   of its settings class, and the nested sections
                           #   mpc: {N: 30, dt: 0.05, ...}   (MPCConfig, plan-a)
                           #   guard: {N: 20, ...}           (GuardConfig, plan-b)
                           #   obstacles: {...} or false     (ObstacleConfig, plan-a)
                           #   (dartmpc.control.registry.SECTIONS; an unknown section key is
                           #   an error at load time, a section the controller does not read
                           #   when the controller is built)
opponents:                 # scripted opponents (dartmpc.sim.opponents)
  - {name: car1, kind: vehicle, s: 200.0, e: 0.0, v: 30.0, length: 4.6, width: 2.0,
     events: [{t: 5.0, accel: 8.0, v: 0.0}]}
  - {name: box, kind: obstacle, s: 400.0, e: -2.0, length: 2.0, width: 2.0}
goal: null                 # {past: NAME, distance: M}: finished (and stopped) once the ego's
                           #   centre-line progress is M m past opponent NAME's centre
faults:                    # injected faults (dartmpc.sim.faults: kinds, levels, extra keys)
  - {kind: compute_spike, t: 8.0, level: 10, cycles: 5}
  - {kind: friction_drop, s: 300.0, level: 0.3, length: 100}
```

The defaults of controller, compensation, compute_delay and actuation_delay are the paper's
setting (Plan A, full compensation, the paper's computation delays, t_a = 30 ms); every
built-in scenario uses them (:data:`RUN_DEFAULTS`), so ``dartmpc run SCENARIO`` runs the same
controller everywhere unless told otherwise.

Relative ``trace:`` paths and track, vehicle and calibration paths in a scenario file are
resolved against the file's folder. Built-in scenarios live in ``dartmpc/data/scenarios/*.yaml`` and are named by stem.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from dartmpc.control.modes import COMPENSATION_MODES
from dartmpc.errors import ConfigError, ScenarioError
from dartmpc.sim.faults import Fault, parse_faults
from dartmpc.sim.opponents import OpponentSpec, SpeedEvent
from dartmpc.sim.outcome import Goal
from dartmpc.yamlsafe import load_yaml_file


@dataclass(frozen=True)
class StartSpec:
    """Ego start: centre-line s (m), lateral offset e (m, None = racing line), speed v."""

    s: float = 0.0
    e: float | None = None
    v: float | None = None


@dataclass(frozen=True)
class Scenario:
    """One validated scenario (see the module docstring for the meaning of each field)."""

    name: str = "scenario"
    description: str = ""
    track: str | None = None
    vehicle: str = "race-car"
    plant: str = "dartmpc"
    calibration: str | None = None
    controller: str = "plan-a"
    compensation: str = "full"
    compute_delay: str = "paper"
    actuation_delay: float = 0.03
    assumed_actuation_delay: float | str | None = None
    actuation_delay_schedule: tuple[tuple[float, float], ...] | None = None
    steering_lag: float | None = None
    steering_measured: bool = True
    assumed_steering_lag: float | str | None = None
    actuation_estimator: Mapping[str, Any] | None = None
    laps: int = 1
    seed: int = 0
    t_max: float | None = None
    low_level_hz: float = 100.0
    plant_dt: float = 0.002
    cycle_period: float | None = None
    measurement_noise: tuple[float, ...] | None = None
    process_noise: Mapping[str, float] | None = None
    start: StartSpec = field(default_factory=StartSpec)
    controller_config: Mapping[str, Any] = field(default_factory=dict)
    opponents: tuple[OpponentSpec, ...] = ()
    goal: Goal | None = None
    faults: tuple[Fault, ...] = ()
    source: str = "builtin"

    def with_overrides(self, overrides: Mapping[str, Any] | None) -> Scenario:
        """A copy with top-level fields replaced (None values ignored), validated like YAML."""
        clean = {k: v for k, v in (overrides or {}).items() if v is not None}
        if not clean:
            return self
        checked = _parse_top({**clean}, where="override")
        return dataclasses.replace(self, **checked)


RUN_DEFAULTS: dict[str, Any] = {
    k: getattr(Scenario, k) for k in ("controller", "compensation", "compute_delay",
                                      "actuation_delay", "seed", "laps")
}
"""The defaults every built-in scenario runs with (the paper's controller and delays)."""


# --- validation ------------------------------------------------------------------------------

_NUM = (int, float)


def _check(value: Any, types: tuple, key: str, where: str, nullable: bool = False) -> Any:
    if value is None and nullable:
        return None
    if isinstance(value, bool) and bool not in types:
        raise ScenarioError(f"{where}: '{key}' must be {_tname(types)}, got {value!r}")
    if not isinstance(value, types):
        raise ScenarioError(f"{where}: '{key}' must be {_tname(types)}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ScenarioError(f"{where}: '{key}' must be finite, got {value!r}")
    return value


def _tname(types: tuple) -> str:
    names = {int: "an integer", float: "a number", str: "a string", bool: "a boolean",
             dict: "a mapping", list: "a list"}
    return " or ".join(dict.fromkeys(names.get(t, t.__name__) for t in types))


def _positive(v: float | None, key: str, where: str, zero_ok: bool = False) -> None:
    if v is not None and not (v >= 0 if zero_ok else v > 0):
        raise ScenarioError(f"{where}: '{key}' must be {'>= 0' if zero_ok else '> 0'}, got {v!r}")


def _at_most(v: float | None, hi: float, key: str, where: str) -> None:
    if v is not None and v > hi:
        raise ScenarioError(f"{where}: '{key}' must be <= {hi:g}, got {v!r}")


def _unknown(d: Mapping, allowed: set[str], where: str) -> None:
    for k in d:
        if k not in allowed:
            raise ScenarioError(f"{where}: unknown key '{k}' (allowed: {', '.join(sorted(allowed))})")


_TOP_TYPES: dict[str, tuple[tuple, bool]] = {
    "name": ((str,), False), "description": ((str,), False), "track": ((str,), True),
    "vehicle": ((str,), False), "plant": ((str,), False), "calibration": ((str,), True),
    "controller": ((str,), False), "compensation": ((str,), False),
    "compute_delay": ((str,), False), "actuation_delay": (_NUM, False), "laps": ((int,), False),
    "seed": ((int,), False), "t_max": (_NUM, True), "low_level_hz": (_NUM, False),
    "plant_dt": (_NUM, False), "cycle_period": (_NUM, True), "steering_lag": (_NUM, True),
    "steering_measured": ((bool,), False),
}
#: Sane ranges (inclusive) of the top-level numbers: beyond them a run would take hours or
#: mean nothing (a 1e-7 s RK4 step, a 1e308 s horizon).
RANGES: dict[str, tuple[float, float]] = {
    "actuation_delay": (0.0, 2.0), "laps": (1, 1000), "seed": (0, 2**63 - 1),
    "t_max": (1e-3, 1e5), "low_level_hz": (1.0, 10_000.0), "plant_dt": (1e-4, 0.05),
    "cycle_period": (1e-4, 10.0), "steering_lag": (0.1, 1000.0),
}
MAX_SPEED = 150.0
"""Largest start or opponent speed (m/s)."""
MAX_NOISE = 1e3
"""Largest measurement / process noise standard deviation (SI units)."""

_ALLOWED_TOP = set(_TOP_TYPES) | {"measurement_noise", "process_noise", "start",
                                  "controller_config", "opponents", "assumed_actuation_delay",
                                  "assumed_steering_lag", "actuation_delay_schedule",
                                  "actuation_estimator", "goal", "faults"}


def _number_or_auto(d: Mapping, key: str, where: str, zero_ok: bool) -> float | str | None:
    """A number (>= 0 or > 0), the string ``auto`` or None."""
    v = d.get(key)
    if v is None or v == "auto":
        return v
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            raise ScenarioError(f"{where}: '{key}' must be a number or 'auto', got {v!r}") from None
    v = float(_check(v, _NUM, key, where))
    _positive(v, key, where, zero_ok=zero_ok)
    lo, hi = RANGES["actuation_delay" if zero_ok else "steering_lag"]
    if not lo <= v <= hi:
        raise ScenarioError(f"{where}: '{key}' must lie in [{lo:g}, {hi:g}], got {v!r}")
    return v


def _parse_actuation(d: Mapping, where: str, out: dict) -> None:
    for key, zero_ok in (("assumed_actuation_delay", True), ("assumed_steering_lag", False)):
        if key in d:
            out[key] = _number_or_auto(d, key, where, zero_ok)
    _positive(out.get("steering_lag"), "steering_lag", where)
    if d.get("actuation_delay_schedule") is not None:
        w = f"{where}: actuation_delay_schedule"
        steps = _check(d["actuation_delay_schedule"], (list,), "actuation_delay_schedule", where)
        parsed = []
        for i, st in enumerate(steps):
            st = _check(st, (dict,), f"actuation_delay_schedule[{i}]", where)
            _unknown(st, {"t", "delay"}, f"{w}[{i}]")
            if "t" not in st or "delay" not in st:
                raise ScenarioError(f"{w}[{i}]: needs 't' and 'delay'")
            t = float(_check(st["t"], _NUM, "t", f"{w}[{i}]"))
            dl = float(_check(st["delay"], _NUM, "delay", f"{w}[{i}]"))
            _positive(t, "t", f"{w}[{i}]", zero_ok=True)
            _positive(dl, "delay", f"{w}[{i}]", zero_ok=True)
            if dl > RANGES["actuation_delay"][1]:
                raise ScenarioError(f"{w}[{i}]: 'delay' must be <= "
                                    f"{RANGES['actuation_delay'][1]:g}, got {dl!r}")
            parsed.append((t, dl))
        if [p[0] for p in parsed] != sorted(p[0] for p in parsed):
            raise ScenarioError(f"{w}: steps must be in time order")
        out["actuation_delay_schedule"] = tuple(parsed)
    if d.get("actuation_estimator") is not None:
        est = dict(_check(d["actuation_estimator"], (dict,), "actuation_estimator", where))
        method = est.get("method", "lag-fit")
        from dartmpc.actuation import METHODS

        if method not in METHODS:
            raise ScenarioError(f"{where}: actuation_estimator method {method!r} unknown "
                                f"(known: {', '.join(METHODS)})")
        out["actuation_estimator"] = est


def _parse_top(d: dict, where: str) -> dict:
    _unknown(d, _ALLOWED_TOP, where)
    out: dict[str, Any] = {}
    for key, (types, nullable) in _TOP_TYPES.items():
        if key in d:
            v = _check(d[key], types, key, where, nullable)
            out[key] = float(v) if v is not None and types is _NUM else v
    if "compensation" in out and out["compensation"] not in COMPENSATION_MODES:
        raise ScenarioError(f"{where}: 'compensation' must be {'|'.join(COMPENSATION_MODES)}, "
                            f"got {out['compensation']!r}")
    _positive(out.get("actuation_delay"), "actuation_delay", where, zero_ok=True)
    _parse_actuation(d, where, out)
    for key in ("t_max", "low_level_hz", "plant_dt", "cycle_period"):
        _positive(out.get(key), key, where)
    if "plant" in out:
        from dartmpc.plants import parse_plant

        try:
            out["plant"] = parse_plant(out["plant"]).text
        except ConfigError as exc:
            raise ScenarioError(f"{where}: {exc}") from None
    if "laps" in out and out["laps"] < 1:
        raise ScenarioError(f"{where}: 'laps' must be >= 1, got {out['laps']!r}")
    if "seed" in out and out["seed"] < 0:
        raise ScenarioError(f"{where}: 'seed' must be >= 0, got {out['seed']!r}")
    for key, (lo, hi) in RANGES.items():
        if out.get(key) is not None and not lo <= out[key] <= hi:
            raise ScenarioError(f"{where}: '{key}' must lie in [{lo:g}, {hi:g}], "
                                f"got {out[key]!r}")
    if "measurement_noise" in d and d["measurement_noise"] is not None:
        mn = _check(d["measurement_noise"], (list,), "measurement_noise", where)
        if len(mn) != 7:
            raise ScenarioError(f"{where}: 'measurement_noise' needs 7 values, got {len(mn)}")
        vals = tuple(float(_check(v, _NUM, "measurement_noise", where)) for v in mn)
        for v in vals:
            _positive(v, "measurement_noise", where, zero_ok=True)
            _at_most(v, MAX_NOISE, "measurement_noise", where)
        out["measurement_noise"] = vals
    if "process_noise" in d and d["process_noise"] is not None:
        pn = _check(d["process_noise"], (dict,), "process_noise", where)
        _unknown(pn, {"ax", "ay", "yaw"}, f"{where}: process_noise")
        out["process_noise"] = {k: float(_check(v, _NUM, k, f"{where}: process_noise"))
                                for k, v in pn.items()}
        for k, v in out["process_noise"].items():
            _positive(v, k, f"{where}: process_noise", zero_ok=True)
            _at_most(v, MAX_NOISE, k, f"{where}: process_noise")
    if "start" in d:
        out["start"] = _parse_start(d["start"], where)
    if "controller_config" in d:
        cc = d["controller_config"]
        out["controller_config"] = dict(_check(cc, (dict,), "controller_config", where, True) or {})
        from dartmpc.control.registry import check_sections

        try:
            check_sections(out["controller_config"])
        except ConfigError as exc:
            raise ScenarioError(f"{where}: controller_config: {exc}") from None
    if "opponents" in d:
        ops = _check(d["opponents"], (list,), "opponents", where, True) or []
        out["opponents"] = tuple(_parse_opponent(o, i, where) for i, o in enumerate(ops))
        names = [o.name for o in out["opponents"]]
        if len(set(names)) != len(names):
            raise ScenarioError(f"{where}: opponent names must be unique, got {names}")
    if d.get("goal") is not None:
        out["goal"] = _parse_goal(d["goal"], out.get("opponents", ()), where)
    if "faults" in d:
        out["faults"] = parse_faults(d["faults"], where)
    return out


def _parse_goal(d: Any, opponents: tuple[OpponentSpec, ...], where: str) -> Goal:
    w = f"{where}: goal"
    d = _check(d, (dict,), "goal", where)
    _unknown(d, {"past", "distance"}, w)
    if "past" not in d:
        raise ScenarioError(f"{w}: 'past' (an opponent name) is required")
    past = _check(d["past"], (str,), "past", w)
    names = [o.name for o in opponents]
    if past not in names:
        raise ScenarioError(f"{w}: no opponent named {past!r} (opponents: {names})")
    dist = float(_check(d.get("distance", 20.0), _NUM, "distance", w))
    _positive(dist, "distance", w, zero_ok=True)
    return Goal(past, dist)


def _parse_start(d: Any, where: str) -> StartSpec:
    w = f"{where}: start"
    d = _check(d, (dict,), "start", where)
    _unknown(d, {"s", "e", "v"}, w)
    s = float(_check(d.get("s", 0.0), _NUM, "s", w))
    e = _check(d.get("e"), _NUM, "e", w, nullable=True)
    v = _check(d.get("v"), _NUM, "v", w, nullable=True)
    _positive(s, "s", w, zero_ok=True)
    _positive(v, "v", w, zero_ok=True)
    _at_most(v, MAX_SPEED, "v", w)
    return StartSpec(s, None if e is None else float(e), None if v is None else float(v))


_OPP_KEYS = {"name", "kind", "s", "e", "v", "length", "width", "events"}


def _parse_opponent(d: Any, i: int, where: str) -> OpponentSpec:
    w = f"{where}: opponents[{i}]"
    d = _check(d, (dict,), f"opponents[{i}]", where)
    _unknown(d, _OPP_KEYS, w)
    if "s" not in d:
        raise ScenarioError(f"{w}: 's' is required")
    kw: dict[str, Any] = {"name": _check(d.get("name", f"opponent{i}"), (str,), "name", w)}
    kw["kind"] = _check(d.get("kind", "vehicle"), (str,), "kind", w)
    for key in ("s", "e", "v", "length", "width"):
        if key in d:
            kw[key] = float(_check(d[key], _NUM, key, w))
    evs = _check(d.get("events", []), (list,), "events", w, nullable=True) or []
    events = []
    for j, ev in enumerate(evs):
        we = f"{w}: events[{j}]"
        ev = _check(ev, (dict,), f"events[{j}]", w)
        _unknown(ev, {"t", "accel", "v"}, we)
        for key in ("t", "v"):
            if key not in ev:
                raise ScenarioError(f"{we}: '{key}' is required")
        acc = ev.get("accel", math.inf)
        acc = math.inf if acc in ("inf", math.inf) else float(_check(acc, _NUM, "accel", we))
        events.append(SpeedEvent(float(_check(ev["t"], _NUM, "t", we)), acc,
                                 float(_check(ev["v"], _NUM, "v", we))))
    kw["events"] = tuple(events)
    for key, hi in (("v", MAX_SPEED), ("length", 50.0), ("width", 50.0)):
        _at_most(kw.get(key), hi, key, w)
    for ev in events:
        _at_most(ev.v, MAX_SPEED, "v", w)
    try:
        return OpponentSpec(**kw)
    except ScenarioError as exc:
        raise ScenarioError(f"{w}: {exc}") from None


# --- loading ---------------------------------------------------------------------------------

def _scenario_dir():
    return resources.files("dartmpc") / "data" / "scenarios"


def builtin_scenario_names() -> list[str]:
    """Names of the scenarios shipped in ``dartmpc/data/scenarios``."""
    d = _scenario_dir()
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".yaml"))


def parse_scenario(data: Any, *, name: str, source: str, base_dir: Path | None = None) -> Scenario:
    """Validate a decoded YAML mapping into a :class:`Scenario`."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a mapping, got {type(data).__name__}")
    fields_ = _parse_top(data, where=source)
    fields_.setdefault("name", name)
    if base_dir is not None:
        fields_ = _resolve_paths(fields_, base_dir)
    return Scenario(**fields_, source=source)


def _resolve_paths(f: dict, base: Path) -> dict:
    for key in ("track", "vehicle", "calibration"):
        val = f.get(key)
        if val and ("/" in val or val.endswith((".csv", ".txt", ".yaml", ".yml"))):
            p = Path(val)
            f[key] = str(p if p.is_absolute() else (base / p))
    cd = f.get("compute_delay", "")
    if cd.startswith("trace:"):
        rest = cd[len("trace:"):]
        candidates = [(rest, "")]
        if ":" in rest:
            head, col = rest.rsplit(":", 1)
            candidates.append((head, ":" + col))
        for path, tail in candidates:
            if not Path(path).is_absolute() and (base / path).is_file():
                f["compute_delay"] = f"trace:{base / path}{tail}"
                break
    return f


def load_scenario(spec: str | Path) -> Scenario:
    """A built-in scenario by name, or a scenario YAML file by path.

    Raises:
        ScenarioError: unknown name, unreadable file, invalid YAML or schema violation.
    """
    text = str(spec)
    if text in builtin_scenario_names():
        res = _scenario_dir() / f"{text}.yaml"
        return parse_scenario(yaml.safe_load(res.read_text()), name=text, source="builtin")
    path = Path(text)
    if not path.is_file():
        raise ScenarioError(
            f"unknown scenario {text!r}: not a built-in ({', '.join(builtin_scenario_names())}) "
            "and no such file"
        )
    data = load_yaml_file(path, ScenarioError, "cannot read scenario")
    return parse_scenario(data, name=path.stem, source=str(path), base_dir=path.parent)


def check_on_track(sc: Scenario, track: Any) -> None:
    """Refuse a start or an opponent outside ``track``'s boundaries (ScenarioError naming it).

    A centre of the footprint on or beyond a boundary (``e`` outside ``[-w_right, w_left]``
    at ``s``), and on an open track an ``s`` beyond its end, are errors.
    """
    items = [("start", sc.start.s, sc.start.e)]
    items += [(f"opponent {o.name!r}", o.s, o.e) for o in sc.opponents]
    for what, s, e in items:
        if not track.closed and not 0.0 <= s <= track.length:
            raise ScenarioError(f"{sc.source}: {what} at s = {s:g} m lies beyond the end of "
                                f"the open track {track.name} ({track.length:.1f} m)")
        if e is None:
            continue
        sw = float(track.wrap(s))
        wl = float(track.width_left(sw))
        wr = float(track.width_right(sw))
        if not -wr < e < wl:
            raise ScenarioError(f"{sc.source}: {what} at s = {s:g} m, e = {e:g} m lies off "
                                f"the track {track.name} (room there: -{wr:.2f} .. {wl:.2f} m)")
