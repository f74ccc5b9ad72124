"""Benchmark: Plan A's per-cycle QP (OSQP, fixed pattern) vs the same horizon as an NLP.

A closed loop (plant at 2 ms, low level at 100 Hz, one high-level cycle per 50 ms, zero delay)
drives the race car (plan-a as built by the registry: tube, pedal map, speed reference) along
the racing line of ``dart-short``; every cycle's wall time of ``linearise + update + solve`` (``DelayAwareController.solve_from``) is recorded. The
recorded initial states are then re-solved by a CasADi/IPOPT NLP of the same horizon (the
reference implementation's approach: Opti stack, nonlinear model f with RK4 per step, same
cost, input box / rate, soft e1 bounds, e2 box, warm-started from the previous solution).

Prints ONE JSON line: medians / p99s in ms (whole cycle in wall and thread CPU time, its OSQP
part — data update, warm start, solve — and the rest: linearisation, track / tube look-ups, QP
assembly and checks), OSQP iterations, the ratio NLP / QP, and the loop's tracking.

Jitter baseline: after every cycle a twin controller re-plans the loop's first cycle from a
reset (the same state, data, warm start and iterations every time: identical work), timed the
same way. Its spread is the machine's, not the controller's (20 runs on the shared 2-core
VM: baseline median 1.60-1.80 ms, p99 1.9-4.4 ms for the same cold 95-iteration solve every
time); ``p99_over_baseline_p99`` puts the cycle's p99 against it (0.45-4.5 in those runs).
Run: ``.venv/bin/python benchmarks/bench_mpc.py [--cycles 400] [--nlp 60]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _closed_loop(cycles: int):
    from dartmpc.calibration import calibration_for
    from dartmpc.control.controllers.plan_a import make_plan_a
    from dartmpc.control.model.declaration import MODEL
    from dartmpc.control.model.dynamics import ControllerParams

    I = MODEL.index
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.sim.simulator import Observer
    from dartmpc.track import load_track
    from dartmpc.vehicle import Plant
    from dartmpc.vehicle.params import RACE_CAR

    line = compute_racing_line(load_track("dart-short"), vehicle=RACE_CAR)
    track = line.as_reference()
    idn = calibration_for(RACE_CAR)
    p = ControllerParams.from_identification(idn)
    ctrl, twin = (make_plan_a(reference=track, racing_line=line, vehicle=RACE_CAR,
                              identified=idn, compensation="none", actuation_delay=0.0,
                              config={}) for _ in range(2))
    plant = Plant(RACE_CAR, dt=0.002)
    xy = np.asarray(track.position(0.0)).reshape(-1)
    v0 = float(ctrl.solver.problem.speed(np.array([0.0]))[0])
    st = np.array([xy[0], xy[1], float(np.asarray(track.heading(0.0)).reshape(-1)[0]), v0,
                   0.0, 0.0, 0.0])
    observer = Observer(track)   # the simulator's: true Frenet pose of the plant state
    times, cpu_ms, osqp_ms, iters, states, e1, base = [], [], [], [], [], [], []
    t = 0.0
    x_first = None
    for _ in range(cycles):
        x_init = ctrl.feedback_state(observer.observe(t, st))
        x_init[I.S] = float(track.wrap(x_init[I.S]))
        if x_first is None:
            x_first = x_init.copy()
        t0, c0 = time.perf_counter(), time.thread_time()
        plan = ctrl.solve_from(t, x_init)
        times.append((time.perf_counter() - t0) * 1e3)
        cpu_ms.append((time.thread_time() - c0) * 1e3)
        osqp_ms.append(plan.info.get("qp_ms") or 0.0)
        iters.append(plan.info.get("iterations", 0))
        states.append((x_init.copy(), plan.u[0].copy()))
        twin.reset(0)
        x_twin = x_first.copy()
        t1 = time.perf_counter()
        twin.solve_from(0.0, x_twin)
        base.append((time.perf_counter() - t1) * 1e3)
        for j in range(5):
            k = j // 5
            x = ctrl.feedback_state(observer.observe(t + 0.01 * j, st))
            frac = j / 5
            xbar = plan.x[k] + frac * (plan.x[k + 1] - plan.x[k])
            u = np.clip(plan.u[k] + plan.K @ (x - xbar), [-RACE_CAR.delta_max, -1], [RACE_CAR.delta_max, 1])
            st = plant.advance(st, (float(u[0]), float(u[1])), 0.01)
            e1.append(x[I.E1])
        t += 0.05
    phases = {"osqp_ms": np.array(osqp_ms), "iterations": np.array(iters),
              "cpu_ms": np.array(cpu_ms), "baseline_ms": np.array(base[1:])}
    return ctrl, track, p, np.array(times), phases, states, np.array(e1)


def _nlp(ctrl, track, p, states, n_solves: int):
    import casadi as ca

    from dartmpc.control.model.declaration import MODEL

    I = MODEL.index

    cfg, mc = ctrl.solver.cfg, ctrl.solver.mpc_cfg
    N, dt = mc.N, mc.dt
    a, b, c = p.Cf + p.Cr, p.Cf * p.lf - p.Cr * p.lr, p.Cf * p.lf**2 + p.Cr * p.lr**2
    mp = ctrl.solver.model

    def f(x, u, kap):
        V = ca.fmax(x[4], 1.0)
        dde1 = (-a * x[1] / V + a * x[2] - b * x[3] / V + p.Cf * x[6]) / p.m - (b / p.m + V**2) * kap
        dde2 = (-b * x[1] / V + b * x[2] - c * x[3] / V + p.Cf * p.lf * x[6]) / p.Iz - c * kap / p.Iz
        ds = (x[4] - x[1] * ca.sin(x[2])) / (ca.cos(x[2]) * ca.fmax(1 - kap * x[0], 0.05))
        return ca.vertcat(x[1], dde1, x[3], dde2, mp.K_p * u[1] - mp.K_f * x[4], ds,
                          mp.K_delta * (u[0] - x[6]))

    opti = ca.Opti()
    X = opti.variable(7, N + 1)
    U = opti.variable(2, N)
    S = opti.variable(1, N)
    x0 = opti.parameter(7)
    kap = opti.parameter(N)
    vref = opti.parameter(N + 1)
    wl = opti.parameter(N)
    wr = opti.parameter(N)
    uprev = opti.parameter(2)
    Q = np.asarray(mc.Q)
    QN = mc.terminal_weight()
    J = 0
    for k in range(N):
        xk = X[:, k]
        err = xk - ca.vertcat(0, 0, 0, 0, vref[k], xk[5], 0)
        J += ca.sum1(Q * err**2) + mc.R[0] * U[0, k] ** 2 + mc.R[1] * U[1, k] ** 2
        du = U[:, k] - (uprev if k == 0 else U[:, k - 1])
        J += mc.R_rate[0] * du[0] ** 2 + mc.R_rate[1] * du[1] ** 2
        J += mc.slack_l1 * S[k] + mc.slack_l2 * S[k] ** 2
        k1 = f(xk, U[:, k], kap[k])
        k2 = f(xk + dt / 2 * k1, U[:, k], kap[k])
        k3 = f(xk + dt / 2 * k2, U[:, k], kap[k])
        k4 = f(xk + dt * k3, U[:, k], kap[k])
        opti.subject_to(X[:, k + 1] == xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        opti.subject_to(opti.bounded(-mc.dt * p.delta_rate_max, du[0], mc.dt * p.delta_rate_max))
        opti.subject_to(opti.bounded(-mc.dt * cfg.pedal_rate, du[1], mc.dt * cfg.pedal_rate))
        opti.subject_to(X[0, k + 1] <= wl[k] + S[k])
        opti.subject_to(X[0, k + 1] >= -wr[k] - S[k])
        opti.subject_to(opti.bounded(-cfg.e2_max, X[2, k + 1], cfg.e2_max))
    eN = X[:, N] - ca.vertcat(0, 0, 0, 0, vref[N], X[5, N], 0)
    J += ca.mtimes([eN.T, QN, eN])
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(opti.bounded(-p.delta_max, U[0, :], p.delta_max))
    opti.subject_to(opti.bounded(-cfg.brake_limit * ctrl.solver.problem.ped_lo, U[1, :], ctrl.solver.problem.ped_hi))
    opti.subject_to(S >= 0)
    opti.minimize(J)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "warm_start_init_point": "yes", "max_iter": 200, "tol": 1e-6})
    times, fails, sol = [], 0, None
    half = 0.5 * p.width + cfg.lane_margin
    for x_init, _ in states[:n_solves]:
        s = track.wrap(x_init[I.S] + x_init[I.VX] * dt * np.arange(N + 1))
        opti.set_value(x0, x_init)
        opti.set_value(kap, np.asarray(track.curvature(s[:N])))
        opti.set_value(vref, ctrl.solver.problem.speed(s))
        opti.set_value(wl, np.asarray(track.width_left(s[1:])) - half)
        opti.set_value(wr, np.asarray(track.width_right(s[1:])) - half)
        opti.set_value(uprev, [x_init[I.DELTA], 0.0])
        if sol is not None:
            opti.set_initial(sol.value_variables())
        else:
            opti.set_initial(X, np.tile(x_init[:, None], (1, N + 1)))
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
        except RuntimeError:
            fails += 1
            sol = None
        times.append((time.perf_counter() - t0) * 1e3)
    return np.array(times), fails


def main() -> None:
    from dartmpc.control.model.dynamics import linearisation_backend

    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=400)
    ap.add_argument("--nlp", type=int, default=60)
    args = ap.parse_args()
    ctrl, track, p, qp_ms, phases, states, e1 = _closed_loop(args.cycles)
    nlp_ms, nlp_fail = _nlp(ctrl, track, p, states, args.nlp)
    qp_med = float(np.median(qp_ms))
    out = {
        "bench": "mpc", "N": ctrl.solver.N, "dt_s": ctrl.solver.dt, "cycles": len(qp_ms),
        "linearisation": linearisation_backend(),
        "qp_cycle_ms": {"median": qp_med, "p99": float(np.percentile(qp_ms, 99)),
                        "max": float(qp_ms.max())},
        # the same cycles in thread CPU time (excludes time descheduled on a shared machine)
        "qp_cycle_cpu_ms": {"median": float(np.median(phases["cpu_ms"])),
                            "p99": float(np.percentile(phases["cpu_ms"], 99))},
        # the OSQP part of the cycle (data update + warm start + solve) and its iterations
        "osqp_ms": {"median": float(np.median(phases["osqp_ms"])),
                    "p99": float(np.percentile(phases["osqp_ms"], 99))},
        # everything else of the cycle (Python / numpy, the linearisation's state-dependent
        # entries compiled with numba when the 'fast' extra is installed): cycle minus OSQP
        "non_osqp_ms": {"median": float(np.median(qp_ms - phases["osqp_ms"])),
                        "p99": float(np.percentile(qp_ms - phases["osqp_ms"], 99))},
        "iterations": {"median": float(np.median(phases["iterations"])),
                       "p99": float(np.percentile(phases["iterations"], 99)),
                       "max": int(phases["iterations"].max())},
        "nlp_ms": {"median": float(np.median(nlp_ms)), "p99": float(np.percentile(nlp_ms, 99)),
                   "solves": len(nlp_ms), "failures": nlp_fail},
        "ratio_nlp_over_qp": float(np.median(nlp_ms) / qp_med),
        # identical work every time (see the module docstring): the machine's jitter
        "baseline_ms": {"median": float(np.median(phases["baseline_ms"])),
                        "p99": float(np.percentile(phases["baseline_ms"], 99))},
        "p99_over_baseline_p99": float(np.percentile(qp_ms, 99)
                                       / np.percentile(phases["baseline_ms"], 99)),
        "fallback_cycles": int(ctrl._fallback),
        "loop_rms_e1_m": float(np.sqrt(np.mean(e1**2))), "loop_max_abs_e1_m": float(np.abs(e1).max()),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
