"""A generated corpus of bad CLI inputs (the fuzz tier of ``tests/test_cli_fuzz.py``).

Each case is ``(case id, argv, files)``: ``files`` maps a file name to its bytes, written into
a fresh folder whose path replaces ``{d}`` in ``argv``. Every case carries at least one
invalid input, so a correct CLI refuses it in seconds (exit 2) before any long work; the
corpus is deterministic (no randomness: the product of value pools, thinned by a stride).
"""

from __future__ import annotations

import itertools
import math

LONG = "x" * 300
MARKUP = "[/]odd[bold]name"


def _ring(n: int, r: float, scale: float = 1.0, w: float = 5.0) -> bytes:
    rows = ["# x_m,y_m,w_tr_right_m,w_tr_left_m"]
    for i in range(n):
        t = 2 * math.pi * i / n
        rows.append(f"{scale * r * math.cos(t)},{scale * r * math.sin(t)},{w},{w}")
    return ("\n".join(rows) + "\n").encode()


def _bomb(levels: int = 9) -> bytes:
    text, prev = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n", "a"
    for c in "bcdefghijklmnop"[:levels]:
        text += f"{c}: &{c} [" + ", ".join([f"*{prev}"] * 9) + "]\n"
        prev = c
    return text.encode()


TRACKS: dict[str, bytes] = {
    "collinear.csv": ("# x_m,y_m,w_tr_right_m,w_tr_left_m\n"
                      + "".join(f"{5 * i},0,5,5\n" for i in range(20))).encode(),
    "tiny.csv": _ring(60, 1.0),
    "huge.csv": _ring(60, 1.0, scale=1e12),
    "wide.csv": _ring(60, 200.0, w=1e6),
    "nanrow.csv": _ring(30, 100.0).replace(b"\n100.0,", b"\nnan,", 1),
    "negwidth.csv": _ring(30, 100.0, w=-1.0),
    "three.csv": b"# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,5,5\n10,0,5,5\n0,10,5,5\n",
    "garbage.csv": b"hello world\nthis is not a track\n",
    "latin1.csv": b"# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,5,5\xe9\n",
    "empty.csv": b"",
    "bomb.yaml": _bomb(),
    "deep.yaml": b"points: " + b"[" * 500 + b"]" * 500 + b"\n",
    "notmap.yaml": b"- 1\n- 2\n",
    "badkeys.yaml": b"points: [[0, 0], [1, 0], [1, 1], [0, 1]]\nwidth_left: 1\nwidth_right: 1\nfoo: 3\n",
    "strwidth.yaml": (b"points: [[0, 0], [100, 0], [100, 100], [0, 100]]\nwidth_left: x\n"
                      b"width_right: 1\n"),
}
TRACKS["repeat.csv"] = (
    "# x_m,y_m,w_tr_right_m,w_tr_left_m\n"
    + "".join(f"{200 * math.sin(t)},{100 * math.sin(2 * t)},5,5\n"
              for t in [2 * math.pi * i / 80 for i in range(80)])
).encode()

SCENARIOS: dict[str, bytes] = {
    "n_abc.yaml": b"controller: plan-a\ncontroller_config: {N: abc}\n",
    "n_big.yaml": b"controller: plan-a\ncontroller_config: {N: 100000}\n",
    "lane_x.yaml": b"controller: plan-a\ncontroller_config: {lane_margin: x}\n",
    "lane_list.yaml": b"controller: plan-a\ncontroller_config: {lane_margin: [1, 2]}\n",
    "q_short.yaml": b"controller: plan-a\ncontroller_config: {Q: [1, 2]}\n",
    "tube_str.yaml": b"controller: plan-a\ncontroller_config: {tube: maybe}\n",
    "offset_str.yaml": b"controller: plan-a\ncontroller_config: {e1_offset: left}\n",
    "pp_key.yaml": b"controller: pure-pursuit\ncontroller_config: {nope: 1}\n",
    "pp_type.yaml": b"controller: pure-pursuit\ncontroller_config: {kp: abc}\n",
    "pb_type.yaml": b"controller: plan-b\ncontroller_config: {eps: abc}\n",
    "obs_type.yaml": b"controller: plan-a\ncontroller_config: {obstacles: {margin_s: abc}}\n",
    "dt_tiny.yaml": b"plant_dt: 1.0e-7\n",
    "dt_nan.yaml": b"plant_dt: .nan\n",
    "hz_big.yaml": b"low_level_hz: 1.0e9\n",
    "tmax_inf.yaml": b"t_max: .inf\n",
    "tmax_neg.yaml": b"t_max: -5\n",
    "laps_big.yaml": b"laps: 100000000\n",
    "seed_neg.yaml": b"seed: -3\n",
    "seed_str.yaml": b"seed: abc\n",
    "ta_big.yaml": b"actuation_delay: 1.0e9\n",
    "noise_len.yaml": b"measurement_noise: [1, 2]\n",
    "noise_big.yaml": b"measurement_noise: [1e9, 0, 0, 0, 0, 0, 0]\n",
    "pnoise_key.yaml": b"process_noise: {zz: 1}\n",
    "start_off.yaml": b"track: dart-short\nstart: {s: 10, e: 50}\n",
    "start_v.yaml": b"start: {s: 0, v: 1.0e9}\n",
    "opp_off.yaml": b"track: dart-short\nopponents: [{name: a, s: 10, e: -40}]\n",
    "opp_dup.yaml": b"opponents: [{name: a, s: 10}, {name: a, s: 20}]\n",
    "opp_nos.yaml": b"opponents: [{name: a}]\n",
    "opp_kind.yaml": b"opponents: [{name: a, s: 10, kind: ufo}]\n",
    "unknown.yaml": b"controler: plan-a\n",
    "notmap.yaml": b"[1, 2, 3]\n",
    "bomb.yaml": _bomb(),
    "deep.yaml": b"name: " + b"[" * 500 + b"]" * 500 + b"\n",
    "latin1.yaml": b"name: caf\xe9\n",
    "syntax.yaml": b"name: [unclosed\n",
    "tabs.yaml": b"name:\t\x00x\n",
    "badtrack.yaml": b"track: nowhere.csv\n",
    "delay_bad.yaml": b"compute_delay: const:nan\n",
}

CAMPAIGNS: dict[str, bytes] = {
    "nan_delay.yaml": b"tracks: [dart-short]\nactuation_delays: [.nan]\n",
    "neg_seed.yaml": b"tracks: [dart-short]\nseeds: [-1]\n",
    "neg_tmax.yaml": b"tracks: [dart-short]\nt_max: -1\n",
    "bad_ctrl.yaml": b"controllers: [plan-z]\n",
    "bad_track.yaml": b"tracks: [no-such-track]\n",
    "bad_scen.yaml": b"scenario: no-such-scenario\n",
    "bad_mode.yaml": b"compensations: [most]\n",
    "bad_delay.yaml": b"compute_delays: [const:-1]\n",
    "huge.yaml": ("tracks: [dart-short]\nseeds: [" + ", ".join(map(str, range(1000)))
                  + "]\nactuation_delays: [0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, "
                  "0.09]\ncompute_delays: [paper, const:0, const:0.01, const:0.02, const:0.05, "
                  "const:0.1, const:0.2, const:0.3, const:0.4, const:0.5]\n"
                  "compensations: [none, fixed, computation, full]\n").encode(),
    "bomb.yaml": _bomb(),
    "deep.yaml": b"name: " + b"[" * 500 + b"]" * 500 + b"\n",
    "latin1.yaml": b"name: caf\xe9\n",
    "notmap.yaml": b"- 1\n",
    "empty.yaml": b"",
    "unknown.yaml": b"trakcs: [dart-gp]\n",
    "laps_str.yaml": b"laps: many\n",
    "empty_list.yaml": b"seeds: []\n",
}

TRACES: dict[str, bytes] = {
    "nan.txt": b"0.05\nnan\n0.06\n",
    "neg.txt": b"0.05\n-1\n0.06\n",
    "words.txt": b"fast\nslow\n",
    "empty.txt": b"",
    "latin1.txt": b"0.05\n0.0\xe96\n",
    "ok.txt": b"0.05\n0.06\n0.07\n0.05\n0.08\n0.06\n",
}


def _out_values() -> list[str]:
    return ["{d}/afile", "{d}/afile/sub", "{d}/" + LONG, "{d}/" + "y/" * 2100 + "z",
            "{d}/" + MARKUP]


def _cases() -> list[tuple[str, list[str], dict[str, bytes]]]:
    files = {f"t_{k}": v for k, v in TRACKS.items()} | {f"s_{k}": v for k, v in SCENARIOS.items()}
    files |= {f"c_{k}": v for k, v in CAMPAIGNS.items()} | {f"r_{k}": v for k, v in TRACES.items()}
    files["afile"] = b"not a folder\n"
    files[MARKUP + ".yaml"] = b"controler: x\n"
    out: list[tuple[str, list[str], dict[str, bytes]]] = []

    def add(argv: list[str]) -> None:
        out.append((f"{len(out):03d}-{argv[0]}", argv, files))

    # run: every scenario file, alone and with --json
    for name in SCENARIOS:
        add(["run", "{d}/s_" + name])
        add(["run", "{d}/s_" + name, "--json"])
    add(["run", "{d}/" + MARKUP + ".yaml"])
    add(["run", MARKUP])
    # run lap with one bad option (the rest valid or absent), times a few extra valid options
    bad_opts = {
        "--track": ["no-such", "", MARKUP] + ["{d}/t_" + k for k in TRACKS],
        "--controller": ["plan-z", "", MARKUP],
        "--compensation": ["most", "FULL", ""],
        "--compute-delay": ["const:nan", "const:-1", "const:1e308", "normal:1", "normal:a,b",
                            "trace:{d}/nope.txt", "measured*0", "measured*1e9", "",
                            "[red]x", "trace:{d}/r_nan.txt", "trace:{d}/r_empty.txt"],
        "--actuation-delay": ["nan", "inf", "-1", "1e9", "abc"],
        "--seed": ["-1", "abc", "1e40", "99999999999999999999999"],
        "--laps": ["0", "-1", "1000000", "abc"],
        "--out": _out_values(),
        "--vehicle": ["bogus", "{d}/s_bomb.yaml", "{d}/s_latin1.yaml", "{d}/s_notmap.yaml"],
        "--plant": ["bogus", "commonroad-zz", ""],
        "--calibration": ["{d}/nope.yaml", "{d}/s_bomb.yaml", "{d}/s_deep.yaml"],
    }
    extras = [[], ["--json"], ["--controller", "plan-a"], ["--compensation", "none", "--json"]]
    for (opt, values), extra in itertools.product(bad_opts.items(), extras):
        for v in values:
            if opt == "--controller" and "--controller" in extra:
                continue
            add(["run", "lap", opt, v, *extra])
    # raceline
    for name in TRACKS:
        add(["raceline", "{d}/t_" + name, "--json"])
    for opt, values in {"--w-veh": ["nan", "-1", "inf", "1e9"],
                        "--margin": ["nan", "-0.5", "1e300"],
                        "--out": _out_values() + ["{d}/line.bmp"],
                        "--plot": _out_values() + ["{d}/line.bmp", "{d}/line"]}.items():
        for v in values:
            add(["raceline", "dart-short", opt, v])
            add(["raceline", "dart-short", opt, v, "--json"])
    # delay-bound
    for name in TRACES:
        if name != "ok.txt":
            add(["delay-bound", "{d}/r_" + name, "--json"])
    for opt, values in {"--method": ["bogus", "", MARKUP], "--beta": ["nan", "-1", "inf"],
                        "--column": ["99", "abc", "-1"],
                        "--plot": _out_values() + ["{d}/b.bmp"]}.items():
        for v in values:
            add(["delay-bound", "{d}/r_ok.txt", opt, v, "--json"])
    add(["delay-bound", "{d}/nope.txt"])
    # sweep
    for name in CAMPAIGNS:
        add(["sweep", "{d}/c_" + name, "--workers", "1", "--out", "{d}/sw"])
        add(["sweep", "{d}/c_" + name, "--json", "--out", "{d}/sw"])
    for opt, values in {"--workers": ["0", "-1", "abc"], "--executor": ["bogus", "dask:"],
                        "--out": _out_values()}.items():
        for v in values:
            add(["sweep", "{d}/c_bad_ctrl.yaml", opt, v])
    # identification, experiment, training: bad names and paths only
    for cmd in ("identify-steering", "identify-pedal"):
        add([cmd, "--vehicle", "bogus"])
        add([cmd, "--vehicle", MARKUP, "--json"])
        for v in _out_values()[:3] + ["{d}/p.bmp"]:
            add([cmd, "--plot", v])
    add(["experiment", "bogus"])
    add(["experiment", "paper", "--only", "bogus"])
    add(["experiment", "paper", "--out", "{d}/afile", "--json"])
    add(["train-policy", "--out", "{d}/p.txt"])
    add(["train-policy", "--out", "{d}/afile/p.onnx"])
    add(["train-policy", "--expert", "bogus", "--out", "{d}/p.onnx", "--rounds", "-1"])
    add(["tracks", "--json"])
    add(["nonexistent-command"])
    return out


#: The whole corpus (>= 300 cases).
CASES = _cases()
