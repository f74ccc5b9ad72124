"""dartmpc.gym — the simulator's scenarios as Gymnasium environments (extra ``gym``).

``import dartmpc.gym`` registers, under the ``dartmpc/`` namespace:

=============================  ===============================================================
``dartmpc/racing-lap-v0``      one flying lap of ``dart-gp`` (race car; ``track=...`` for
                               another circuit, e.g. ``dart-short``)
``dartmpc/static-obstacle-v0`` passenger car on ``dart-road``, a parked car in its lane
``dartmpc/sudden-braking-v0``  race car behind an opponent that brakes at μg at t = 2 s
``dartmpc/overtake-turn-v0``   race car 70 m behind a slower car before a corner, at 45 m/s
=============================  ===============================================================

``gymnasium.make(ID, **kw)``: ``kw`` are :class:`~dartmpc.gym.env.DartEnv` arguments, among
them any top-level scenario field (``track``, ``compute_delay``, ``actuation_delay``,
``t_max``, ``measurement_noise``, ...). Defaults: the paper's delays, computation delay
``paper`` and t_a = 0.03 s, whatever the scenario file says.

**Step = one high-level cycle** of the event-driven simulator
(:class:`dartmpc.sim.simulator.Simulation`, the one behind ``dartmpc run``): the action is
the command for the cycle that started at the observation's time t; it reaches the low-level
loop's buffer at t + t_c (t_c drawn from the compute-delay source; ``measured`` uses the wall
clock between the env's return and the next ``step``), is held from its arrival (for at most
``hold_s``, default 0.5 s; after that the loop brakes), is issued every 10 ms, reaches the
plant t_a later through the actuation FIFO and steers through the plant's first-order lag
(K_δ). The next observation is taken at the next cycle start, t + max(t_c, 10 ms).

**Action** ``Box([-1, -1], [1, 1], float32)``: ``[δ / δ_max, p]`` — steering command as a
fraction of the car's steering limit (δ_max = ``env.unwrapped.delta_max`` rad, + left) and
pedal (+1 full drive, −1 full brake). A non-finite action brakes (pedal −1, steering held)
and is reported as ``info["fallback"]``.

**Observation** ``Box(float32, 25)``, the measurement at the cycle start, clipped to the
bounds of :data:`~dartmpc.gym.observation.OBS_FIELDS` (name, low, high, meaning):
0-4 the Plan B policy features ξ = [δx, δy, δθ, v_ego, v_target] (waypoint ahead on the
racing line in the body frame, m / rad / m/s; v_target from the reduced-grip profile the
shipped policy was trained on), 5 e1 (m), 6 e2 (rad) to the racing line, 7 v_y (m/s),
8 yaw rate (rad/s), 9 actual steering / δ_max, 10-11 room to the left / right boundary (m,
< 0 outside), 12 racing-line curvature (1/m), 13 previous cycle's t_c (s), 14 progress
(0-1), 15-24 the two nearest opponents within 200 m along the line
(Δs, Δe (m), Δv_s (m/s), v_e (m/s), present 0/1).

**Reward** per step (:class:`~dartmpc.gym.env.RewardConfig`): + metres of centre-line
progress, − 100 per second with a footprint corner outside the track, − 100 per second of
overlap with an opponent, − 100 once if the episode ends off track, non-finite or colliding.

**Episode end**: ``terminated`` when the lap (open road: the road) is done, the CoG is more
than 20 m outside the track, the state is non-finite, or (``terminate_on_collision``,
default) at the first overlap with an opponent; ``truncated`` at the scenario's ``t_max``
(sim time). ``info`` per step: ``t``, ``t_c``, ``bound`` (s), ``lap_fraction``,
``violation_m`` (deepest footprint excursion in the step, m), ``min_gap_m``, ``fallback``;
at the last step also ``stop_reason`` and ``metrics``, the run's metric dict of the CLI
contract (``completed``, ``lap_time_s``, ``boundary_violations``, ``collisions``,
``min_gap_m``, ``delay_bound``, ...).

**Seeding**: ``reset(seed=S)`` runs the scenario with seed S (the CLI's ``--seed``: the same
computation-delay samples, noise); the same seed and actions give the same rollout.

:class:`~dartmpc.gym.guard.DelaySafetyGuard` puts Plan B's delay-aware guard around any
agent's actions; :class:`~dartmpc.gym.agent.PolicyAgent` turns a feature policy (the shipped
ONNX file by default) into an agent.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from dartmpc.gym.agent import PolicyAgent
from dartmpc.gym.env import DartEnv, RewardConfig
from dartmpc.gym.guard import DelaySafetyGuard, HeldCommand

#: Environment id → built-in scenario.
ENVIRONMENTS = {
    "dartmpc/racing-lap-v0": "lap",
    "dartmpc/static-obstacle-v0": "static-obstacle",
    "dartmpc/sudden-braking-v0": "sudden-braking",
    "dartmpc/overtake-turn-v0": "overtake-turn",
}

for _id, _scenario in ENVIRONMENTS.items():
    if _id not in registry:
        register(id=_id, entry_point="dartmpc.gym.env:DartEnv", kwargs={"scenario": _scenario})

__all__ = ["ENVIRONMENTS", "DartEnv", "DelaySafetyGuard", "HeldCommand", "PolicyAgent",
           "RewardConfig"]
