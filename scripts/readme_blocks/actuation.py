"""The README's actuation blocks: told the truth vs the preset vs estimating t_a and K_δ online
(the two assumed-* sweeps), and a delay that steps mid-lap (``examples/actuation_step.yaml``).
(Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

SWEEPS = ("examples/assumed_delay_sweep.yaml", "examples/assumed_lag_sweep.yaml")
STEP = "examples/actuation_step.yaml"
ROW_KEYS = ("actuation_delay", "steering_lag", "assumed_actuation_delay", "assumed_steering_lag",
            "status", "error", "finished", "off_track", "clean", "stop_reason", "lap_time_s",
            "boundary_violations", "t_a_abs_error_ms", "K_delta_rel_error", "bound_coverage",
            "used_coverage", "valid_fraction", "t_a_used_median_s")


def _arm(r: dict[str, Any]) -> str:
    a, k = r.get("assumed_actuation_delay"), r.get("assumed_steering_lag")
    if a is None and k is None:
        return "truth"
    if a == "auto" or k == "auto":
        return "auto"
    return "preset"


def run_sweep(ctx) -> dict[str, Any]:
    from dartmpc.vehicle import RACE_CAR

    rows = []
    for cfg in SWEEPS:
        rows += [{k: r.get(k) for k in ROW_KEYS} for r in ctx.sweep(cfg)]
    return {"default_K_delta": float(RACE_CAR.K_delta), "rows": rows}


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "—"
    if r.get("status") != "ok":
        return f"error ({r.get('error')})"
    if r["clean"]:
        return f"clean, {r['lap_time_s']:.2f} s"
    head = "finished" if r["finished"] else ("off track" if r["off_track"] else "not finished")
    return f"{head}, {r['boundary_violations']} viol."


def render_sweep(data: dict[str, Any]) -> str:
    k_default = data["default_K_delta"]
    cases: dict[tuple[float, float], dict[str, dict[str, Any]]] = {}
    for r in data["rows"]:
        lag = r["steering_lag"] if r["steering_lag"] is not None else k_default
        cases.setdefault((r["actuation_delay"], lag), {})[_arm(r)] = r
    rows = []
    for (ta, lag), arms in sorted(cases.items(), key=lambda kv: (kv[0][1] != k_default, kv[0][1],
                                                                  kv[0][0])):
        auto = arms.get("auto") or {}
        rows.append([f"{ta:g}", f"{lag:g}", _cell(arms.get("truth")), _cell(arms.get("preset")),
                     _cell(arms.get("auto") or None),
                     fmt(auto.get("t_a_abs_error_ms"), "{:.1f}"),
                     fmt(None if auto.get("K_delta_rel_error") is None
                         else 100 * auto["K_delta_rel_error"], "{:.2f}"),
                     fmt(auto.get("bound_coverage"), "{:.3f}")])
    return md_table(["true t_a (s)", "true K_δ (1/s)", "told the truth", "preset",
                     "auto (estimated online)", "auto: t_a error median (ms)",
                     "auto: K_δ error median (%)", "auto: bound covers the truth"], rows)


def run_step(ctx) -> dict[str, Any]:
    from dartmpc.sim.run import run_scenario

    res = run_scenario(str(ctx.root / STEP), {}, out_dir=ctx.out / "actuation-step",
                       progress=False)
    act = res.get("actuation") or {}
    keep = ("first_valid_s", "valid_fraction", "t_a_abs_error_ms", "bound_coverage",
            "used_coverage", "bound_margin_ms", "t_a_used_max_s", "tracking")
    return {**{k: res.get(k) for k in ("finished", "clean", "lap_time_s",
                                      "boundary_violations", "stop_reason")},
            **{k: act.get(k) for k in keep}}


def _s(x: float | None, spec: str = "{:.2f} s") -> str:
    return "never" if x is None else spec.format(x)


def render_step(data: dict[str, Any]) -> str:
    rows = [["outcome", f"{'clean' if data['clean'] else 'not clean'}, "
             f"{fmt(data['lap_time_s'], '{:.2f}')} s, {data['boundary_violations']} violations"],
            ["first valid estimate", _s(data["first_valid_s"])]]
    for tr in data.get("tracking") or []:
        step = f"t_a {tr['from_s']:g} → {tr['to_s']:g} s at {tr['t_s']:.1f} s"
        rows.append([f"{step}: estimate within 10 ms of the truth after",
                     _s(tr["settle_s"])])
        rows.append([f"{step}: bound covers the truth after", _s(tr["bound_covers_s"])])
    rows.append(["bound covers the truth (share of the cycles from the first valid one)",
                 fmt(data["bound_coverage"], "{:.3f}")])
    rows.append(["t_a in use covers the truth (share of all cycles)",
                 fmt(data["used_coverage"], "{:.3f}")])
    rows.append(["largest t_a in use", _s(data["t_a_used_max_s"], "{:.3f} s")])
    return md_table(["`dartmpc run examples/actuation_step.yaml`", ""], rows)


BLOCKS = [
    {"key": "actuation-sweep",
     "title": "Told the truth vs the preset vs auto as t_a and K_δ vary (Plan A, full)",
     "command": "dartmpc sweep examples/assumed_delay_sweep.yaml; "
                "dartmpc sweep examples/assumed_lag_sweep.yaml",
     "run": run_sweep, "render": render_sweep, "expensive": True},
    {"key": "actuation-step", "title": "A delay that changes mid-lap, estimated online",
     "command": "dartmpc run examples/actuation_step.yaml --out out/step",
     "run": run_step, "render": render_step},
]
