"""Campaigns: closed-loop runs over tracks x delays x seeds x controllers x compensation modes.

A campaign is described by a YAML file (strictly validated, see :class:`CampaignConfig`). Every
combination becomes one :class:`RunSpec` with a stable id (a hash of its fields); a finished run
is stored atomically as ``OUT/runs/<id>.json``, so a campaign that is killed half-way resumes
without redoing finished runs. A stored run is reused only when its :func:`cache_key` matches:
the spec, the code and install that change numerics (:mod:`dartmpc.provenance`) and the bytes
of the input files the spec names (scenario, track, delay trace); a stale run is recomputed. A run that raises is recorded with its error and never aborts the
campaign. Executors: ``local`` (a process pool) or ``dask:ADDRESS`` (an existing Dask cluster;
extra ``cluster``). Results: one tidy table (``results.csv``, plus ``results.parquet`` when
pyarrow is installed), ``summary.json``/``summary.md`` and plots.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, fields
from itertools import product
from pathlib import Path
from typing import Any

from dartmpc.errors import ConfigError
from dartmpc.validate import check_output_dir
from dartmpc.yamlsafe import load_yaml_file

#: Columns of the tidy result table, in order (one row per run).
TABLE_COLUMNS: tuple[str, ...] = (
    "run_id", "scenario", "track", "controller", "compensation", "compute_delay",
    "actuation_delay", "seed", "laps", "vehicle", "plant", "status", "error", "finished",
    "off_track", "clean", "completed", "stop_reason", "lap_time_s", "goal_time_s",
    "boundary_violations", "max_violation_m", "collisions", "min_gap_m", "rms_e1_m",
    "max_abs_e1_m", "mean_speed_mps", "plan_ms_median", "plan_ms_p99", "qp_ms_median",
    "qp_ms_p99", "mpc_ms_median", "mpc_ms_p99", "infeasible_cycles",
    "fallback_cycles", "delay_bound_coverage", "sim_time_s", "wall_time_s",
    "steering_lag", "assumed_actuation_delay", "assumed_steering_lag", "t_a_used_median_s",
    "t_a_abs_error_ms", "K_delta_rel_error", "bound_coverage", "used_coverage",
    "valid_fraction", "fault", "fault_kind", "fault_label", "fault_level", "fault_injected",
    "fault_onset_t_s", "fault_onset_speed_mps", "fault_unavoidable", "impact_speed_mps",
    "min_impact_speed_mps", "cache_key",
)
"""``completed`` is an alias of ``finished`` and ``mpc_ms_*`` of ``plan_ms_*`` (old readers);
``cache_key`` says which code and install made the row (:func:`cache_key`)."""


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run of a campaign (all fields are plain, picklable values)."""

    scenario: str
    track: str
    controller: str
    compensation: str
    compute_delay: str
    actuation_delay: float
    seed: int
    laps: int = 1
    t_max: float | None = None
    vehicle: str | None = None
    plant: str | None = None
    calibration: str | None = None
    steering_lag: float | None = None              # the plant's K_delta (None: preset)
    assumed_actuation_delay: float | str | None = None   # s, "auto", None: the truth
    assumed_steering_lag: float | str | None = None      # 1/s, "auto", None: identified
    fault: str | None = None        # one fault (dartmpc.sim.faults) as canonical JSON

    @property
    def run_id(self) -> str:
        """Stable 12-hex-digit id derived from every field (vehicle, plant, calibration and
        the actuation fields only when set, so the ids of campaigns without them are
        unchanged)."""
        fields_ = {k: v for k, v in asdict(self).items()
                   if v is not None or k not in _OPTIONAL_FIELDS}
        blob = json.dumps(fields_, sort_keys=True).encode()
        return hashlib.sha1(blob).hexdigest()[:12]


_ACTUATION_FIELDS = ("steering_lag", "assumed_actuation_delay", "assumed_steering_lag")
_OPTIONAL_FIELDS = ("vehicle", "plant", "calibration", *_ACTUATION_FIELDS, "fault")


@dataclass(frozen=True)
class CampaignConfig:
    """A campaign YAML file. Every list key is a dimension of the full-factorial grid.

    Example::

        name: delay-sweep
        scenario: lap
        tracks: [dart-gp, ../shared/data/racetrack-database/tracks/Monza.csv]
        controllers: [plan-a]
        compensations: [none, full]
        compute_delays: [paper]
        actuation_delays: [0.0, 0.05, 0.1]
        seeds: [0, 1]
        laps: 1
        vehicles: [race-car, ../my-car.yaml]   # optional; default: the scenario's vehicle
        plants: [dartmpc, commonroad-std]      # optional; default: the scenario's plant
        calibration: null                      # optional calibration YAML for every run

    The actuation axes (each entry a number or null; the assumptions also ``auto``):
    ``steering_lags`` (the plant's K_delta, 1/s; null: the preset's),
    ``assumed_actuation_delays`` (s; null: told the truth) and ``assumed_steering_lags``
    (1/s; null: identified on the plant). With ``paired_assumptions: true`` the two
    assumption lists are zipped (one arm per position, e.g. [null, 0.03, auto] with
    [null, 11, auto]: truth, preset, estimated) instead of crossed.

    ``faults`` (:mod:`dartmpc.sim.faults`) is one more axis: each entry a fault mapping with
    ``levels: [...]`` (or one ``level``), one run per level (and per everything else), or
    null (the fault-free runs, which the report counts as level 0 of every fault); the run's
    fault replaces the scenario's own ``faults``. Example::

        faults:
          - null
          - {kind: compute_spike, s: 140, cycles: 5, levels: [5, 10, 20]}
          - {kind: friction_drop, s: 140, length: 60, levels: [0, 0.2, 0.4]}

    With faults the sweep also writes ``faults.json`` / ``faults.md``
    (:mod:`dartmpc.experiments.fault_report`).
    """

    name: str = "campaign"
    scenario: str = "lap"
    tracks: tuple[str, ...] = ("dart-gp",)
    controllers: tuple[str, ...] = ("plan-a",)
    compensations: tuple[str, ...] = ("full",)
    compute_delays: tuple[str, ...] = ("paper",)
    actuation_delays: tuple[float, ...] = (0.03,)
    seeds: tuple[int, ...] = (0,)
    laps: int = 1
    t_max: float | None = None
    vehicles: tuple[str | None, ...] = (None,)
    plants: tuple[str | None, ...] = (None,)
    calibration: str | None = None
    steering_lags: tuple[float | None, ...] = (None,)
    assumed_actuation_delays: tuple[float | str | None, ...] = (None,)
    assumed_steering_lags: tuple[float | str | None, ...] = (None,)
    paired_assumptions: bool = False
    faults: tuple[str | None, ...] = (None,)
    base_dir: Path = field(default=Path("."), compare=False)

    @classmethod
    def from_dict(cls, data: Any, base_dir: Path = Path(".")) -> CampaignConfig:
        """Validate a parsed YAML mapping; unknown keys and wrong types are ConfigErrors."""
        if not isinstance(data, dict):
            raise ConfigError("campaign config must be a mapping of keys to values")
        known = {f.name for f in fields(cls)} - {"base_dir"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"campaign config: unknown key '{unknown[0]}' (known: {sorted(known)})")
        kw: dict[str, Any] = {}
        for key, value in data.items():
            if key in ("name", "scenario"):
                kw[key] = _typed(key, value, str)
            elif key == "calibration":
                kw[key] = None if value is None else _typed(key, value, str)
            elif key == "laps":
                kw[key] = _typed(key, value, int)
                if kw[key] < 1:
                    raise ConfigError("campaign config: 'laps' must be >= 1")
            elif key == "t_max":
                kw[key] = None if value is None else float(_typed(key, value, (int, float)))
                if kw[key] is not None and not kw[key] > 0:
                    raise ConfigError(f"campaign config: 't_max' must be > 0, got {value!r}")
            elif key == "faults":
                kw[key] = _fault_axis(value)
            elif key == "paired_assumptions":
                if not isinstance(value, bool):
                    raise ConfigError(f"campaign config: '{key}' must be true or false")
                kw[key] = value
            elif key in ("steering_lags", "assumed_actuation_delays", "assumed_steering_lags"):
                items = value if isinstance(value, list) else [value]
                if not items:
                    raise ConfigError(f"campaign config: '{key}' must not be empty")
                kw[key] = tuple(_actuation_value(key, v) for v in items)
            else:
                items = value if isinstance(value, list) else [value]
                if not items:
                    raise ConfigError(f"campaign config: '{key}' must not be empty")
                if key == "actuation_delays":
                    vals = tuple(float(_typed(key, v, (int, float))) for v in items)
                    if any(v < 0 for v in vals):
                        raise ConfigError("campaign config: 'actuation_delays' must be >= 0")
                    kw[key] = vals
                elif key == "seeds":
                    kw[key] = tuple(_typed(key, v, int) for v in items)
                    if any(v < 0 for v in kw[key]):
                        raise ConfigError("campaign config: 'seeds' must be >= 0")
                elif key == "plants":
                    from dartmpc.plants import parse_plant

                    kw[key] = tuple(parse_plant(_typed(key, v, str)).text for v in items)
                else:
                    kw[key] = tuple(str(_typed(key, v, (str, int, float))) for v in items)
        cfg = cls(base_dir=base_dir, **kw)
        if cfg.paired_assumptions and (len(cfg.assumed_actuation_delays)
                                       != len(cfg.assumed_steering_lags)):
            raise ConfigError("campaign config: paired_assumptions needs assumed_actuation_delays"
                              " and assumed_steering_lags of one length")
        return cfg

    @classmethod
    def load(cls, path: str | Path) -> CampaignConfig:
        """Load and validate a campaign YAML file."""
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"campaign config {p}: no such file")
        data = load_yaml_file(p, ConfigError, "campaign config")
        return cls.from_dict(data, base_dir=p.parent)

    def runs(self) -> list[RunSpec]:
        """The full-factorial list of runs (track paths resolved relative to the config file)."""
        tracks = [self._resolve_track(t) for t in self.tracks]
        vehicles = [None if v is None else self._resolve_track(v) for v in self.vehicles]
        calib = None if self.calibration is None else self._resolve_track(self.calibration)
        scenario = self._resolve_track(self.scenario)
        arms = (list(zip(self.assumed_actuation_delays, self.assumed_steering_lags))
                if self.paired_assumptions
                else list(product(self.assumed_actuation_delays, self.assumed_steering_lags)))
        grid = product(self.faults, tracks, self.controllers, self.compensations,
                       self.compute_delays, self.actuation_delays, self.seeds, vehicles,
                       self.plants, self.steering_lags, arms)
        return [RunSpec(scenario, tr, c, m, d, a, s, self.laps, self.t_max, v, p, calib,
                        k, at, ak, f)
                for f, tr, c, m, d, a, s, v, p, k, (at, ak) in grid]

    def _resolve_track(self, spec: str) -> str:
        """A file path relative to the config file (scenarios, tracks, vehicles,
        calibrations); a name (built-in) as it is."""
        if any(spec.endswith(ext) for ext in (".csv", ".txt", ".yaml", ".yml")):
            p = Path(spec)
            return str(p if p.is_absolute() else (self.base_dir / p).resolve())
        return spec


def _fault_axis(value: Any) -> tuple[str | None, ...]:
    """The ``faults`` axis: each entry (a fault mapping with ``levels`` or ``level``) expanded
    into one canonical JSON fault per level, validated (:func:`dartmpc.sim.faults.parse_fault`)."""
    from dartmpc.sim.faults import parse_fault

    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError("campaign config: 'faults' must not be empty")
    out: list[str | None] = []
    for i, entry in enumerate(items):
        where = f"campaign config: faults[{i}]"
        if entry is None:   # the fault-free runs (every fault's level 0 in the report)
            out.append(None)
            continue
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: a fault mapping with 'levels', got {entry!r}")
        if ("levels" in entry) == ("level" in entry):
            raise ConfigError(f"{where}: give 'levels: [...]' or one 'level'")
        levels = entry["levels"] if "levels" in entry else [entry["level"]]
        if not isinstance(levels, list) or not levels:
            raise ConfigError(f"{where}: 'levels' must be a non-empty list")
        base = {k: v for k, v in entry.items() if k not in ("levels", "level")}
        for lv in levels:
            fault = parse_fault({**base, "level": lv}, where)
            out.append(json.dumps(fault.as_dict(), sort_keys=True))
    if len(set(out)) != len(out):
        raise ConfigError("campaign config: 'faults' lists one fault and level twice")
    return tuple(out)


def _actuation_value(key: str, value: Any) -> float | str | None:
    """An actuation axis entry: None, a number (>= 0; K_delta > 0) or, for the assumptions,
    ``auto``."""
    if value is None:
        return None
    if value == "auto" and key.startswith("assumed_"):
        return "auto"
    v = float(_typed(key, value, (int, float)))
    if v < 0 or (v == 0 and key != "assumed_actuation_delays"):
        raise ConfigError(f"campaign config: '{key}' has invalid value {value!r}")
    return v


def _typed(key: str, value: Any, types: type | tuple[type, ...]) -> Any:
    if isinstance(value, bool) or not isinstance(value, types):
        raise ConfigError(f"campaign config: '{key}' has invalid value {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"campaign config: '{key}' must be finite, got {value!r}")
    return value


#: Largest grid a campaign runs without ``confirm=True`` (the CLI's ``--yes``).
CONFIRM_ABOVE_RUNS = 1000


def check_campaign(config: CampaignConfig, *, confirm: bool = False) -> int:
    """Validate every axis value of the grid before any run starts; return the run count.

    Checks: the scenario loads; each track is a built-in name or a loadable file; each
    controller is registered and accepts the scenario's ``controller_config``; each
    compensation mode and compute-delay spec is valid; every
    actuation delay, seed, ``laps`` and ``t_max`` lies in the scenario's ranges; a grid of
    more than :data:`CONFIRM_ABOVE_RUNS` runs needs ``confirm``. Raises ConfigError (or a
    subclass) naming the first problem.
    """
    from dartmpc.control.compensation import check_mode
    from dartmpc.control.registry import CONTROLLERS, check_settings, controller_names
    from dartmpc.delay import parse_compute_delay
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.track import load_track
    from dartmpc.vehicle.spec import load_vehicle

    arms = (len(config.assumed_actuation_delays) if config.paired_assumptions
            else len(config.assumed_actuation_delays) * len(config.assumed_steering_lags))
    n = arms * math.prod(len(a) for a in (
        config.tracks, config.controllers, config.compensations, config.compute_delays,
        config.actuation_delays, config.seeds, config.vehicles, config.plants,
        config.steering_lags, config.faults))
    if n > CONFIRM_ABOVE_RUNS and not confirm:
        raise ConfigError(f"campaign {config.name!r}: {n} runs is more than "
                          f"{CONFIRM_ABOVE_RUNS}; confirm with --yes")
    sc = load_scenario(config._resolve_track(config.scenario))
    for c in config.controllers:
        if c not in CONTROLLERS:
            raise ConfigError(f"campaign config: unknown controller {c!r} "
                              f"(known: {', '.join(controller_names())})")
    for m in config.compensations:
        check_mode(m)
    for d in config.compute_delays:
        parse_compute_delay(d)
    for c in config.controllers:   # the scenario's settings as each controller reads them
        for d in config.compute_delays:
            try:
                check_settings(c, sc.controller_config, d)
            except ConfigError as exc:
                raise ConfigError(f"campaign config: controller {c} in scenario "
                                f"{sc.name!r}: {exc}") from exc
    for t in config.tracks:
        if t:
            load_track(config._resolve_track(t))
    for v in config.vehicles:
        if v:
            load_vehicle(config._resolve_track(v))
    for a in config.actuation_delays:
        sc.with_overrides({"actuation_delay": a})
    for seed in config.seeds:
        sc.with_overrides({"seed": seed})
    for key, values in (("steering_lag", config.steering_lags),
                        ("assumed_actuation_delay", config.assumed_actuation_delays),
                        ("assumed_steering_lag", config.assumed_steering_lags)):
        for v in values:
            sc.with_overrides({key: v})
    sc.with_overrides({"laps": config.laps, "t_max": config.t_max})
    if any(config.faults):
        from dartmpc.plants import parse_plant
        from dartmpc.sim.run import check_fault_plant

        faults = [sc.with_overrides({"faults": [json.loads(f)]}).faults[0]
                  for f in config.faults if f]
        for p in config.plants:
            check_fault_plant(faults, parse_plant(p or sc.plant))
    return n


# --- running ----------------------------------------------------------------------------------


def _spec_files(spec: RunSpec) -> list[str]:
    """Input files a spec names (scenario, track, vehicle or calibration file, a ``trace:``
    delay source)."""
    files = [p for p in (spec.scenario, spec.track, spec.vehicle, spec.calibration)
             if p and Path(p).is_file()]
    if spec.compute_delay.startswith("trace:"):
        rest = spec.compute_delay[len("trace:"):]
        head = rest.rsplit(":", 1)[0] if ":" in rest and not Path(rest).is_file() else rest
        files.append(head)
    return files


def cache_key(spec: RunSpec) -> str:
    """What a stored run must match to be reused: the spec's id, the code and install
    fingerprint (:func:`dartmpc.provenance.fingerprint_id`) and the input files' digests."""
    from dartmpc.provenance import file_digest, fingerprint_id

    blob = json.dumps({"run": spec.run_id, "code": fingerprint_id(),
                       "files": {f: file_digest(f) for f in _spec_files(spec)}}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def fresh_rows(out_root: str | Path, specs: Iterable[RunSpec]) -> dict[str, dict[str, Any]]:
    """The stored runs of ``specs`` that may be reused (cache key matches), by run id."""
    stored = load_rows(out_root)
    out = {}
    for spec in specs:
        row = stored.get(spec.run_id)
        if row is not None and row.get("cache_key") == cache_key(spec):
            out[spec.run_id] = row
    return out


def execute_run(spec: RunSpec, out_root: str | None = None) -> dict[str, Any]:
    """Run one spec; never raises. Returns a table row (status 'ok' or 'error')."""
    from dartmpc.sim.run import run_scenario

    row: dict[str, Any] = {"run_id": spec.run_id, **asdict(spec), "cache_key": cache_key(spec)}
    row.pop("t_max", None)
    t0 = time.perf_counter()
    try:
        overrides: dict[str, Any] = {
            "controller": spec.controller, "compensation": spec.compensation,
            "compute_delay": spec.compute_delay, "actuation_delay": spec.actuation_delay,
            "seed": spec.seed, "laps": spec.laps,
        }
        if spec.track:  # empty: the scenario's own track
            overrides["track"] = spec.track
        if spec.t_max is not None:
            overrides["t_max"] = spec.t_max
        for key in ("vehicle", "plant", "calibration"):
            if getattr(spec, key) is not None:
                overrides[key] = getattr(spec, key)
        for key in _ACTUATION_FIELDS:
            overrides[key] = getattr(spec, key)
        if spec.fault is not None:
            overrides["faults"] = [json.loads(spec.fault)]
        run_dir = None if out_root is None else str(Path(out_root) / "runs" / spec.run_id)
        result = run_scenario(spec.scenario, overrides, out_dir=run_dir, progress=False)
        row.update(_flatten(result))
        row["status"], row["error"] = "ok", ""
    except Exception as exc:  # noqa: BLE001 - a failed run is recorded, never aborts the campaign
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        row["traceback"] = traceback.format_exc(limit=8)
    row.setdefault("wall_time_s", time.perf_counter() - t0)
    return {k: row.get(k) for k in TABLE_COLUMNS} | (
        {"traceback": row["traceback"]} if "traceback" in row else {}) | (
        {"partial": True} if row.get("partial") else {})


def _flatten(result: dict[str, Any]) -> dict[str, Any]:
    flat = {k: v for k, v in result.items() if not isinstance(v, dict)}
    for name in ("plan_ms", "qp_ms", "mpc_ms"):
        stats = result.get(name) or {}
        flat[f"{name}_median"], flat[f"{name}_p99"] = stats.get("median"), stats.get("p99")
    flat["delay_bound_coverage"] = (result.get("delay_bound") or {}).get("coverage")
    act = result.get("actuation") or {}
    for key in ("t_a_used_median_s", "t_a_abs_error_ms", "K_delta_rel_error", "bound_coverage",
                "used_coverage", "valid_fraction"):
        flat[key] = act.get(key)
    faults = result.get("faults") or []
    if faults:   # the axis' fault is the run's last (it replaces the scenario's)
        f = faults[-1]
        phys = f.get("physics") or {}
        flat.update({"fault_kind": f["kind"], "fault_label": f["label"],
                     "fault_level": f["level"], "fault_injected": f["injected"],
                     "fault_onset_t_s": f["onset_t_s"],
                     "fault_onset_speed_mps": f["onset_speed_mps"],
                     "fault_unavoidable": phys.get("unavoidable"),
                     "impact_speed_mps": f.get("impact_speed_mps"),
                     "min_impact_speed_mps": phys.get("min_impact_speed_mps")})
    for key in ("scenario", "track", "controller", "compensation"):
        flat.pop(key, None)  # keep the spec's own (exact) values
    return flat


def store_row(out_root: Path, row: dict[str, Any]) -> None:
    """Write one finished run's record ``row`` to ``OUT/runs/<run_id>.json`` (atomically),
    where :func:`load_rows` and :func:`fresh_rows` find it."""
    path = out_root / "runs" / f"{row['run_id']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(row, sort_keys=True, default=_json_default))
    os.replace(tmp, path)  # atomic: a killed campaign never leaves a half-written record


def _json_default(obj: Any) -> Any:
    return obj.tolist() if hasattr(obj, "tolist") else str(obj)


def load_rows(out_root: str | Path) -> dict[str, dict[str, Any]]:
    """Finished runs stored under ``OUT/runs`` keyed by run id."""
    rows = {}
    for path in sorted((Path(out_root) / "runs").glob("*.json")):
        try:
            row = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue  # an unreadable record is simply run again
        rows[row["run_id"]] = row
    return rows


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process end when ``parent_pid`` dies, even by SIGKILL: on Linux
    the kernel sends it SIGTERM (``prctl(PR_SET_PDEATHSIG)``), elsewhere a daemon thread
    polls the parent id every second. A worker whose parent is already gone exits at once."""
    import signal
    import sys
    import threading

    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)   # PR_SET_PDEATHSIG = 1
    else:  # pragma: no cover - not Linux
        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()
    if os.getppid() != parent_pid:
        os._exit(1)


def _local_results(specs: list[RunSpec], out: str, workers: int) -> Iterator[dict[str, Any]]:
    if workers <= 1:
        for spec in specs:
            yield execute_run(spec, out)
        return
    with ProcessPoolExecutor(max_workers=workers, initializer=die_with_parent,
                             initargs=(os.getpid(),)) as pool:
        pending = {pool.submit(execute_run, spec, out) for spec in specs}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield fut.result()


def _dask_results(specs: list[RunSpec], out: str, address: str) -> Iterator[dict[str, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        raise ConfigError("executor 'dask:...' needs the 'cluster' extra (dask, distributed)") from exc
    try:
        client = Client(address, timeout="10s")
    except OSError as exc:
        raise ConfigError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc
    try:
        futures = client.map(execute_run, specs, out_root=out, pure=False)
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()


def run_campaign(
    config: CampaignConfig,
    out: str | Path,
    *,
    executor: str = "local",
    workers: int = 2,
    on_row: Callable[[dict[str, Any], int, int], None] | None = None,
    confirm: bool = False,
) -> list[dict[str, Any]]:
    """Run (or resume) a campaign; returns every run's row in grid order.

    The grid is validated first (:func:`check_campaign`; ``confirm`` allows more than
    :data:`CONFIRM_ABOVE_RUNS` runs). ``executor`` is ``local`` or ``dask:ADDRESS``. ``on_row(row, done, total)`` is called as
    each run finishes (progress reporting).
    """
    if executor != "local" and not (executor.startswith("dask:") and len(executor) > 5):
        raise ConfigError(f"unknown executor {executor!r} (use 'local' or 'dask:ADDRESS')")
    check_campaign(config, confirm=confirm)
    out_root = check_output_dir(out)
    out_root.mkdir(parents=True, exist_ok=True)
    specs = config.runs()
    finished = fresh_rows(out_root, specs)
    todo = [s for s in specs if s.run_id not in finished]
    if executor == "local":
        results: Iterable[dict[str, Any]] = _local_results(todo, str(out_root), workers)
    else:
        results = _dask_results(todo, str(out_root), executor[5:])
    done = len(specs) - len(todo)
    for row in results:
        if row.get("partial"):   # interrupted (SIGINT / SIGTERM): run again on resume
            continue
        store_row(out_root, row)
        finished[row["run_id"]] = row
        done += 1
        if on_row is not None:
            on_row(row, done, len(specs))
    rows = [finished[s.run_id] for s in specs if s.run_id in finished]
    write_outputs(rows, out_root)
    return rows


# --- reporting --------------------------------------------------------------------------------


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (scipy's ``binomtest``); NaN for n = 0.

    Clamped so the rate itself stays inside its interval also at roundoff (6 of 6 once gave an
    upper end of 0.9999999999999999 and a negative error bar in the campaign plot)."""
    if n == 0:
        return (float("nan"), float("nan"))
    from scipy.stats import binomtest

    ci = binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    p = successes / n
    return (max(0.0, min(p, float(ci.low))), min(1.0, max(p, float(ci.high))))


def summarize(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary row per (controller, compensation, compute_delay, actuation_delay,
    steering_lag, assumed_actuation_delay, assumed_steering_lag, fault)."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        key = (row["controller"], row["compensation"], row["compute_delay"], row["actuation_delay"],
               row.get("steering_lag"), row.get("assumed_actuation_delay"),
               row.get("assumed_steering_lag"), row.get("fault"))
        groups.setdefault(key, []).append(row)
    summary = []
    for (ctrl, comp, cdel, adel, lag, a_ta, a_lag, fault), members in sorted(
            groups.items(), key=lambda kv: str(kv[0])):
        ok = [r for r in members if r["status"] == "ok"]
        n = len(ok)
        viol = sum(1 for r in ok if (r["boundary_violations"] or 0) > 0)
        coll = sum(1 for r in ok if (r["collisions"] or 0) > 0)
        laps = sorted(r["lap_time_s"] for r in ok if r.get("lap_time_s") is not None)
        summary.append({
            "controller": ctrl, "compensation": comp, "compute_delay": cdel,
            "actuation_delay": adel, "runs": len(members), "errors": len(members) - n,
            "finished": sum(1 for r in ok if r.get("finished")),
            "off_track": sum(1 for r in ok if r.get("off_track")),
            "clean": sum(1 for r in ok if r.get("clean")),
            "completed": sum(1 for r in ok if r.get("finished")),  # alias of finished
            "violation_rate": viol / n if n else None,
            "violation_rate_ci95": list(wilson_interval(viol, n)),
            "collision_rate": coll / n if n else None,
            "collision_rate_ci95": list(wilson_interval(coll, n)),
            "lap_time_median_s": _quantile(laps, 0.5),
            "lap_time_p10_s": _quantile(laps, 0.1),
            "lap_time_p90_s": _quantile(laps, 0.9),
            "steering_lag": lag, "assumed_actuation_delay": a_ta, "assumed_steering_lag": a_lag,
            "fault": fault,
            "t_a_abs_error_ms_median": _quantile(
                [r["t_a_abs_error_ms"] for r in ok if r.get("t_a_abs_error_ms") is not None], 0.5),
            "bound_coverage_min": min((r["bound_coverage"] for r in ok
                                       if r.get("bound_coverage") is not None), default=None),
        })
    return summary


def _quantile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    import numpy as np

    return float(np.quantile(values, q))


def write_outputs(rows: list[dict[str, Any]], out_root: Path) -> None:
    """Write the tidy table, the summary (JSON + Markdown) and the plots."""
    import csv

    table = out_root / "results.csv"
    with table.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(TABLE_COLUMNS), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in TABLE_COLUMNS})
    try:
        import pandas as pd

        table_rows = [{k: r.get(k) for k in TABLE_COLUMNS} for r in rows]
        for r in table_rows:   # numbers or "auto": one string column in parquet
            for k in ("assumed_actuation_delay", "assumed_steering_lag"):
                r[k] = None if r[k] is None else str(r[k])
        pd.DataFrame(table_rows).to_parquet(out_root / "results.parquet", index=False)
    except ImportError:
        pass
    summary = summarize(rows)
    if any(r.get("fault") for r in rows):
        from dartmpc.experiments.fault_report import write_fault_report

        write_fault_report(rows, out_root)
    (out_root / "summary.json").write_text(json.dumps(summary, indent=2))
    (out_root / "summary.md").write_text(summary_markdown(summary))
    if rows:
        from dartmpc.viz.campaign_plots import plot_campaign

        plot_campaign(rows, summary, out_root)


def summary_markdown(summary: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table."""
    head = ("| controller | compensation | compute delay | t_a (s) | K_δ (1/s) | assumed t_a / K_δ "
            "| runs | errors | finished | off track | clean "
            "| violation rate [95 % CI] | collision rate [95 % CI] | lap time median (s) "
            "| t_a error median (ms) | bound coverage (min) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for s in summary:
        vr, vci = s["violation_rate"], s["violation_rate_ci95"]
        cr, cci = s["collision_rate"], s["collision_rate_ci95"]
        lt = s["lap_time_median_s"]
        lines.append(
            f"| {s['controller']} | {s['compensation']} | {s['compute_delay']} "
            f"| {s['actuation_delay']:g} | {_opt(s.get('steering_lag'))} "
            f"| {_opt(s.get('assumed_actuation_delay'))} / {_opt(s.get('assumed_steering_lag'))} "
            f"| {s['runs']} | {s['errors']} | {s['finished']} | {s['off_track']} | {s['clean']} "
            f"| {_rate(vr, vci)} | {_rate(cr, cci)} | {'—' if lt is None else f'{lt:.2f}'} "
            f"| {_opt(s.get('t_a_abs_error_ms_median'), '.1f')} "
            f"| {_opt(s.get('bound_coverage_min'), '.2f')} |")
    return head + "\n".join(lines) + "\n"


def _opt(value: Any, fmt: str = "g") -> str:
    """A summary cell: ``—`` for None (truth / preset), else the value."""
    if value is None:
        return "—"
    return value if isinstance(value, str) else format(value, fmt)


def _rate(rate: float | None, ci: list[float]) -> str:
    if rate is None:
        return "—"
    return f"{rate:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"
