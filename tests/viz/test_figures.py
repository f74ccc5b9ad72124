"""Figure choices that can be checked on the axes: clipped / log axes, time axes cut at the
run's end, error bars only where there are several runs, the scene zoomed on the action."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.container import ErrorbarContainer

from dartmpc.experiments.campaign import wilson_interval
from dartmpc.sim.replay import RunRecord, load_run
from dartmpc.viz.axes import fit_axis
from dartmpc.viz.campaign_plots import draw_violation_rates
from dartmpc.viz.experiment_plots import draw_speeds
from dartmpc.viz.scene import action_ticks, closest_tick, has_opponents, window


def test_a_bound_far_above_the_times_is_drawn_off_scale():
    rng = np.random.default_rng(0)
    times = 45.0 + 5.0 * rng.random(500)           # ms
    near = times + 8.0
    fig, ax = plt.subplots()
    ax.plot(times)
    ax.plot(near)
    ax.axhline(200.0)
    info = fit_axis(ax, [times], {"influence": near, "fixed": np.full(500, 200.0)})
    assert info["scale"] == "linear" and info["off_scale"] == ["fixed"]
    lo, hi = ax.get_ylim()
    assert hi < 100.0 and hi > near.max() and lo <= times.min()
    plt.close(fig)


def test_data_spanning_decades_gets_a_log_axis_and_close_series_stay_linear():
    fig, ax = plt.subplots()
    spiky = np.r_[np.full(200, 1.0), np.full(5, 80.0)]
    ax.plot(spiky)
    assert fit_axis(ax, [spiky])["scale"] == "log" and ax.get_yscale() == "log"
    fig2, ax2 = plt.subplots()
    a = np.linspace(40, 60, 100)
    ax2.plot(a)
    info = fit_axis(ax2, [a], {"bound": a + 20})
    assert info == {"scale": "linear", "off_scale": [], "ylim": ax2.get_ylim()}
    plt.close(fig)
    plt.close(fig2)


def _record(t_stop: float, t_max: float, finished: bool) -> RunRecord:
    t = np.arange(0.0, t_max + 1e-9, 0.01)
    v = np.where(t < t_stop, 10.0, 0.0)
    traj = {"time": t, "vx": v, "vy": np.zeros_like(t)}
    return RunRecord(path=None, result={"controller": "plan-a", "compensation": "none",
                                        "finished": finished, "stop_reason": "t_max"},
                     traj=traj)


def test_speed_axis_ends_where_the_runs_end_not_at_the_time_limit():
    stopped = _record(t_stop=20.0, t_max=89.0, finished=False)   # stood still to t_max
    lap = _record(t_stop=50.0, t_max=50.0, finished=True)
    fig, ax = plt.subplots()
    end = draw_speeds(ax, [stopped, lap])
    assert end == 50.0 and ax.get_xlim()[1] < 52.0
    stopped_line = ax.get_lines()[0]
    assert stopped_line.get_xdata()[-1] < 21.0
    plt.close(fig)


def _summary(n: int) -> list[dict]:
    rows = []
    for mode in ("none", "full"):
        for ta, v in ((0.0, 0), (0.05, n), (0.1, n)):
            v = v if mode == "none" else 0
            rows.append({"controller": "plan-a", "compensation": mode, "compute_delay": "paper",
                         "actuation_delay": ta, "runs": n, "errors": 0,
                         "violation_rate": v / n,
                         "violation_rate_ci95": list(wilson_interval(v, n))})
    return rows


def test_error_bars_only_with_several_runs_per_point():
    fig, ax = plt.subplots()
    assert draw_violation_rates(ax, _summary(1)) == "single"
    assert not any(isinstance(c, ErrorbarContainer) for c in ax.containers)
    fig2, ax2 = plt.subplots()
    assert draw_violation_rates(ax2, _summary(5)) == "rates"
    fig3, ax3 = plt.subplots()
    assert draw_violation_rates(ax3, []) == "empty"
    plt.close(fig3)
    assert any(isinstance(c, ErrorbarContainer) for c in ax2.containers)
    plt.close(fig)
    plt.close(fig2)


def test_run_folder_keeps_plans_tube_and_opponents_compactly(short_run):
    rec = load_run(short_run)
    z = rec.replay
    assert (short_run / "replay.npz").stat().st_size < 300_000
    n_cycles = rec.result["counters"]["cycles"]
    assert z["plan_se"].shape[0] == n_cycles == len(z["tube_e1"])
    assert np.isfinite(z["plan_se"][:, 0]).all()       # Plan A: every cycle has states
    assert z["opp_pose"].shape == (len(rec.t), 1, 3)
    # a plan's first state (at its t_start, after the delay shift) is where the car gets to
    for c in (0, n_cycles // 2):
        i = int(np.searchsorted(rec.t, z["plan_t_start"][c]))
        xy = rec.frenet_to_xy(z["plan_se"][c, 0, 0], z["plan_se"][c, 0, 1])
        assert np.hypot(*(xy - [rec.traj["x"][i], rec.traj["y"][i]])) < 0.5


def test_scene_is_zoomed_on_the_action(short_run):
    rec = load_run(short_run)
    assert has_opponents(rec)
    x0, x1, y0, y1 = window([rec])
    cone = rec.replay["opp_pose"][0, 0, :2]
    assert x0 < cone[0] < x1 and y0 < cone[1] < y1
    c = closest_tick(rec)
    assert action_ticks(rec)[0] <= c <= action_ticks(rec)[1]
    track = np.vstack([rec.replay["left"], rec.replay["right"]])
    assert (x1 - x0) < 0.5 * np.ptp(track[:, 0])       # not the whole circuit
    for png in ("scene.png", "trajectory.png", "signals.png", "delay.png"):
        assert (short_run / png).stat().st_size > 0


def test_a_figure_can_be_written_again_over_the_last_one(cli, shared_data, tmp_path):
    trace = shared_data / "reference-traces" / "times_500.txt"
    png = tmp_path / "bounds.png"
    for _ in range(2):   # the second run rewrites the file
        res = cli("delay-bound", str(trace), "--method", "influence", "--plot", str(png))
        assert res.code == 0, res.stderr
    assert png.stat().st_size > 0


def test_a_lap_map_zooms_an_inset_on_where_an_unfinished_run_ended(tmp_path):
    """Without opponents the map shows the whole circuit; a run that did not finish gets an
    inset zoomed on its end (its path, footprint there), none when every run finished."""
    from dartmpc.sim.run import run_scenario
    from dartmpc.viz.scene import _inset_of_ends

    run_scenario("lap", {"track": "dart-short", "controller": "pure-pursuit", "t_max": 2.0,
                         "compute_delay": "const:0", "actuation_delay": 0.0},
                 out_dir=tmp_path / "run", progress=False)
    rec = load_run(tmp_path / "run")
    assert not rec.result["finished"] and not has_opponents(rec)
    fig, ax = plt.subplots()
    _inset_of_ends(ax, [rec], rec)
    assert len(ax.child_axes) == 1
    ins = ax.child_axes[0]
    end = np.array([rec.traj["x"][-1], rec.traj["y"][-1]])
    (x0, x1), (y0, y1) = ins.get_xlim(), ins.get_ylim()
    assert x0 < end[0] < x1 and y0 < end[1] < y1
    track = np.vstack([rec.replay["left"], rec.replay["right"]])
    assert (x1 - x0) < 0.5 * np.ptp(track[:, 0])       # zoomed, not the circuit
    plt.close(fig)
    rec.result["finished"] = True
    fig, ax = plt.subplots()
    _inset_of_ends(ax, [rec], rec)
    assert not ax.child_axes
    plt.close(fig)


def test_campaign_curves_keep_the_assumption_arms_and_lags_apart(tmp_path):
    """Told the truth, a preset and ``auto`` are separate curves (they were drawn on one row,
    a violation and a clean run on the same spot); a lap-time group of one lap is a marker,
    not a box."""
    from dartmpc.viz.campaign_plots import plot_campaign, series_key

    base = {"controller": "plan-a", "compensation": "full", "compute_delay": "paper",
            "actuation_delay": 0.1, "runs": 1, "errors": 0, "violation_rate": 0.0,
            "violation_rate_ci95": [0.0, 0.8]}
    arms = [dict(base), dict(base, assumed_actuation_delay=0.03, assumed_steering_lag=11.0),
            dict(base, assumed_actuation_delay="auto", assumed_steering_lag="auto",
                 steering_lag=5.0, violation_rate=1.0)]
    keys = {series_key(a) for a in arms}
    assert len(keys) == 3 and ("plan-a", "full", "paper") in keys
    assert ("plan-a", "full", "paper", "K_δ 5", "assumes auto / auto") in keys
    fig, ax = plt.subplots()
    assert draw_violation_rates(ax, arms) == "single"
    assert len(ax.get_yticks()) == 3
    plt.close(fig)
    rows = [dict(a, status="ok", lap_time_s=38.4) for a in arms]
    for p in plot_campaign(rows, arms, tmp_path):
        assert p.stat().st_size > 0
