"""The README's actuation blocks: told the truth vs the preset vs estimating t_a and K_δ online
(the assumed-* sweeps: the steering angle measured exactly, with noise, not at all), and a
delay that steps mid-lap (``examples/actuation_step.yaml``).
(Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

SWEEPS = ("examples/assumed_delay_sweep.yaml", "examples/assumed_lag_sweep.yaml")
#: Sweeps with other steering sensing: a noisy angle sensor, none (the yaw-rate path).
SENSING_SWEEPS = ("examples/assumed_noise_sweep.yaml", "examples/assumed_yaw_sweep.yaml")
STEP = "examples/actuation_step.yaml"
#: The runs whose estimate-and-bound plots the block shows: (sensing, true t_a s, seed).
FIGURES = (("angle", 0.15, 0), ("yaw rate only", 0.15, 0))
ROW_KEYS = ("actuation_delay", "steering_lag", "assumed_actuation_delay", "assumed_steering_lag",
            "seed", "status", "error", "finished", "off_track", "clean", "stop_reason", "lap_time_s",
            "boundary_violations", "t_a_abs_error_ms", "K_delta_rel_error", "bound_coverage",
            "used_coverage", "valid_fraction", "t_a_used_median_s")


def _arm(r: dict[str, Any]) -> str:
    a, k = r.get("assumed_actuation_delay"), r.get("assumed_steering_lag")
    if a is None and k is None:
        return "truth"
    if a == "auto" or k == "auto":
        return "auto"
    return "preset"


def _sensing(ctx, config: str) -> str:
    """How the sweep's scenario senses the steering: ``angle`` (exact), ``angle, N mrad
    noise`` or ``yaw rate only``."""
    from dartmpc.experiments.campaign import CampaignConfig
    from dartmpc.sim.scenario import load_scenario

    cfg = CampaignConfig.load(ctx.root / config)
    sc = load_scenario(cfg._resolve_track(cfg.scenario))
    if not sc.steering_measured:
        return "yaw rate only"
    noise = (sc.measurement_noise or (0.0,) * 7)[6]
    return f"angle, {noise * 1e3:g} mrad noise" if noise else "angle"


def run_sweep(ctx) -> dict[str, Any]:
    import shutil

    from dartmpc.experiments.campaign import CampaignConfig
    from dartmpc.vehicle import RACE_CAR

    rows, figures = [], []
    gallery = ctx.root / "docs" / "gallery"
    for cfg in SWEEPS + SENSING_SWEEPS:
        sensing = _sensing(ctx, cfg)
        name = CampaignConfig.load(ctx.root / cfg).name
        for r in ctx.sweep(cfg):
            rows.append({k: r.get(k) for k in ROW_KEYS} | {"sensing": sensing})
            want = (sensing, r.get("actuation_delay"), r.get("seed"))
            if _arm(r) == "auto" and r.get("steering_lag") is None and want in FIGURES:
                src = ctx.root / "out" / f"sweep-{name}" / "runs" / str(r["run_id"])
                if (src / "actuation.png").is_file():
                    dst = f"actuation-{sensing.split()[0]}-{want[1]:g}.png"
                    gallery.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(src / "actuation.png", gallery / dst)
                    alt = (f"auto, {sensing}, true t_a {want[1]:g} s, seed {want[2]}: "
                           "estimate and bound vs the truth")
                    figures.append([dst, alt])
    return {"default_K_delta": float(RACE_CAR.K_delta), "rows": rows, "figures": figures}


#: The prior range of ``auto`` (dartmpc.actuation.estimators): a truth outside it is not
#: promised a clean lap.
def _in_prior(ta: float, lag: float) -> bool:
    from dartmpc.actuation.estimators import K_DELTA_RANGE, T_A_RANGE_S

    return (T_A_RANGE_S[0] <= ta < T_A_RANGE_S[1]
            and K_DELTA_RANGE[0] < lag < K_DELTA_RANGE[1])


def _med(xs: list[float | None]) -> float | None:
    v = sorted(x for x in xs if x is not None)
    if not v:
        return None
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def _cell(runs: list[dict[str, Any]]) -> str:
    """Clean seeds / seeds, the lap times of the clean ones (median, range), else what went
    wrong."""
    if not runs:
        return "—"
    errors = [r for r in runs if r.get("status") != "ok"]
    if errors:
        return f"error ({errors[0].get('error')})"
    clean = [r for r in runs if r["clean"]]
    head = f"{len(clean)}/{len(runs)} clean"
    if clean:
        laps = [r["lap_time_s"] for r in clean]
        lo, hi = f"{min(laps):.2f}", f"{max(laps):.2f}"
        head += f", {lo} s" if lo == hi else f", {lo}-{hi} s"
    bad = [r for r in runs if not r["clean"]]
    if bad:
        fin = sum(1 for r in bad if r["finished"])
        viol = sum(int(r["boundary_violations"] or 0) for r in bad)
        head += f"; {len(bad) - fin} not finished, {viol} viol."
    return head


Case = tuple[str, float, float]   # (sensing, true t_a s, true K_delta 1/s)


def _cases(data: dict[str, Any]) -> dict[Case, dict[str, list[dict[str, Any]]]]:
    k_default = data["default_K_delta"]
    cases: dict[Case, dict[str, list[dict[str, Any]]]] = {}
    for r in data["rows"]:
        lag = r["steering_lag"] if r["steering_lag"] is not None else k_default
        key = (r.get("sensing") or "angle", r["actuation_delay"], lag)
        cases.setdefault(key, {}).setdefault(_arm(r), []).append(r)
    return cases


def _all_clean(runs: list[dict[str, Any]] | None) -> bool:
    return bool(runs) and all(r.get("status") == "ok" and r["clean"] for r in runs)


def render_sweep(data: dict[str, Any]) -> str:
    k_default = data["default_K_delta"]
    cases = _cases(data)
    rows = []
    order = sorted(cases.items(), key=lambda kv: (kv[0][0] != "angle", kv[0][0],
                                                  kv[0][2] != k_default, kv[0][2], kv[0][1]))
    seeds = sorted({r.get("seed") for r in data["rows"] if r.get("seed") is not None})
    for (sensing, ta, lag), arms in order:
        auto = arms.get("auto") or []
        err = _med([r.get("t_a_abs_error_ms") for r in auto])
        kerr = _med([r.get("K_delta_rel_error") for r in auto])
        cov = [r.get("bound_coverage") for r in auto if r.get("bound_coverage") is not None]
        rows.append([sensing, f"{ta:g}", f"{lag:g}", _cell(arms.get("truth") or []),
                     _cell(arms.get("preset") or []), _cell(auto), fmt(err, "{:.1f}"),
                     fmt(None if kerr is None else 100 * kerr, "{:.2f}"),
                     fmt(min(cov) if cov else None, "{:.3f}")])
    table = md_table(["steering sensed", "true t_a (s)", "true K_δ (1/s)", "told the truth",
                      "preset", "auto (estimated online)", "auto: t_a error median (ms)",
                      "auto: K_δ error median (%)",
                      "auto: bound covers the truth (worst seed)"], rows)
    lines = [(f"Seeds {', '.join(str(s) for s in seeds)}; a cell counts the clean seeds, lap "
              "times over the clean ones; — : not run.")]
    # where each arm first fails along t_a (at the default K_delta) and along K_delta, with
    # the steering angle measured exactly
    angle = {(ta, lag): a for (sensing, ta, lag), a in cases.items() if sensing == "angle"}
    for arm, name in (("truth", "told the truth"), ("preset", "preset"), ("auto", "auto")):
        along = sorted((ta, runs) for (ta, lag), a in angle.items() if lag == k_default
                       for runs in [a.get(arm)] if runs)
        first = next((ta for ta, runs in along if not _all_clean(runs)), None)
        lags = sorted((lag, ta) for (ta, lag), a in angle.items() if lag != k_default
                      and not _all_clean(a.get(arm)))
        where = (f"first not clean at t_a = {first:g} s" if first is not None
                 else "clean at every t_a here")
        if lags:
            where += "; off the default K_δ not clean at " + ", ".join(
                f"(t_a {ta:g} s, K_δ {lag:g} 1/s)" for lag, ta in lags)
        lines.append(f"- **{name}** (angle measured): at K_δ = {k_default:g} 1/s {where}.")
    short = [c for c, a in cases.items()
             if a.get("auto") and _all_clean(a.get("truth")) and not _all_clean(a.get("auto"))]
    outside = [c for c in short if not _in_prior(c[1], c[2])]
    inside = [c for c in short if _in_prior(c[1], c[2])]

    def names(cs: list[Case]) -> str:
        return ", ".join(f"t_a {ta:g} s / K_δ {lag:g} 1/s ({sensing})"
                         for sensing, ta, lag in sorted(cs))

    if inside:
        lines.append("- **auto is not clean where told the truth is** (truth within its "
                     "prior range): " + names(inside) + ".")
    else:
        lines.append("- **auto is clean wherever told the truth is** (on every seed)"
                     + (", except outside its prior range: " + names(outside)
                        if outside else "") + ".")
    figures = data.get("figures") or []
    if figures:
        lines.append("")
        lines.append(md_table([alt for _, alt in figures],
                              [[f"![{alt}](docs/gallery/{name})" for name, alt in figures]])
                     .rstrip("\n"))
    return table + "\n" + "\n".join(lines) + "\n"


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
    rows = [["outcome", (f"{'clean' if data['clean'] else 'not clean'}, "
                         f"{fmt(data['lap_time_s'], '{:.2f}')} s, "
                         f"{data['boundary_violations']} violations")],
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
     "command": "; ".join(f"dartmpc sweep {c}" for c in SWEEPS + SENSING_SWEEPS),
     "run": run_sweep, "render": render_sweep, "expensive": True},
    {"key": "actuation-step", "title": "A delay that changes mid-lap, estimated online",
     "command": "dartmpc run examples/actuation_step.yaml --out out/step",
     "run": run_step, "render": render_step},
]
