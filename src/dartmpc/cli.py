"""The ``dartmpc`` command line (thin: parse options, call the library, print).

Contract (see README): ``--json`` prints exactly one JSON object on stdout; progress and logs go
to stderr; exit code 0 on success, 2 on bad input with one line naming the problem.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import typer
from rich.console import Console

from dartmpc.errors import DartError

app = typer.Typer(
    name="dartmpc",
    help="Delay-Aware Robust Tube MPC: delay-aware safe control for autonomous and race cars.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
err = Console(stderr=True)


@app.callback()
def _root() -> None:
    """Delay-Aware Robust Tube MPC: delay-aware safe control for autonomous and race cars."""


def _clean(obj: Any) -> Any:
    """Make ``obj`` JSON-safe: numpy scalars/arrays to Python, NaN/inf to null."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _clean(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def emit_json(obj: dict[str, Any]) -> None:
    """Print one JSON object on stdout (the only thing a ``--json`` command prints there)."""
    sys.stdout.write(json.dumps(_clean(obj)) + "\n")
    sys.stdout.flush()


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
    method: str = typer.Option("all", help="influence, fixed, last, ewma, window-max, aci, all"),
    beta: float = typer.Option(None, help="INFLUENCE confidence factor (default 2)."),
    column: str = typer.Option(None, help="Column (0-based index or header name)."),
    plot: str = typer.Option(None, help="Write a PNG of actual times vs. bounds."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Score delay-bound estimators on a measured computation-time trace."""
    from rich.table import Table

    from dartmpc.delay import estimator_bounds, load_trace, score_estimator_bounds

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


@app.command("identify-steering")
def identify_steering_cmd(
    vehicle: str = typer.Option("race-car", help="vehicle preset: race-car | passenger-car"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
    plot: str = typer.Option(None, "--plot", help="write the step-response figure here"),
) -> None:
    """Identify the steering actuator bandwidth K_delta from a steering step on the plant."""
    from dartmpc.vehicle.identify import identify_steering
    from dartmpc.vehicle.params import get_vehicle

    params = get_vehicle(vehicle)
    res = identify_steering(params)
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
    vehicle: str = typer.Option("race-car", help="vehicle preset: race-car | passenger-car"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
    plot: str = typer.Option(None, "--plot", help="write the pedal-map figure here"),
) -> None:
    """Identify the pedal map a = K_p p - K_f v (and drag) from pedal steps on the plant."""
    from dartmpc.vehicle.identify import identify_pedal
    from dartmpc.vehicle.params import get_vehicle

    params = get_vehicle(vehicle)
    res = identify_pedal(params)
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
    scenario: str = typer.Argument(..., help="built-in scenario name (lap, ...) or YAML path"),
    track: str = typer.Option(None, "--track", help="built-in track name or track file"),
    controller: str = typer.Option(None, "--controller", help="pure-pursuit, plan-a, ..."),
    compensation: str = typer.Option(None, "--compensation", help="none|fixed|computation|full"),
    compute_delay: str = typer.Option(None, "--compute-delay", help="compute-delay SPEC"),
    actuation_delay: float = typer.Option(None, "--actuation-delay", help="t_a (s, >= 0)"),
    seed: int = typer.Option(None, "--seed", help="random seed"),
    laps: int = typer.Option(None, "--laps", help="number of laps"),
    out: str = typer.Option(None, "--out", help="folder for result.json, trajectory.csv, plots"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """One closed-loop run of SCENARIO; writes result.json, trajectory.csv and plots to --out."""
    import logging

    from rich.logging import RichHandler

    from dartmpc.sim.run import run_scenario

    logger = logging.getLogger("dartmpc")
    if not logger.handlers:
        logger.addHandler(RichHandler(console=err, show_path=False))
    logger.setLevel(logging.INFO)
    overrides = {"track": track, "controller": controller, "compensation": compensation,
                 "compute_delay": compute_delay, "actuation_delay": actuation_delay,
                 "seed": seed, "laps": laps}
    res = run_scenario(scenario, overrides, out_dir=out, progress=True)
    if as_json:
        emit_json(res)
        return
    lap = "not completed" if res["lap_time_s"] is None else f"lap {res['lap_time_s']:.2f} s"
    err.print(f"{res['scenario']} on {res['track']} ({res['controller']}, {res['compensation']}):"
              f" {lap}, {res['boundary_violations']} boundary violations "
              f"(max {res['max_violation_m']:.2f} m), {res['collisions']} collisions, "
              f"rms e1 {res['rms_e1_m']:.2f} m, sim {res['sim_time_s']:.1f} s in "
              f"{res['wall_time_s']:.1f} s" + (f"; files in {out}" if out else ""))


def main() -> None:
    """Console-script entry point: run the app, turning :class:`DartError` into exit code 2."""
    try:
        app()
    except DartError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        err.print(f"[bold red]error:[/] {type(exc).__name__}: {msg}", highlight=False, soft_wrap=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
