"""Controller registry: name -> factory. Add a controller with one line in ``CONTROLLERS``.

Every factory takes the same keyword arguments:

- ``reference``: the controller's reference line as a Track (``RacingLine.as_reference()``);
- ``racing_line``: the RacingLine (velocity profile ``speed_at(s)``, ``lap_time``);
- ``vehicle``: the nominal VehicleParams preset of the car (geometry, limits);
- ``identified``: the calibration (:class:`dartmpc.calibration.Calibration`, or a lazy one made
  on first access): a Mapping of the identified model (``K_delta``, ``K_p``, ...) plus the
  spec-sheet geometry, and the tube sets / profile limits (``tube_schedule``,
  ``controller_vehicle``, ``steer_rate_limit``) — lazily
  computed by the caller on first access, so controllers that do not read it cost nothing);
- ``compensation``: ``none`` | ``fixed`` | ``computation`` | ``full``;
- ``compute_delay``: the compute-delay spec string of the run (the simulator samples t_c,
  controllers learn it through ``observe_compute_time``; Plan A and Plan B read the spec
  only to give a ``measured`` one a wall-clock cycle budget, ``cycle_budget``);
- ``actuation_delay``: t_a (s) the controller assumes (with ``auto`` in
  :func:`make_controller`: the estimator's prior, updated online);
- ``config``: Mapping of controller-specific settings (the scenario's ``controller_config``),
  flat: :func:`make_controller` merges the nested sections (:data:`SECTIONS`) first.

:func:`make_controller` also takes ``actuation_delay="auto"`` and / or
``steering_lag="auto"`` (the steering lag K_delta otherwise comes from ``identified``): the
controller then estimates them online (:mod:`dartmpc.actuation`) with the estimator
``actuation_estimator`` describes (``{method: lag-fit, ...parameters}``; its prior: t_a
:data:`~dartmpc.actuation.estimators.PRIOR_T_A_S` unless given, K_delta the identified one,
the spec sheet's steering rate limit, the low-level ``tick``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from dartmpc.control.base import Controller
from dartmpc.control.modes import COMPENSATION_MODES
from dartmpc.errors import ConfigError

Factory = Callable[..., Controller]

#: Nested sections of a controller's settings (a scenario's ``controller_config``): the
#: settings class whose fields a section holds and the controllers that read it. ``mpc`` and
#: ``guard`` are merged into the flat settings the factory reads (their keys may also be given
#: at the top level; one key both ways is an error); ``obstacles`` is read nested by
#: Plan A's obstacle layer (or ``false``: ignore opponents).
SECTIONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "mpc": ("dartmpc.control.qp.tube_mpc:MPCConfig", ("plan-a",)),
    "guard": ("dartmpc.control.learned.guard:GuardConfig", ("plan-b",)),
    "obstacles": ("dartmpc.control.traffic.obstacles:ObstacleConfig", ("plan-a",)),
}
_MERGED = ("mpc", "guard")


def section_fields(section: str) -> set[str]:
    """Field names of the settings class of ``section`` (a key of :data:`SECTIONS`)."""
    import dataclasses
    import importlib

    module, cls = SECTIONS[section][0].split(":")
    return {f.name for f in dataclasses.fields(getattr(importlib.import_module(module), cls))}


def check_sections(config: Mapping[str, Any]) -> None:
    """The nested sections of ``config``, whatever the controller: each a mapping
    (``obstacles`` may be ``false``) of fields of its settings class. Raises
    :class:`ConfigError` naming the section and the unknown key."""
    for section in SECTIONS:
        if section not in config:
            continue
        inner = config[section]
        if section == "obstacles" and inner is False:
            continue
        if not isinstance(inner, Mapping):
            raise ConfigError(f"controller setting '{section}' must be a mapping, got {inner!r}")
        known = section_fields(section)
        for key in inner:
            if key not in known:
                raise ConfigError(f"unknown {section} setting '{key}' "
                                  f"(known: {', '.join(sorted(known))})")


def controller_settings(name: str, config: Mapping[str, Any] | None) -> dict[str, Any]:
    """The flat settings the factory of controller ``name`` reads: ``config`` with its
    ``mpc`` / ``guard`` sections merged into the top level (``obstacles`` stays nested).
    Raises :class:`ConfigError` for an unknown section key, a section ``name`` does not
    read, or a key given both at the top level and in a section."""
    cfg = dict(config or {})
    check_sections(cfg)
    for section, (_, readers) in SECTIONS.items():
        if section in cfg and name not in readers:
            raise ConfigError(f"{name} has no '{section}' settings "
                              f"(a section of {', '.join(readers)})")
    for section in _MERGED:
        if section in cfg:
            inner = dict(cfg.pop(section))
            twice = sorted(set(inner) & set(cfg))
            if twice:
                raise ConfigError(f"{name} setting(s) {twice} given both at the top level and "
                                  f"under '{section}'")
            cfg.update(inner)
    return cfg


def _pure_pursuit(*, reference, racing_line, vehicle, config, **_: Any) -> Controller:
    from dartmpc.control.controllers.pure_pursuit import PurePursuit, PurePursuitConfig
    from dartmpc.planning.velocity import line_speed_profile

    cfg = PurePursuitConfig.from_mapping(config)
    speed_at = racing_line.speed_at
    if cfg.grip < 1.0 or cfg.brake_max < 1.0:
        speed_at = line_speed_profile(racing_line, vehicle, grip=cfg.grip,
                                      brake=max(cfg.brake_max, 1e-3))
    return PurePursuit(reference, speed_at, vehicle, cfg)


def _plan_a(**kw: Any) -> Controller:
    from dartmpc.control.controllers.plan_a import make_plan_a

    return make_plan_a(**kw)


CONTROLLERS: dict[str, Factory] = {
    "pure-pursuit": _pure_pursuit,
    "plan-a": _plan_a,
    "le-only": lambda **kw: __import__("dartmpc.control.controllers.plan_b", fromlist=["_"]).make_le_only(**kw),
    "plan-b": lambda **kw: __import__("dartmpc.control.controllers.plan_b", fromlist=["_"]).make_plan_b(**kw),
}
"""name -> factory(**kwargs) -> Controller; factories import their modules lazily."""

def _settings_plan_a(settings: Mapping[str, Any], compute_delay: str | None) -> None:
    from dartmpc.control.controllers.plan_a import plan_a_settings

    plan_a_settings(settings, compute_delay)


def _settings_plan_b(settings: Mapping[str, Any], compute_delay: str | None) -> None:
    from dartmpc.control.controllers.plan_b import plan_b_settings

    plan_b_settings(settings, compute_delay)


def _settings_le_only(settings: Mapping[str, Any], compute_delay: str | None) -> None:
    from dartmpc.control.controllers.plan_b import le_only_settings

    le_only_settings(settings)


def _settings_pure_pursuit(settings: Mapping[str, Any], compute_delay: str | None) -> None:
    from dartmpc.control.controllers.pure_pursuit import PurePursuitConfig

    PurePursuitConfig.from_mapping(settings)


SETTINGS_CHECKS: dict[str, Callable[[Mapping[str, Any], str | None], None]] = {
    "pure-pursuit": _settings_pure_pursuit,
    "plan-a": _settings_plan_a,
    "le-only": _settings_le_only,
    "plan-b": _settings_plan_b,
}
"""name -> check(flat settings, compute-delay spec): the factory's own parsing of its
settings, without the track, the racing line or the calibration (a new controller adds one
line here too)."""


def check_settings(name: str, config: Mapping[str, Any] | None,
                   compute_delay: str | None = None) -> None:
    """Validate the settings ``config`` (a scenario's ``controller_config``) of controller
    ``name`` the way its factory will, before any expensive work (track, racing line,
    calibration): the run, a campaign's every cell. Raises :class:`ConfigError` for an
    unknown controller, an unknown or bad setting (e.g. a Plan A setting given to Plan B)."""
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r} (known: {', '.join(controller_names())})")
    SETTINGS_CHECKS[name](controller_settings(name, config), compute_delay)


DELAY_UNAWARE = frozenset({"pure-pursuit", "le-only"})
"""Controllers that ignore ``compensation`` (the caller logs that)."""


def controller_names() -> list[str]:
    """Registered controller names, sorted."""
    return sorted(CONTROLLERS)


def make_controller(
    name: str,
    *,
    reference,
    racing_line,
    vehicle,
    identified: Mapping,
    compensation: str,
    compute_delay: str,
    actuation_delay: float | str,
    config: Mapping | None = None,
    steering_lag: str | None = None,
    actuation_estimator: Mapping | None = None,
    tick: float = 0.01,
) -> Controller:
    """Build the controller ``name`` (see the module docstring for the arguments).

    Raises:
        ConfigError: unknown controller or compensation mode (the message lists the known),
        a bad ``auto`` value or estimator setting.
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r} (known: {', '.join(controller_names())})")
    if compensation not in COMPENSATION_MODES:
        raise ConfigError(
            f"unknown compensation {compensation!r} (known: {', '.join(COMPENSATION_MODES)})"
        )
    settings = controller_settings(name, config)
    auto_t_a, auto_K = actuation_delay == "auto", steering_lag == "auto"
    if steering_lag not in (None, "auto"):
        raise ConfigError(f"steering_lag must be 'auto' or None, got {steering_lag!r}")

    def new_estimator(prior_t_a: float | None, at_start: bool = False) -> Any:
        from dartmpc.actuation import make_actuation_estimator

        spec = dict(actuation_estimator or {})
        method = spec.pop("method", "lag-fit")
        if at_start and method == "lag-fit":
            # estimating from the run's first tick on: the actuator at rest before it (the
            # estimator takes it on the angle path only)
            spec.setdefault("rest_start", True)
        spec.setdefault("prior_K_delta", float(identified["K_delta"]))
        spec.setdefault("rate_max", float(vehicle.delta_rate_max))
        spec.setdefault("vehicle", vehicle)
        spec.setdefault("tick", float(tick))
        if prior_t_a is not None:
            spec.setdefault("prior_t_a", prior_t_a)
        return make_actuation_estimator(method, **spec)

    est = None
    if auto_t_a or auto_K:
        est = new_estimator(None if auto_t_a else float(actuation_delay), at_start=True)
        actuation_delay = est.estimate.t_a
    ctrl = CONTROLLERS[name](
        reference=reference,
        racing_line=racing_line,
        vehicle=vehicle,
        identified=identified,
        compensation=compensation,
        compute_delay=compute_delay,
        actuation_delay=float(actuation_delay),
        config=settings,
    )
    actuation = getattr(ctrl, "actuation", None)   # a delay-aware controller's ActuationTracker
    if actuation is not None:
        actuation.set_actuator(float(vehicle.delta_rate_max), float(vehicle.wheelbase))
        if est is not None:
            actuation.use_estimator(est, t_a=auto_t_a, K_delta=auto_K)
        elif compensation == "full":   # a told actuator, checked on the measured angle
            told = float(actuation_delay)
            actuation.watch(lambda: new_estimator(told))
    return ctrl
