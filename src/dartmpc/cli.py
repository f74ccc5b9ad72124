"""The ``dartmpc`` command line (thin: parse options, call the library, print).

Contract (see README): ``--json`` prints exactly one JSON object on stdout; progress and logs go
to stderr; exit code 0 on success, 2 on bad input with one line naming the problem.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

import typer
from rich.console import Console

from dartmpc.control.modes import COMPENSATION_MODES
from dartmpc.errors import DartError

app = typer.Typer(
    name="dartmpc",
    help="Delay-Aware Robust Tube MPC: delay-aware safe control for autonomous and race cars.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
err = Console(stderr=True, markup=False)  # file names may contain "[...]": never markup

# Choice lists shown in --help (literal so that the CLI starts without importing the library;
# tests/test_cli_help.py checks them against the registries).
SCENARIOS = ("lap", "static-obstacle", "sudden-braking", "overtake-turn")
CONTROLLERS = ("plan-a", "plan-b", "le-only", "pure-pursuit")
DELAY_UNAWARE = ("pure-pursuit", "le-only")
COMPENSATIONS = COMPENSATION_MODES
COMPUTE_DELAY_SPECS = "measured, measured*K, const:S, normal:MEAN,STD, paper, trace:PATH[:COLUMN]"
DELAY_BOUND_METHODS = ("influence", "fixed", "last", "ewma", "window-max", "aci")
VEHICLES = ("race-car", "passenger-car", "sedan", "f1tenth")


VEHICLE_HELP = f"vehicle preset ({', '.join(VEHICLES)}) or spec-sheet YAML"
PLANT_HELP = ("plant: dartmpc, or commonroad-MODEL (MODEL one of ks, st, std, mb) with optional "
              "suffixes :SET ,servo=K ,steer_rate=R (rad/s) ,slip_control=0 (MB without ABS "
              "and traction control), e.g. commonroad-std:2,steer_rate=0.8")
CALIB_HELP = "calibration YAML (dartmpc calibrate)"


@app.callback()
def _root() -> None:
    """Delay-Aware Robust Tube MPC: delay-aware safe control for autonomous and race cars."""


def emit_json(obj: dict[str, Any]) -> None:
    """Print one JSON object on stdout (the only thing a ``--json`` command prints there)."""
    from dartmpc.jsonsafe import json_safe

    out = _JSON_OUT if _JSON_OUT is not None else sys.stdout
    out.write(json.dumps(json_safe(obj)) + "\n")
    out.flush()


# --- commands -------------------------------------------------------------------------------
# Each command stays a few lines: options -> library call -> emit_json / rich output on stderr.
# Library imports stay inside the command bodies: the CLI starts fast and one command's heavy
# dependencies never slow down (or break) another.


@app.command()
def version() -> None:
    """Print the dartmpc version."""
    from dartmpc import __version__

    typer.echo(__version__)



@app.command("delay-bound")
def delay_bound(
    trace: str = typer.Argument(..., help="Computation-time trace file (s): CSV/TXT."),
    method: str = typer.Option("all", help=f"One of {', '.join(DELAY_BOUND_METHODS)}, or all."),
    beta: float = typer.Option(None, show_default="2, the paper's",
                               help="INFLUENCE confidence factor."),
    column: str = typer.Option(None, show_default="the first column",
                               help="Column (0-based index or header name)."),
    plot: str = typer.Option(None, show_default="no plot",
                             help="Write a PNG of actual times vs. bounds."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Score delay-bound estimators on a measured computation-time trace."""
    from rich.table import Table

    from dartmpc.delay import estimator_bounds, load_trace, score_estimator_bounds
    from dartmpc.validate import check_image_file

    if plot:
        check_image_file(plot)
    times = load_trace(trace, column)
    bounds = estimator_bounds(times, method, beta=beta)
    scores = score_estimator_bounds(times, bounds)
    if plot:
        from dartmpc.viz.delay_plots import plot_delay_bounds

        plot_delay_bounds(times, bounds, plot, title=trace.rsplit("/", 1)[-1])
    if as_json:
        emit_json({"trace": trace, "n": int(times.size), "methods": scores})
        return
    table = Table(title=f"{trace} ({times.size} cycles)")
    for col in ("method", "miss rate", "mean over-est. ms", "longest miss run", "mean bound ms"):
        table.add_column(col, justify="left" if col == "method" else "right")
    for name, s in scores.items():
        table.add_row(name, f"{s['miss_rate']:.1%}", f"{s['mean_overestimate_ms']:.1f}",
                      str(s["longest_miss_run"]), f"{s['mean_bound_ms']:.1f}")
    err.print(table)


@app.command("identify-delay")
def identify_delay_cmd(
    log: str = typer.Argument(..., help="Actuation log CSV: time, delta_cmd, delta_meas "
                                        "(or delta_actual), optional r and vx; a run's "
                                        "trajectory.csv is one."),
    method: str = typer.Option("all", help="lag-fit, xcorr, all"),
    vehicle: str = typer.Option("race-car", help="vehicle NAME|FILE.yaml: its steering rate "
                                                 "limit and single-track model (yaw rate)"),
    rate_max: float = typer.Option(None, "--rate-max",
                                   help="steering rate limit (rad/s; default the vehicle's): "
                                        "rate-limited ticks are left out"),
    plot: str = typer.Option(None, "--plot", help="Write a PNG of the estimates over the log."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Estimate the actuation delay t_a (with an upper bound) and the steering lag K_delta
    from a log, with the online estimators the controller runs."""
    from dartmpc.actuation import identify_log, load_actuation_log
    from dartmpc.vehicle.spec import load_vehicle

    car = load_vehicle(vehicle)
    data = load_actuation_log(log)
    params = {"rate_max": car.delta_rate_max if rate_max is None else rate_max,
              "vehicle": car}
    res = identify_log(data, method, params)
    if plot:
        from dartmpc.actuation.plots import plot_log_estimates

        plot_log_estimates(data, method, params, plot)
    if as_json:
        emit_json({"log": log, "n": int(data.time.size), "tick_s": data.tick,
                   "signal": "angle" if data.has_angle else "yaw", "methods": res})
        return
    from rich.table import Table

    table = Table(title=f"{log} ({data.time.size} ticks of {data.tick * 1e3:.1f} ms)")
    for col in ("method", "status", "valid", "t_a ms", "bound ms", "K_delta 1/s", "K low 1/s"):
        table.add_column(col, justify="left" if col in ("method", "status") else "right")
    for name, r in res.items():
        table.add_row(name, r["status"], f"{r['valid_fraction']:.0%}", f"{r['t_a_s'] * 1e3:.1f}",
                      f"{r['t_a_bound_s'] * 1e3:.1f}", f"{r['K_delta_1ps']:.2f}",
                      f"{r['K_delta_low_1ps']:.2f}")
    err.print(table)


@app.command("identify-steering")
def identify_steering_cmd(
    vehicle: str = typer.Option("race-car", help=VEHICLE_HELP),
    plant: str = typer.Option("dartmpc", "--plant", help=PLANT_HELP),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
    plot: str = typer.Option(None, "--plot", show_default="no plot",
                             help="write the step-response figure here"),
) -> None:
    """Identify the steering actuator bandwidth K_delta from a steering step on the plant."""
    from dartmpc.plants import make_plant
    from dartmpc.validate import check_image_file
    from dartmpc.vehicle.identify import identify_steering, identify_steering_rate
    from dartmpc.vehicle.spec import load_vehicle

    params = load_vehicle(vehicle)
    if plot:
        check_image_file(plot)
    car = make_plant(plant, params)
    res = identify_steering(params, plant=car,
                            rate=identify_steering_rate(params, plant=car)["rate_radps"])
    out = {"vehicle": params.name, "K_delta_1ps": res["K_delta_1ps"],
           "preset_K_delta_1ps": params.K_delta,
           "rel_error": res["K_delta_1ps"] / params.K_delta - 1.0, "rmse_rad": res["rmse_rad"],
           "step_rad": res["step_rad"], "fit_points": res["fit_points"]}
    if plot:
        from dartmpc.vehicle.plots import plot_steering_identification

        out["plot"] = str(plot_steering_identification(res, plot))
    if json_out:
        emit_json(out)
    else:
        err.print(f"{params.name}: K_delta = {out['K_delta_1ps']:.3f} 1/s (preset "
                  f"{params.K_delta:g}, rel. error {out['rel_error']:+.2e}, "
                  f"rmse {out['rmse_rad']:.2e} rad)")


@app.command("identify-pedal")
def identify_pedal_cmd(
    vehicle: str = typer.Option("race-car", help=VEHICLE_HELP),
    plant: str = typer.Option("dartmpc", "--plant", help=PLANT_HELP),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
    plot: str = typer.Option(None, "--plot", show_default="no plot",
                             help="write the pedal-map figure here"),
) -> None:
    """Identify the pedal map a = K_p p - K_f v (and drag) from pedal steps on the plant."""
    from dartmpc.plants import make_plant
    from dartmpc.validate import check_image_file
    from dartmpc.vehicle.identify import identify_pedal
    from dartmpc.vehicle.spec import load_vehicle

    params = load_vehicle(vehicle)
    if plot:
        check_image_file(plot)
    res = identify_pedal(params, plant=make_plant(plant, params))
    keys = ("K_p", "K_f", "rmse_mps2", "r2", "K_p_drive", "K_p_brake", "c_drag", "c_roll",
            "samples")
    out = {"vehicle": params.name, **{k: res[k] for k in keys},
           "preset_c_drag": params.c_drag, "preset_c_roll": params.c_roll}
    if plot:
        from dartmpc.vehicle.plots import plot_pedal_identification

        out["plot"] = str(plot_pedal_identification(res, plot))
    if json_out:
        emit_json(out)
    else:
        err.print(f"{params.name}: K_p = {out['K_p']:.3f} m/s^2, K_f = {out['K_f']:.4f} 1/s "
                  f"(R^2 {out['r2']:.3f}); c_drag = {out['c_drag']:.3f} N/(m/s)^2, "
                  f"c_roll = {out['c_roll']:.1f} N")


@app.command()
def calibrate(
    vehicle: str = typer.Option("race-car", "--vehicle", help=VEHICLE_HELP),
    plant: str = typer.Option("dartmpc", "--plant", help=PLANT_HELP),
    log: str = typer.Option(None, "--log", help="calibrate from this logged drive (CSV columns "
                            "time,x,y,psi,vx,vy,r,delta_cmd,delta_actual,pedal) instead"),
    out: str = typer.Option(..., "--out", help="calibration YAML to write"),
    holdout: float = typer.Option(0.0, "--holdout", help="with --log: share of the log kept "
                                  "out of the W fit (its coverage is reported)"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Calibrate the controllers on the car: K_delta, pedal map, tyres, W per speed bin."""
    import logging
    import time

    from rich.logging import RichHandler

    from dartmpc.calibration import calibrate_from_log, calibrate_on_plant
    from dartmpc.calibration.onplant import save_path
    from dartmpc.plants import parse_plant
    from dartmpc.vehicle.spec import load_vehicle

    logger = logging.getLogger("dartmpc")
    if not logger.handlers:
        logger.addHandler(RichHandler(console=err, show_path=False))
    logger.setLevel(logging.INFO)
    target = save_path(out)
    car = load_vehicle(vehicle)
    t0 = time.perf_counter()
    if log:
        cal = calibrate_from_log(log, car, holdout=holdout)
    else:
        cal = calibrate_on_plant(car, parse_plant(plant).text)
    cal.save(target)
    idn = cal.identified
    res = {"vehicle": car.name, "plant": cal.plant, "K_delta": idn["K_delta"],
           "identified": dict(idn),
           "W": {k: d["W_bins"] for k, d in cal.disturbance.items()},
           "provenance": cal.provenance, "out": str(target),
           "runtime_s": time.perf_counter() - t0}
    if json_out:
        emit_json(res)
        return
    err.print(f"{car.name} on {cal.plant}: K_delta {idn['K_delta']:.3f} 1/s, steering rate "
              f"{idn['delta_rate_max']:.3f} rad/s, K_p {idn['K_p']:.3f} m/s^2, Cf/Cr "
              f"{idn['Cf']:.0f}/{idn['Cr']:.0f} N/rad, {len(cal.disturbance)} W sets; "
              f"wrote {target} ({res['runtime_s']:.0f} s)")


@app.command()
def tracks(json_out: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """List the built-in tracks (name, length, source, closed)."""
    from dartmpc.track import builtin_track_names, load_track

    rows = [load_track(n) for n in builtin_track_names()]
    info = [{"name": t.name, "length_m": round(t.length, 3), "source": t.source,
             "closed": t.closed} for t in rows]
    if json_out:
        emit_json({"tracks": info})
        return
    from rich.table import Table

    table = Table(title="built-in tracks")
    for col in ("name", "length (m)", "source", "closed"):
        table.add_column(col)
    for r in info:
        table.add_row(r["name"], f"{r['length_m']:.1f}", r["source"], str(r["closed"]))
    err.print(table)


@app.command("run")
def run_cmd(
    scenario: str = typer.Argument(
        ..., help=f"Built-in scenario ({', '.join(SCENARIOS)}) or a scenario YAML path."),
    track: str = typer.Option(
        None, "--track", show_default="the scenario's: dart-gp; static-obstacle: dart-road",
        help="Built-in track name or track file."),
    controller: str = typer.Option(
        None, "--controller", show_default="plan-a; a scenario YAML may set its own",
        help=f"One of {', '.join(CONTROLLERS)}."),
    compensation: str = typer.Option(
        None, "--compensation", show_default="full; a scenario YAML may set its own",
        help=f"One of {', '.join(COMPENSATIONS)}. Ignored, with a warning, by the "
        f"delay-unaware controllers ({', '.join(DELAY_UNAWARE)})."),
    compute_delay: str = typer.Option(
        None, "--compute-delay", show_default="paper", help=f"SPEC: {COMPUTE_DELAY_SPECS}."),
    actuation_delay: float = typer.Option(
        None, "--actuation-delay", show_default="0.03 s, the paper's",
        help="The plant's true actuation processing delay t_a (s, >= 0)."),
    assumed_actuation_delay: str = typer.Option(
        None, "--assumed-actuation-delay", show_default="the true t_a",
        help="t_a the controller assumes: S or auto (estimated online)."),
    steering_lag: float = typer.Option(None, "--steering-lag", show_default="the preset's",
                                       help="The plant's true K_delta (1/s)."),
    assumed_steering_lag: str = typer.Option(
        None, "--assumed-steering-lag", show_default="identified on the plant",
        help="K_delta the controller assumes: K or auto."),
    no_steering_angle: bool = typer.Option(
        False, "--no-steering-angle",
        help="The car has no steering-angle sensor: the controller models the angle from its "
             "commands; auto estimates t_a and K_delta from the yaw rate and speed."),
    seed: int = typer.Option(None, "--seed", show_default="0", help="Random seed."),
    laps: int = typer.Option(
        None, "--laps", show_default="1", help="Number of laps. Ignored, with a warning, by "
        "scenarios that end at a goal (static-obstacle, sudden-braking, overtake-turn)."),
    vehicle: str = typer.Option(None, "--vehicle", show_default="the scenario's: race-car; "
                                "static-obstacle: passenger-car", help=VEHICLE_HELP),
    plant: str = typer.Option(None, "--plant", show_default="dartmpc", help=PLANT_HELP),
    calibration: str = typer.Option(None, "--calibration",
                                    show_default="calibrate on the plant, cached",
                                    help=CALIB_HELP),
    out: str = typer.Option(None, "--out", show_default="no files",
                            help="Folder for result.json, trajectory.csv and plots."),
    fault: list[str] = typer.Option(
        None, "--fault", show_default="the scenario's faults",
        help="Inject a fault (repeatable; replaces the scenario's): KIND,level=L,t=T|s=S"
             "[,cycles=K][,duration=D][,length=M], e.g. friction_drop,level=0.3,s=110,"
             "length=80 (kinds and levels: dartmpc.sim.faults)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """One closed-loop run of SCENARIO; writes result.json, trajectory.csv and plots to --out.

    Every built-in scenario runs the paper's controller and delays unless told otherwise:
    Plan A, full compensation, compute delay `paper`, t_a = 0.03 s. The resolved
    configuration is printed on stderr and stored in result.json ("config"); options that
    have no effect are reported as warnings (and in result.json "warnings").
    """
    import logging

    from rich.logging import RichHandler

    from dartmpc.sim.run import run_scenario

    logger = logging.getLogger("dartmpc")
    if not logger.handlers:
        logger.addHandler(RichHandler(console=err, show_path=False))
    logger.setLevel(logging.INFO)
    overrides = {"track": track, "controller": controller, "compensation": compensation,
                 "compute_delay": compute_delay, "actuation_delay": actuation_delay,
                 "assumed_actuation_delay": assumed_actuation_delay,
                 "steering_lag": steering_lag, "assumed_steering_lag": assumed_steering_lag,
                 "steering_measured": False if no_steering_angle else None,
                 "seed": seed, "laps": laps, "vehicle": vehicle, "plant": plant,
                 "calibration": calibration}
    if fault:
        from dartmpc.sim.faults import parse_fault_option

        overrides["faults"] = [parse_fault_option(f) for f in fault]
    res = run_scenario(scenario, overrides, out_dir=out, progress=True)
    if as_json:
        emit_json(res)
    if res.get("partial"):
        err.print(f"interrupted at t = {res['sim_time_s']:.1f} s: partial result"
                  + (f" in {out}" if out else ""), style="yellow")
        raise typer.Exit(130)
    if as_json:
        return
    err.print(run_summary(res) + (f"; files in {out}" if out else ""))


def run_summary(res: dict[str, Any]) -> str:
    """One line: outcome fields first (finished / off track / clean), then the counts."""
    if res["lap_time_s"] is not None:
        how = f"finished, lap {res['lap_time_s']:.2f} s"
    elif res.get("goal_time_s") is not None:
        how = f"finished (goal reached at {res['goal_time_s']:.2f} s)"
    else:
        how = f"not finished ({res.get('stop_reason')})"
    gap = "" if res["min_gap_m"] is None else f", min gap {res['min_gap_m']:.2f} m"
    return (f"{res['scenario']} on {res['track']} ({res['controller']}, {res['compensation']}):"
            f" {how}; off track: {'yes' if res['off_track'] else 'no'}; clean: "
            f"{'yes' if res['clean'] else 'no'}; {res['boundary_violations']} boundary "
            f"violations (max {res['max_violation_m']:.2f} m), {res['collisions']} collisions"
            f"{gap}, rms e1 {res['rms_e1_m']:.2f} m; plan median "
            f"{_ms(res['plan_ms']['median'])}, QP median {_ms(res['qp_ms']['median'])}; sim "
            f"{res['sim_time_s']:.1f} s in {res['wall_time_s']:.1f} s")


def _ms(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f} ms"


@app.command()
def animate(
    run_dir: str = typer.Argument(..., help="a run folder written by `dartmpc run --out`"),
    out: str = typer.Option(None, "--out", show_default="RUN_DIR/run.gif",
                            help="animation file, .gif (Pillow) or .mp4 (needs ffmpeg)"),
    max_frames: int = typer.Option(200, "--max-frames", min=1,
                                   help="at most this many frames, spread over the run"),
    fps: float = typer.Option(10.0, "--fps", min=0.1, help="frames per second"),
    dpi: int = typer.Option(80, "--dpi", min=20, help="resolution (a 10 x 6.4 in figure)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Replay a run: track, racing line, ego footprint with its tube and plan, opponents,
    and computation time vs bound."""
    from pathlib import Path

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from dartmpc.viz.animation import animate_run, check_output

    target = check_output(out or str(Path(run_dir) / "run.gif"))
    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), console=err,
                  transient=True) as bar:
        task = bar.add_task(f"animate {run_dir}", total=None)
        res = animate_run(run_dir, target, max_frames=max_frames, fps=fps, dpi=dpi,
                          progress=lambda k, n: bar.update(task, completed=k, total=n))
    if as_json:
        emit_json(res)
    else:
        err.print(f"wrote {res['out']} ({res['frames']} frames)")


def _progress_rows(total_hint: str):
    """A rich progress bar on stderr fed by ``on_row(row, done, total)`` callbacks."""
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    progress = Progress("[progress.description]{task.description}", BarColumn(),
                        MofNCompleteColumn(), TimeElapsedColumn(), console=err, transient=False)
    task = progress.add_task(escape(total_hint), total=None)

    def on_row(row: dict[str, Any], done: int, total: int) -> None:
        progress.update(task, completed=done, total=total)
        if row.get("status") != "ok":
            progress.console.print(f"run {row['run_id']} failed: {row.get('error')}",
                                   style="yellow")

    return progress, on_row


@app.command()
def sweep(
    config: str = typer.Argument(..., help="Campaign YAML (tracks, controllers, modes, delays, seeds)."),
    executor: str = typer.Option("local", help="'local' (process pool) or 'dask:ADDRESS'."),
    workers: int = typer.Option(2, min=1, help="Local worker processes."),
    out: str = typer.Option("", show_default="out/sweep-<config name>", help="Output folder."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object."),
    yes: bool = typer.Option(False, "--yes", help="Run a grid of more than 1000 runs."),
) -> None:
    """Campaign over tracks x delays x seeds x controllers x modes (resumable)."""
    from dartmpc.experiments.campaign import (
        CampaignConfig,
        check_campaign,
        run_campaign,
        summarize,
    )

    cfg = CampaignConfig.load(config)
    check_campaign(cfg, confirm=yes)   # every cell, before the progress bar and any run
    out_dir = out or f"out/sweep-{cfg.name}"
    progress, on_row = _progress_rows(f"campaign {cfg.name}")
    with progress:
        rows = run_campaign(cfg, out_dir, executor=executor, workers=workers, on_row=on_row,
                            confirm=yes)
    summary = summarize(rows)
    err.print(f"{len(rows)} runs, {sum(r['status'] != 'ok' for r in rows)} failed; "
              f"table {out_dir}/results.csv, summary {out_dir}/summary.md")
    if json_out:
        emit_json({"campaign": cfg.name, "out": out_dir, "runs": len(rows), "summary": summary})


@app.command()
def experiment(
    name: str = typer.Argument("paper", help="Experiment set (only 'paper')."),
    out: str = typer.Option("out/paper", help="Output folder for report.md, figures and runs."),
    quick: bool = typer.Option(False, "--quick", help="Short variant: a few minutes on 2 cores."),
    workers: int = typer.Option(2, min=1, help="Worker processes."),
    only: list[str] = typer.Option(
        None, show_default="every experiment", help="Run only these experiment keys "
        "(repeatable): static-obstacle, racing-lap, sudden-braking, overtake-turn-a, "
        "plan-b-lap, overtake-turn-b."),
    vehicle: str = typer.Option(None, "--vehicle", show_default="each scenario's",
                                help=VEHICLE_HELP),
    plant: str = typer.Option(None, "--plant", show_default="dartmpc", help=PLANT_HELP),
    calibration: str = typer.Option(None, "--calibration",
                                    show_default="calibrate on the plant, cached",
                                    help=CALIB_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Reproduce the paper's experiments: Markdown tables and figures in OUT/report.md."""
    import json as _json

    from dartmpc.errors import ConfigError
    from dartmpc.experiments.paper import EXPERIMENTS, run_paper
    from dartmpc.validate import check_output_dir

    if name != "paper":
        raise ConfigError(f"unknown experiment set {name!r} (only 'paper')")
    keys = {e.key for e in EXPERIMENTS}
    only = only or []
    bad = [k for k in only if k not in keys]
    if bad:
        raise ConfigError(f"unknown experiment {bad[0]!r} (known: {', '.join(sorted(keys))})")
    check_output_dir(out)
    err.print("expected time: " + ("a few minutes" if quick else "about 15-25 minutes") +
              f" on {workers} workers; finished runs are kept in {out}/runs and reused while "
              "the code and install that made them are unchanged")
    progress, on_row = _progress_rows("paper experiments")
    with progress:
        report = run_paper(out, quick=quick, workers=workers, only=tuple(only), on_row=on_row,
                           car={"vehicle": vehicle, "plant": plant, "calibration": calibration})
    err.print(f"report: {report}")
    if json_out:
        emit_json(_json.loads((report.parent / "report.json").read_text()) | {"report": str(report)})


@app.command()
def raceline(
    track: str = typer.Argument(None, show_default="dart-gp",
                                help="Built-in track name or track file."),
    out: str = typer.Option(None, "--out", show_default="no file",
                            help="Write the line to this CSV file."),
    plot: str = typer.Option(None, "--plot", show_default="no plot",
                             help="Write a PNG (map coloured by speed + v(s))."),
    vehicle: str = typer.Option("race-car", "--vehicle", help=VEHICLE_HELP),
    w_veh: float = typer.Option(None, "--w-veh", show_default="max(width, 2 k), k = min(1, "
                                "width / 1.6 m)", help="Vehicle width for the optimisation (m)."),
    margin: float = typer.Option(None, "--margin", show_default="0.5 k",
                                 help="Extra clearance to each boundary (m)."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Minimum-curvature racing line and velocity profile of TRACK (the vehicle's axles'
    friction ellipses; JSON also gives the point-mass profile's lap time)."""
    import time

    import numpy as np

    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.planning.velocity import AccelLimits, velocity_profile
    from dartmpc.runtime.build import line_clearance
    from dartmpc.track import DEFAULT_TRACK, load_track
    from dartmpc.validate import check_image_file, check_output_file
    from dartmpc.vehicle.spec import load_vehicle

    car = load_vehicle(vehicle)
    clear = line_clearance(car)
    if out:
        check_output_file(out, "--out", (".csv", ".txt"))
    if plot:
        check_image_file(plot)
    tk = load_track(track or DEFAULT_TRACK)
    err.print(f"racing line on {tk.name} ({tk.length:.0f} m) ...")
    t0 = time.perf_counter()
    clear |= {k: v for k, v in (("w_veh", w_veh), ("margin", margin)) if v is not None}
    line = compute_racing_line(tk, vehicle=car, **clear)
    runtime = time.perf_counter() - t0
    if out:
        cols = np.column_stack([line.s, line.x, line.y, line.psi, line.kappa, line.vx, line.ax])
        np.savetxt(out, cols, delimiter=",", fmt="%.6f", comments="",
                   header="s_m,x_m,y_m,psi_rad,kappa_radpm,vx_mps,ax_mps2")
        err.print(f"wrote {out}")
    if plot:
        from dartmpc.viz.raceline_plots import plot_racing_line

        plot_racing_line(line, plot)
        err.print(f"wrote {plot}")
    point_mass = velocity_profile(line.s, line.kappa, AccelLimits.from_vehicle(car),
                                  closed=tk.closed, length=line.length if tk.closed else None)
    result = {"track": tk.name, "vehicle": car.name, "points": len(line.s), "length_m": line.length,
              "lap_time_s": line.lap_time, "curvature_cost": line.curvature_cost,
              "max_abs_kappa": float(np.max(np.abs(line.kappa))), "runtime_s": runtime,
              "point_mass_lap_time_s": point_mass.lap_time}
    if json_out:
        emit_json(result)
    else:
        err.print(f"{tk.name}: {result['points']} points, {line.length:.1f} m, lap "
                  f"{line.lap_time:.2f} s (point mass {point_mass.lap_time:.2f} s), curvature "
                  f"cost {line.curvature_cost:.4f} 1/m, {runtime:.2f} s")


@app.command("train-policy")
def train_policy_cmd(
    out: str = typer.Option("policy.onnx", "--out", help="ONNX file to write"),
    seed: int = typer.Option(0, "--seed", help="random seed (training is deterministic)"),
    rounds: int = typer.Option(3, "--rounds", min=0, help="DAgger rounds after cloning"),
    expert: str = typer.Option("plan-a", "--expert",
                               help="demonstrator (a registered controller; default the MPC)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Train the Plan B policy by imitation + DAgger of the MPC (needs the 'learn' extra)."""
    from dartmpc.learn.dagger import DemoConfig, train_and_export
    from dartmpc.validate import check_output_file

    check_output_file(out, "--out", (".onnx",))
    demo = DemoConfig(expert=expert)
    res = train_and_export(out, seed=seed, rounds=rounds, demo=demo, log=lambda m: err.print(m))
    if as_json:
        emit_json(res)
        return
    sel = res["rounds"][res["selected_round"]]
    err.print(f"policy {res['out']} ({res['size_bytes']} B, {res['samples']} samples, "
              f"round {sel['round']} of {len(res['rounds'])}, {res['train_s']:.0f} s): alone on "
              f"a delay-free lap completed={sel['completed']}, lap {sel['lap_time_s']} s, "
              f"violations {sel['boundary_violations']}")


_JSON_OUT = None
"""The real stdout once :func:`_protect_json_stdout` has moved fd 1 to stderr."""


def _protect_json_stdout() -> None:
    """With ``--json``, point file descriptor 1 at stderr and keep the real stdout for the JSON.

    Native libraries (e.g. OSQP's C code) may print to fd 1; this keeps stdout one JSON object.
    Only done when ``sys.stdout`` is the process's real stdout (not under a redirect).
    """
    try:
        if sys.stdout.fileno() != 1:
            return
    except (AttributeError, OSError, ValueError):
        return
    global _JSON_OUT
    if _JSON_OUT is not None:
        return
    sys.stdout.flush()
    real = os.dup(1)
    os.dup2(2, 1)  # native prints and Python prints (sys.stdout) now go to stderr
    _JSON_OUT = os.fdopen(real, "w", buffering=1)


def main() -> None:
    """Console-script entry point: run the app, turning :class:`DartError` into exit code 2."""
    if "--json" in sys.argv[1:]:
        _protect_json_stdout()
    try:
        app()
    except DartError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        err.print(f"error: {type(exc).__name__}: {msg}", style="bold red", highlight=False,
                  soft_wrap=True)
        sys.exit(2)
    except KeyboardInterrupt:
        err.print("interrupted", style="yellow")
        sys.exit(130)


if __name__ == "__main__":
    main()
