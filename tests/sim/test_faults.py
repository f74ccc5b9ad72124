"""Fault injection (dartmpc.sim.faults): every kind perturbs the run as specified, level 0 is
the fault-free run, bad specs are refused (library: ScenarioError; CLI: one line, exit 2)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from dartmpc.control.controllers.pure_pursuit import PurePursuit
from dartmpc.delay import parse_compute_delay
from dartmpc.errors import ConfigError, ScenarioError
from dartmpc.sim.faults import KINDS, Fault, parse_fault, physics_check
from dartmpc.sim.scenario import parse_scenario
from dartmpc.sim.simulator import SimConfig, simulate
from dartmpc.track import load_track
from dartmpc.vehicle import RACE_CAR, Plant, initial_state

ONSET = 1.0
S0 = 125.0   # m: 15 m before dart-short's first corner (s 140-190 m)


@pytest.fixture(scope="module")
def track():
    return load_track("dart-short")


class Recording(PurePursuit):
    """Pure pursuit at 15 m/s that records what it observed and the solver faults it got."""

    def __init__(self, track):
        super().__init__(track, lambda s: np.full(np.shape(s), 15.0), RACE_CAR)
        self.seen: list[tuple[float, np.ndarray]] = []
        self.failures: list[tuple[int, float]] = []

    def plan(self, obs):
        self.seen.append((obs.t, np.array(obs.state)))
        return super().plan(obs)

    def inject_solver_failures(self, k):
        self.failures.append((k, len(self.seen)))   # the next plan() is the failing one


def _run(track, faults=(), *, delay="normal:0.03,0.005", t_a=0.02, t_max=2.5, noise=None,
         ctrl=None, s0=S0):
    x, y = track.position(s0)
    x0 = initial_state(float(x), float(y), float(track.heading(s0)), 15.0)
    ctrl = ctrl or Recording(track)
    plant = Plant(RACE_CAR, noise=None, rng=np.random.default_rng(7))
    log = simulate(plant, ctrl, parse_compute_delay(delay), track=track, reference=track,
                   x0=x0, rng=np.random.default_rng(0),
                   config=SimConfig(t_max=t_max, actuation_delay=t_a, faults=tuple(faults),
                                    measurement_noise=noise))
    return log, ctrl


def _fault(kind, level, **kw):
    return Fault(kind, float(level), t=kw.pop("t", None if "s" in kw else ONSET), **kw)


LEVELS = {"compute_spike": 8, "dropped_cycles": 5, "measurement_dropout": 20,
          "localisation_jump": 0.8, "process_noise": 2.0, "actuation_delay": 0.1,
          "friction_drop": 0.5, "steer_rate_limit": 0.95, "solver_failure": 3}
EXTRA = {"friction_drop": {"s": 140.0, "length": 50.0}, "localisation_jump": {"duration": 0.5}}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_zero_level_is_no_fault_and_the_level_perturbs(track, kind):
    base, _ = _run(track)
    zero, _ = _run(track, [_fault(kind, 0, **EXTRA.get(kind, {}))])
    np.testing.assert_array_equal(zero.state, base.state)
    np.testing.assert_array_equal(zero.cycle_tc, base.cycle_tc)
    assert zero.faults[0]["injected"] == 0
    hit, _ = _run(track, [_fault(kind, LEVELS[kind], **EXTRA.get(kind, {}))])
    assert hit.faults[0]["onset_t_s"] is not None
    assert hit.faults[0]["injected"] > 0 or kind == "solver_failure"   # counted by plan-a
    onset = hit.faults[0]["onset_t_s"]
    before = base.t < onset - 1e-9
    np.testing.assert_array_equal(hit.state[before], base.state[before])
    if kind != "solver_failure":   # the recording controller has no solver to fail
        n = min(len(hit.t), len(base.t))
        assert np.abs(hit.state[:n] - base.state[:n]).max() > 1e-6


def test_compute_spike_takes_m_times_the_mean(track):
    log, _ = _run(track, [_fault("compute_spike", 8, cycles=3)])
    k = int(np.searchsorted(log.cycle_t, ONSET - 1e-9))
    mean = log.cycle_tc[:k].mean()
    assert np.all(log.cycle_tc[k:k + 3] >= 8 * mean * 0.999)   # running mean: >= 8x before
    assert log.cycle_tc[k + 3] < 2 * mean
    assert log.faults[0]["injected"] == 3


def test_dropped_cycles_never_arrive(track):
    base, _ = _run(track)
    log, _ = _run(track, [_fault("dropped_cycles", 4)])
    lost = log.counters["cycles"] - log.counters["plans_arrived"]
    lost0 = base.counters["cycles"] - base.counters["plans_arrived"]
    assert lost - lost0 == 4 and log.faults[0]["injected"] == 4


def test_measurement_dropout_holds_the_last_measurement(track):
    _, ctrl = _run(track, [_fault("measurement_dropout", 30)], noise=(0.01,) * 7)
    window = [(t, x) for t, x in ctrl.seen if ONSET - 1e-9 <= t < ONSET + 0.3 - 1e-9]
    assert len(window) >= 3
    last_before = [x for t, x in ctrl.seen if t < ONSET - 1e-9][-1]
    for _, x in window:
        np.testing.assert_array_equal(x, last_before)
    after = [x for t, x in ctrl.seen if t >= ONSET + 0.3 + 1e-9]
    assert not np.array_equal(after[0], last_before)


def test_localisation_jump_offsets_the_position_left_of_the_heading(track):
    log, ctrl = _run(track, [_fault("localisation_jump", 0.8, duration=0.5)])
    psi = log.state[int(np.searchsorted(log.t, ONSET - 1e-9)), 2]
    for t, x in ctrl.seen:   # (the cycle at the onset tick itself starts before the tick)
        if min(abs(t - ONSET), abs(t - ONSET - 0.5)) < 1e-6 or abs(t * 100 - round(t * 100)) > 1e-6:
            continue   # (and cycles between ticks: the log holds tick states)
        k = int(np.searchsorted(log.t, t - 1e-9))
        d = x[:2] - log.state[k, :2]
        expect = 0.8 * np.array([-math.sin(psi), math.cos(psi)]) if ONSET < t < ONSET + 0.5 \
            else np.zeros(2)
        np.testing.assert_allclose(d, expect, atol=1e-9)


def test_steer_rate_limit_slows_the_actuator(track):
    f = _fault("steer_rate_limit", 0.95)
    log, _ = _run(track, [f], t_max=3.0)
    rate = np.abs(np.diff(log.state[:, 6]) / np.diff(log.t))
    after = log.t[1:] > ONSET + 0.02
    assert rate[after].max() <= 0.05 * RACE_CAR.delta_rate_max * 1.001
    base, _ = _run(track, t_max=3.0)
    base_rate = np.abs(np.diff(base.state[:, 6]) / np.diff(base.t))
    assert base_rate[base.t[1:] > ONSET + 0.02].max() > 1.5 * rate[after].max()
    plant = Plant(RACE_CAR)
    x = initial_state(0, 0, 0, 20.0)
    assert plant.derivative(x, (0.3, 0.0))[6] == pytest.approx(RACE_CAR.delta_rate_max)
    plant.set_conditions(rate_scale=0.3)
    assert plant.derivative(x, (0.3, 0.0))[6] == pytest.approx(0.3 * RACE_CAR.delta_rate_max)


def test_friction_drop_acts_only_in_its_zone(track):
    plant = Plant(RACE_CAR)
    x = initial_state(0, 0, 0, 30.0, delta=0.2)   # a 0.2 rad front slip: friction-limited
    full = plant.derivative(x, (0.2, 0.0))[4]     # = the lateral force / m (vy = r = 0)
    plant.set_conditions(mu_scale=0.5)
    assert abs(plant.derivative(x, (0.2, 0.0))[4]) == pytest.approx(0.5 * abs(full), rel=0.05)
    log, _ = _run(track, [Fault("friction_drop", 0.5, s=140.0, length=15.0)])
    s = np.asarray(track.to_frenet(log.state[:, :2])[0])
    in_zone = int(np.sum((s >= 140.0) & (s < 155.0)))
    assert abs(log.faults[0]["injected"] - in_zone) <= 1


def test_solver_failure_is_handed_to_the_controller_once(track):
    _, ctrl = _run(track, [_fault("solver_failure", 3)])
    assert len(ctrl.failures) == 1 and ctrl.failures[0][0] == 3
    k = ctrl.failures[0][1]
    assert ctrl.seen[k][0] >= ONSET - 1e-9 and ctrl.seen[k - 1][0] < ONSET


def test_solver_failure_needs_a_controller_that_can_fail(track):
    class Plain(PurePursuit):
        pass

    with pytest.raises(ConfigError, match="solver_failure"):
        _run(track, [_fault("solver_failure", 1)],
             ctrl=Plain(track, lambda s: np.full(np.shape(s), 15.0), RACE_CAR))


def test_actuation_delay_fault_delays_the_commands(track):
    log, _ = _run(track, [_fault("actuation_delay", 0.1, duration=0.5)])
    assert log.faults[0]["injected"] == 50   # 0.5 s of 100 Hz commands


@pytest.mark.parametrize("spec, match", [
    ({"kind": "meteor", "level": 1, "t": 1}, "unknown"),
    ({"kind": "compute_spike", "t": 1}, "level"),
    ({"kind": "compute_spike", "level": 2, "t": 1, "s": 3}, "exactly one onset"),
    ({"kind": "compute_spike", "level": 2}, "exactly one onset"),
    ({"kind": "friction_drop", "level": 0.3, "t": 1}, "track position"),
    ({"kind": "friction_drop", "level": 1.5, "s": 1}, "level"),
    ({"kind": "dropped_cycles", "level": 2.5, "t": 1}, "count"),
    ({"kind": "process_noise", "level": -1, "t": 1}, "level"),
    ({"kind": "process_noise", "level": "x", "t": 1}, "number"),
    ({"kind": "compute_spike", "level": 2, "t": 1, "cycles": 0}, "cycles"),
    ({"kind": "solver_failure", "level": 2, "t": 1, "length": 5}, "unknown key"),
    ({"kind": "compute_spike", "level": 2, "t": float("nan")}, "'t'"),
])
def test_bad_fault_specs_are_refused(spec, match):
    with pytest.raises(ScenarioError, match=match):
        parse_fault(spec, "test")
    with pytest.raises(ScenarioError):
        parse_scenario({"faults": [spec]}, name="x", source="x.yaml")


def test_bad_fault_spec_cli_exits_2_with_one_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("track: dart-short\nfaults:\n  - {kind: friction_drop, level: 0.3, t: 2}\n")
    code = f"import sys; sys.argv = ['dartmpc', 'run', {str(p)!r}]; import dartmpc.cli as c; c.main()"
    r = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "friction_drop" in lines[0] and "Traceback" not in r.stderr


def test_friction_fault_on_a_plant_without_friction_control_is_refused():
    from dartmpc.plants import parse_plant
    from dartmpc.sim.run import check_fault_plant

    check_fault_plant((Fault("steer_rate_limit", 0.5, t=1.0),), parse_plant("commonroad-std"))
    with pytest.raises(ConfigError, match="friction_drop"):
        check_fault_plant((Fault("friction_drop", 0.5, s=1.0),), parse_plant("commonroad-std"))


def test_physics_check_labels_a_corner_taken_too_fast_on_ice(track):
    """On the racing line at its speed, a 90 % friction drop is unavoidable (it can neither
    stop before the edge nor corner); the fault-free friction is avoidable."""
    from dartmpc.runtime.build import plan_racing_line

    rl = plan_racing_line(track, RACE_CAR)
    ref = rl.as_reference()
    s_corner = float(ref.length) * 0.0
    kap = np.abs(np.asarray(ref.curvature(np.arange(0, ref.length, 1.0))))
    s_corner = float(np.argmax(kap)) - 30.0   # 30 m before the tightest point
    x, y = np.asarray(ref.position(s_corner)).reshape(2)
    v = float(np.asarray(rl.speed_at(s_corner)).reshape(-1)[0])
    st = initial_state(float(x), float(y), float(ref.heading(s_corner)), v)
    s_c = float(np.asarray(track.to_frenet(np.array([[x, y]]))[0]).reshape(-1)[0])
    ice = physics_check(Fault("friction_drop", 0.9, s=max(0.0, s_c - 1.0), length=200.0), st,
                        track=track, reference=ref, mu=RACE_CAR.mu, t_a=0.03)
    assert ice["unavoidable"] and 0 < ice["min_impact_speed_mps"] <= v
    dry = physics_check(Fault("friction_drop", 0.0, s=max(0.0, s_c - 1.0)), st,
                        track=track, reference=ref, mu=RACE_CAR.mu, t_a=0.03)
    assert not dry["unavoidable"] and dry["min_impact_speed_mps"] == 0.0


def test_the_cli_fault_option_parses_into_a_fault_mapping():
    from dartmpc.sim.faults import parse_fault_option

    assert parse_fault_option("friction_drop,level=0.3,s=110,length=80") == {
        "kind": "friction_drop", "level": 0.3, "s": 110.0, "length": 80.0}
    assert parse_fault_option("compute_spike,level=5,t=2,cycles=3")["cycles"] == 3
    for bad in ("friction_drop,level=0.3,t=1", "compute_spike,level", "compute_spike,t=1,level=x",
                "meteor,level=1,t=1"):
        with pytest.raises(ScenarioError, match="--fault"):
            parse_fault_option(bad)


def test_bad_fault_option_cli_exits_2_with_one_line():
    code = ("import sys; sys.argv = ['dartmpc', 'run', 'lap', '--fault', "
            "'dropped_cycles,level=2.5,t=1']; import dartmpc.cli as c; c.main()")
    r = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "count" in lines[0]
