"""``run_scenario``: one closed-loop run from a scenario to the result dict and output files.

Random streams: one ``numpy.random.SeedSequence(seed)`` is spawned into independent
generators for the simulator (computation-delay samples, measurement noise) and the plant
(process noise); the controller gets ``reset(seed)``. With a non-``measured`` compute-delay
spec the same seed gives a byte-identical ``trajectory.csv``; ``measured`` (and
``measured*K``) use the controller's real wall-clock time and are not reproducible.

``wall_time_s`` is the wall-clock of the simulation loop only (not track loading, racing-line
computation, metric evaluation or file output). The ``lap`` start (s = 0, e and v null) is a
flying start on the racing line in steady cornering at the racing line's speed there.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dartmpc.errors import ConfigError
from dartmpc.sim.output import clear_run_folder, stop_on_signals
from dartmpc.sim.scenario import Scenario, check_on_track, load_scenario
from dartmpc.validate import check_output_dir

if TYPE_CHECKING:  # the types of RunSetup / World (imported lazily at run time)
    from dartmpc.control.base import Controller
    from dartmpc.delay.sources import ComputeDelaySource
    from dartmpc.planning.raceline import RacingLine
    from dartmpc.plants import PlantSpec
    from dartmpc.plants.base import Plant
    from dartmpc.sim.opponents import Opponent
    from dartmpc.sim.simulator import SimConfig, SimLog
    from dartmpc.track import Track
    from dartmpc.vehicle.params import VehicleParams

log = logging.getLogger("dartmpc.sim")

RESULT_FILES = ("result.json", "trajectory.csv", "replay.npz", "trajectory.png", "signals.png",
                "delay.png")


def start_state(track, racing_line, vehicle, *, s: float = 0.0, e: float | None = None,
                v: float | None = None) -> np.ndarray:
    """Initial plant state (PlantState layout) of a scenario start: at centre-line arc length
    ``s`` (m) with lateral offset ``e`` (m, + left; None: on the racing line) and speed ``v``
    (m/s; None: the racing line's speed there), heading along the line, in steady cornering
    on the racing line's curvature (r = v kappa, steering angle atan(wheelbase kappa)).
    The ``lap`` scenario is ``s = 0``, ``e = v = None``: a flying start on the racing line."""
    reference, speed_at = racing_line.as_reference(), racing_line.speed_at
    s0 = float(track.wrap(s))
    if e is not None:
        x, y = np.asarray(track.to_cartesian(s0, e)).reshape(2)
        psi = float(track.heading(s0))
        s_r = float(np.asarray(reference.to_frenet(np.array([[x, y]]))[0]).reshape(-1)[0])
    else:
        # the racing-line point whose centre-line foot point is s0 (dense local search)
        guess = float(np.asarray(reference.to_frenet(track.position(np.array([s0]))))[0][0])
        cand = reference.wrap(guess + np.linspace(-15.0, 15.0, 601))
        cs = np.asarray(track.to_frenet(reference.position(cand))[0], dtype=float)
        d = (cs - s0 + 0.5 * track.length) % track.length - 0.5 * track.length
        s_r = float(cand[int(np.argmin(np.abs(d)))])
        x, y = np.asarray(reference.position(s_r)).reshape(2)
        psi = float(reference.heading(s_r))
    v = v if v is not None else float(np.asarray(speed_at(s_r)).reshape(-1)[0])
    return cornering_state(float(x), float(y), psi, v, float(reference.curvature(s_r)),
                           vehicle.wheelbase)


def cornering_state(x: float, y: float, psi: float, v: float, kappa: float,
                    wheelbase: float) -> np.ndarray:
    """Plant state at pose (x, y, psi) (m, m, rad), speed v (m/s), in steady cornering on
    curvature ``kappa`` (1/m): yaw rate v kappa, kinematic steering angle atan(wheelbase kappa)."""
    from dartmpc.vehicle import initial_state

    x0 = initial_state(x, y, psi, v, delta=math.atan(wheelbase * kappa))
    x0[5] = v * kappa
    return x0


@dataclasses.dataclass(frozen=True)
class World:
    """The part of a run that depends neither on its seed nor on its controller: circuit,
    racing line (``reference`` = ``racing_line.as_reference()``), vehicle, plant spec, the
    compute-delay source (stateful: :meth:`simulation` resets it), the clock settings,
    the opponents and the initial plant state ``x0``."""

    scenario: Scenario
    track: Track
    racing_line: RacingLine
    reference: Track
    vehicle: VehicleParams
    plant_spec: PlantSpec
    delay: ComputeDelaySource
    config: SimConfig
    opponents: list[Opponent]
    x0: np.ndarray
    plant_car: VehicleParams | None = None  # the car the plant simulates (``vehicle`` with
                            # the scenario's true steering_lag); None: ``vehicle``. Controllers
                            # never see it.

    def streams(self, seed: int) -> tuple[np.random.Generator, Any]:
        """The simulator's generator and the plant (its own process-noise stream) of ``seed``."""
        from dartmpc.plants import make_plant
        from dartmpc.vehicle import ProcessNoise

        sc = self.scenario
        sim_rng, plant_rng = (np.random.default_rng(s)
                              for s in np.random.SeedSequence(seed).spawn(2))
        noise = ProcessNoise(**sc.process_noise) if sc.process_noise else None
        car = self.vehicle if self.plant_car is None else self.plant_car
        return sim_rng, make_plant(self.plant_spec, car, dt=sc.plant_dt, noise=noise,
                                   rng=plant_rng)

    def simulation(self, seed: int, *, config: Any = None, feedback_state=None, progress=None,
                   watch_actuation=None):
        """A fresh :class:`~dartmpc.sim.simulator.Simulation` of this world with ``seed``."""
        from dartmpc.sim.simulator import Simulation

        rng, plant = self.streams(seed)
        self.delay.reset()
        return Simulation(plant, self.delay, track=self.track, reference=self.reference,
                          x0=self.x0, config=config or self.config, rng=rng,
                          opponents=self.opponents, feedback_state=feedback_state,
                          progress=progress, watch_actuation=watch_actuation)


@dataclass
class RunSetup:
    """Everything one run needs, resolved from a scenario by :func:`prepare`.

    ``world`` (:class:`World`: circuit, racing line, reference, vehicle, compute-delay source,
    opponents, initial state; its fields are also read through this object: ``track``,
    ``racing_line``, ``reference`` (the controller's Frenet frame), ``vehicle`` (the spec
    sheet's), ``delay``, ``opponents``, ``x0``), ``true_car`` (the plant's car: ``vehicle``
    with the scenario's ``steering_lag``), ``plant`` (seeded), ``controller`` (reset with the
    scenario's seed), ``calibration`` (the identified parameters the controller was built
    with), ``config`` (SimConfig, with the controller's fixed cycle period if it has one),
    ``rng`` (the simulator's generator).
    """

    world: World
    true_car: VehicleParams
    plant: Plant
    controller: Controller
    calibration: Any   # a Calibration, a LazyCalibration or a mapping of identified values
    config: SimConfig
    rng: np.random.Generator

    track = property(lambda self: self.world.track, doc="The circuit.")
    racing_line = property(lambda self: self.world.racing_line, doc="The racing line.")
    reference = property(lambda self: self.world.reference,
                         doc="The controller's reference line (Track).")
    vehicle = property(lambda self: self.world.vehicle, doc="VehicleParams of the spec sheet.")
    delay = property(lambda self: self.world.delay, doc="The computation-delay source.")
    opponents = property(lambda self: self.world.opponents, doc="The scenario's opponents.")
    x0 = property(lambda self: self.world.x0, doc="Initial plant state (7,).")


def prepare_world(sc: Scenario, check: Callable[[], None] | None = None) -> World:
    """Resolve the seed- and controller-independent part of a run; cheap inputs first, then
    ``check()`` (e.g. the controller name), then the track and the racing line."""
    from dartmpc.delay import parse_compute_delay
    from dartmpc.plants import parse_plant
    from dartmpc.runtime.build import plan_racing_line
    from dartmpc.sim.opponents import Opponent
    from dartmpc.sim.simulator import SimConfig
    from dartmpc.track import DEFAULT_TRACK, load_track
    from dartmpc.vehicle.spec import load_vehicle

    delay = parse_compute_delay(sc.compute_delay)
    vehicle = load_vehicle(sc.vehicle)
    plant_spec = parse_plant(sc.plant)
    if check is not None:
        check()
    track = load_track(sc.track or DEFAULT_TRACK)
    check_on_track(sc, track)
    racing_line = plan_racing_line(track, vehicle)
    reference = racing_line.as_reference()
    t_max = sc.t_max if sc.t_max is not None else max(60.0, 2.5 * racing_line.lap_time * sc.laps)
    config = SimConfig(
        t_max=t_max, low_level_hz=sc.low_level_hz, actuation_delay=sc.actuation_delay,
        cycle_period=sc.cycle_period, laps=sc.laps, measurement_noise=sc.measurement_noise,
        actuation_schedule=sc.actuation_delay_schedule or (),
        goal=sc.goal, footprint=(float(vehicle.length), float(vehicle.width)),
        steering_measured=sc.steering_measured, faults=sc.faults,
        process_noise=tuple(sorted((sc.process_noise or {}).items())),
    )
    check_fault_plant(sc.faults, plant_spec)
    plant_car = (None if sc.steering_lag is None
                 else dataclasses.replace(vehicle, K_delta=float(sc.steering_lag)))
    return World(sc, track, racing_line, reference, vehicle, plant_spec, delay, config,
                 [Opponent(spec, track) for spec in sc.opponents],
                 start_state(track, racing_line, vehicle, s=sc.start.s, e=sc.start.e,
                             v=sc.start.v),
                 plant_car)


def check_fault_plant(faults, plant_spec: PlantSpec) -> None:
    """ConfigError when a fault needs a plant condition (friction, steering rate, process
    noise) that ``plant_spec``'s plant cannot change (:mod:`dartmpc.sim.faults`)."""
    from dartmpc.sim.faults import PLANT_CONDITION
    from dartmpc.vehicle.plant import Plant

    if plant_spec.kind == "dartmpc":
        can = Plant.fault_conditions
    else:
        from dartmpc.plants.commonroad import CommonRoadPlant

        can = CommonRoadPlant.fault_conditions
    for f in faults:
        if f.active_level and f.kind in PLANT_CONDITION and PLANT_CONDITION[f.kind] not in can:
            raise ConfigError(f"fault {f.kind} needs a plant that can change its "
                              f"{PLANT_CONDITION[f.kind]} (the dartmpc plant), not {plant_spec.text}")


def prepare(sc: Scenario) -> RunSetup:
    """Resolve everything a run needs (validates cheap inputs before expensive ones)."""
    from dartmpc.calibration import load_calibration
    from dartmpc.control.registry import check_settings
    from dartmpc.runtime.build import make_controller

    loaded: dict[str, Any] = {}

    def known_controller() -> None:   # the controller and its settings, before the long work
        check_settings(sc.controller, sc.controller_config, sc.compute_delay)
        if sc.calibration:
            loaded["cal"] = load_calibration(sc.calibration)

    w = prepare_world(sc, known_controller)
    sim_rng, plant = w.streams(sc.seed)
    true_car = w.vehicle if w.plant_car is None else w.plant_car
    ctrl_car, identified, lag = controller_beliefs(sc, w, true_car, loaded.get("cal"))
    assumed_t_a = (sc.actuation_delay if sc.assumed_actuation_delay is None
                   else sc.assumed_actuation_delay)
    controller = make_controller(
        sc.controller, track=w.track, vehicle=ctrl_car, calibration=identified,
        compensation=sc.compensation, actuation_delay=assumed_t_a,
        compute_delay=sc.compute_delay, config=sc.controller_config,
        racing_line=w.racing_line, seed=sc.seed, steering_lag=lag,
        actuation_estimator=(sc.actuation_estimator if sc.steering_measured
                             else {"signal": "yaw", **(sc.actuation_estimator or {})}),
        tick=1.0 / sc.low_level_hz,
    )
    config = w.config
    period = controller.cycle_period
    if sc.cycle_period is None and period is not None:  # e.g. the fixed-bound mode's t_h
        config = dataclasses.replace(config, cycle_period=float(period))
    return RunSetup(world=w, true_car=true_car, plant=plant, controller=controller,
                    calibration=identified, config=config, rng=sim_rng)


def world_calibration(w: World, loaded: Any = None) -> Any:
    """The controllers' calibration of world ``w``: the scenario's ``calibration`` file
    (``loaded``: already read), or a :class:`~dartmpc.calibration.LazyCalibration` on the
    world's plant (made, or read from the content-hash cache, on first access)."""
    from dartmpc.calibration import LazyCalibration, load_calibration

    sc = w.scenario
    if not sc.calibration:
        car = w.vehicle if w.plant_car is None else w.plant_car
        return LazyCalibration(car, w.plant_spec.text, sc.plant_dt)
    cal = loaded if loaded is not None else load_calibration(sc.calibration)
    if cal.vehicle != w.vehicle:
        log.warning("calibration %s was made for vehicle %s, the run's is %s",
                    sc.calibration, cal.vehicle.name, w.vehicle.name)
    return cal


def controller_beliefs(sc: Scenario, w: World, true_car, loaded: Any = None,
                       ) -> tuple[Any, Any, str | None]:
    """(the car the controller is built for, its calibration, ``"auto"`` or None for the
    steering lag). Told the truth (``assumed_steering_lag`` null): calibrated on the run's
    plant (or the scenario's calibration file), as the paper does; a number: the preset's
    calibration on the dartmpc plant with that K_delta; ``auto``: the preset's calibration as
    the prior, estimated online. The controller never sees ``true_car`` otherwise."""
    from dartmpc.calibration import LazyCalibration

    assumed = sc.assumed_steering_lag
    if assumed is None:
        return true_car, world_calibration(w, loaded), None
    if assumed == "auto":
        return w.vehicle, LazyCalibration(w.vehicle, "dartmpc", sc.plant_dt), "auto"
    return w.vehicle, LazyCalibration(w.vehicle, "dartmpc", sc.plant_dt,
                                      overrides={"K_delta": float(assumed)}), None


def ignored_options(sc: Scenario) -> list[str]:
    """Warnings for settings of ``sc`` that have no effect on this run (logged, stored)."""
    from dartmpc.control.registry import DELAY_UNAWARE

    out = []
    if sc.controller in DELAY_UNAWARE and sc.compensation != "none":
        out.append(f"controller {sc.controller} is delay-unaware: compensation "
                   f"{sc.compensation!r} is ignored")
    if sc.goal is not None and sc.laps != 1:
        out.append(f"scenario {sc.name} ends at its goal: laps={sc.laps} is ignored")
    return out


def resolved_config(sc: Scenario, track_name: str, t_max: float) -> dict[str, Any]:
    """Every setting the run used (defaults filled in): printed to stderr, in result.json."""
    return {
        "scenario": sc.name, "track": track_name, "controller": sc.controller,
        "compensation": sc.compensation,
        "vehicle": sc.vehicle, "plant": sc.plant, "calibration": sc.calibration,
        "compute_delay": sc.compute_delay,
        "actuation_delay_s": sc.actuation_delay,
        "assumed_actuation_delay": sc.assumed_actuation_delay,
        "actuation_delay_schedule": ([list(st) for st in sc.actuation_delay_schedule]
                                     if sc.actuation_delay_schedule else None),
        "steering_lag_1ps": sc.steering_lag, "assumed_steering_lag": sc.assumed_steering_lag,
        "steering_measured": sc.steering_measured,
        "actuation_estimator": (dict(sc.actuation_estimator) if sc.actuation_estimator
                                else None),
        "laps": sc.laps, "seed": sc.seed,
        "t_max_s": t_max, "low_level_hz": sc.low_level_hz, "plant_dt_s": sc.plant_dt,
        "cycle_period_s": sc.cycle_period, "measurement_noise": sc.measurement_noise,
        "process_noise": dict(sc.process_noise) if sc.process_noise else None,
        "start": {"s": sc.start.s, "e": sc.start.e, "v": sc.start.v},
        "controller_config": dict(sc.controller_config),
        "opponents": [o.name for o in sc.opponents],
        "goal": None if sc.goal is None else {"past": sc.goal.past,
                                              "distance_m": sc.goal.distance},
        "faults": [f.as_dict() for f in sc.faults],
        "source": sc.source,
    }


def fault_report_fields(sc: Scenario, env: RunSetup, slog: SimLog, derived) -> list[dict]:
    """``result.json``'s ``faults``: the simulator's records (:func:`dartmpc.sim.faults.
    fault_records`) with the physics check at each onset (``physics``), the run's
    ``impact_speed_mps`` (first boundary violation or collision after the onset, None: none)
    and whether it braked to within 1 m/s of the physically minimal impact speed
    (``braked_to_min``, unavoidable cases only)."""
    from dartmpc.sim.faults import impact_speed, physics_check

    out = []
    for f, rec in zip(sc.faults, slog.faults):
        t0 = rec["onset_t_s"]
        st = None
        if t0 is not None:
            st = slog.state[int(np.searchsorted(slog.t, t0 - 1e-9))]
        phys = physics_check(f, st, track=env.track, reference=env.reference,
                             mu=float(env.true_car.mu), t_a=env.config.actuation_delay_at(t0 or 0.0),
                             half_width=0.5 * float(env.vehicle.width),
                             half_length=0.5 * float(env.vehicle.length))
        hit = impact_speed(slog.t, slog.state, derived.depth, derived.gaps, t0)
        rec = {**rec, "physics": phys, "impact_speed_mps": hit}
        if phys is not None and phys["unavoidable"] and hit is not None:
            rec["braked_to_min"] = hit <= phys["min_impact_speed_mps"] + 1.0
        out.append(rec)
    return out


def simulate_prepared(sc: Scenario, env: RunSetup, kwargs: dict[str, Any],
                      progress: bool | Callable[[float, float], None]) -> SimLog:
    """The closed loop of a prepared run (``env`` from :func:`prepare`, ``kwargs`` the keyword
    arguments of :func:`dartmpc.sim.simulator.simulate`), with a rich progress bar when
    ``progress`` is True (a callable: called with the sim time, s, and the laps' fraction)."""
    from dartmpc.sim.simulator import simulate

    if progress is True:
        from rich.console import Console
        from rich.markup import escape
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                      TextColumn("{task.percentage:>3.0f}% of the laps, t = {task.fields[t]:.1f} s"),
                      TimeElapsedColumn(), console=Console(stderr=True), transient=True) as bar:
            task = bar.add_task(escape(f"run {sc.name}"), total=1.0, t=0.0)
            slog = simulate(env.plant, env.controller, env.delay,
                            progress=lambda t, f: bar.update(task, completed=f, t=t), **kwargs)
    else:
        slog = simulate(env.plant, env.controller, env.delay,
                        progress=progress or None, **kwargs)
    return slog


def run_scenario(
    scenario: Scenario | str | Path,
    overrides: Mapping[str, Any] | None = None,
    out_dir: str | Path | None = None,
    progress: bool | Callable[[float, float], None] = True,
) -> dict[str, Any]:
    """Run ``scenario`` (a Scenario, built-in name or YAML path) with ``overrides`` (top-level
    scenario fields, None values ignored) and return the result dict of the CLI contract.

    With ``out_dir`` writes ``result.json``, ``trajectory.csv`` and the plots there (the
    previous run's files removed first, ``result.json`` last: :mod:`dartmpc.sim.output`).
    SIGINT / SIGTERM during the simulation end it early: the result has ``"partial": true``.
    ``progress``: True = rich progress bar on stderr, or a callback(sim_time, fraction).
    """
    from dartmpc.provenance import provenance
    from dartmpc.sim.results import derive, evaluate, write_result_json, write_trajectory_csv

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    sc = sc.with_overrides(overrides)
    if out_dir is not None:
        out = check_output_dir(out_dir)
    env = prepare(sc)
    if out_dir is not None:
        clear_run_folder(out, RESULT_FILES)
    cfg = env.config
    config = resolved_config(sc, env.track.name, cfg.t_max)
    log.info("configuration: %s", ", ".join(
        f"{k}={v}" for k, v in config.items()
        if k in ("scenario", "track", "vehicle", "plant", "controller", "compensation",
                 "compute_delay", "actuation_delay_s", "seed", "laps", "t_max_s", "goal")))
    warnings = ignored_options(sc)
    for w in warnings:
        log.warning("%s", w)
    kwargs = {"track": env.track, "reference": env.reference, "x0": env.x0,
              "config": cfg, "rng": env.rng, "opponents": env.opponents}
    with stop_on_signals() as stop:
        slog = simulate_prepared(sc, env, kwargs | {"stop": stop}, progress)
    vehicle = env.vehicle
    derived = derive(slog, env.track, env.reference, vehicle.length, vehicle.width,
                     env.opponents)
    result: dict[str, Any] = {
        "scenario": sc.name,
        "track": env.track.name,
        "controller": sc.controller,
        "compensation": sc.compensation,
        "vehicle": vehicle.name,
        "plant": env.plant.name,
    }
    result.update(evaluate(slog, derived))
    result["partial"] = slog.stop_reason == "interrupted"
    result["faults"] = fault_report_fields(sc, env, slog, derived)
    health = getattr(getattr(env.controller, "estimator", None), "health", None)
    if callable(health):   # the delay-bound estimator's status and rejected samples
        result["estimator"] = health()
    gate = getattr(env.controller, "position_gate", None)
    if gate is not None:   # measured positions rejected as outliers (dead-reckoned instead)
        result["position_gate"] = gate.counters()
    grip = getattr(env.controller, "grip_monitor", None)
    if grip is not None:   # how often the measured grip was found below the identified one
        result["grip_monitor"] = grip.counters()
    tracker = getattr(env.controller, "actuation", None)
    watch = None if tracker is None else tracker.watch_counters()
    if watch is not None:   # the told actuator checked on the measured angle
        result["actuation_watch"] = watch
    result["racing_line_lap_time_s"] = float(env.racing_line.lap_time)
    from dartmpc.sim.actuation_report import actuation_trace, score_run

    trace = actuation_trace(slog, cfg, float(env.true_car.K_delta))
    if trace is not None:
        result["actuation"] = score_run(trace)
    result["config"] = config
    result["warnings"] = warnings
    result["provenance"] = provenance()
    if out_dir is not None:
        from dartmpc.sim.replay import REPLAY_FILE, record_of, write_replay
        from dartmpc.viz.run_plots import plot_run

        out.mkdir(parents=True, exist_ok=True)
        write_trajectory_csv(out / "trajectory.csv", slog, derived)
        write_replay(out / REPLAY_FILE, slog, env.track, env.reference, env.opponents,
                     (vehicle.length, vehicle.width), speed_at=env.racing_line.speed_at)
        result["files"] = [str(out / f) for f in RESULT_FILES]
        rec = record_of(out, result)
        title = f"{sc.name}: {sc.controller} / {sc.compensation}"
        plot_run(out, rec, title=title)
        if env.opponents:
            from dartmpc.viz.scenario_plots import plot_scenario

            result["files"] += [str(p) for p in plot_scenario(
                out, rec, controller=env.controller, title=title)]
        if trace is not None:
            from dartmpc.sim.actuation_report import plot_actuation, write_actuation_csv

            write_actuation_csv(out / "actuation.csv", trace)
            plot_actuation(out / "actuation.png", trace, title=f"{title}, estimated actuation")
            result["files"] += [str(out / "actuation.csv"), str(out / "actuation.png")]
        write_result_json(out / "result.json", result)   # last: the folder is complete
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in result.items()}
