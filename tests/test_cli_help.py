"""`--help` shows every option's default and the full choice lists (from the registries)."""

from __future__ import annotations

import re

import pytest

import dartmpc.cli as cli_mod
from dartmpc.control.registry import CONTROLLERS, DELAY_UNAWARE
from dartmpc.delay.estimators import METHODS
from dartmpc.sim.scenario import RUN_DEFAULTS, builtin_scenario_names
from dartmpc.vehicle.params import LAZY_PRESETS, PRESETS


def test_help_choice_lists_match_the_registries():
    assert sorted(cli_mod.SCENARIOS) == builtin_scenario_names()
    assert sorted(cli_mod.CONTROLLERS) == sorted(CONTROLLERS)
    assert set(cli_mod.DELAY_UNAWARE) == set(DELAY_UNAWARE)
    assert tuple(cli_mod.DELAY_BOUND_METHODS) == tuple(METHODS)
    assert sorted(cli_mod.VEHICLES) == sorted({*PRESETS, *LAZY_PRESETS})


def test_run_defaults_are_the_papers_for_every_builtin_scenario():
    from dartmpc.sim.scenario import load_scenario

    assert RUN_DEFAULTS["controller"] == "plan-a" and RUN_DEFAULTS["compensation"] == "full"
    assert RUN_DEFAULTS["compute_delay"] == "paper" and RUN_DEFAULTS["actuation_delay"] == 0.03
    for name in builtin_scenario_names():
        sc = load_scenario(name)
        assert {k: getattr(sc, k) for k in RUN_DEFAULTS} == RUN_DEFAULTS, name


@pytest.mark.parametrize("command", ["run", "delay-bound", "sweep", "experiment", "raceline",
                                     "identify-steering", "identify-pedal", "train-policy"])
def test_every_option_shows_its_default(cli, command):
    res = cli(command, "--help")
    assert res.code == 0, res.stderr
    text = re.sub(r"\s+", " ", re.sub(r"[│╭╮╰╯─]", " ", res.stdout + res.stderr))
    text = text[text.rindex(" Options "):]  # the options panel, not the description
    options = re.findall(r" (--[a-z][a-z-]*)", text)
    flags = {"--help", "--json", "--quick", "--no-quick"}
    assert options
    for opt in set(options) - flags:
        seg = text[text.index(" " + opt):]
        nxt = re.search(r" --[a-z]", seg[len(opt) + 2:])
        seg = seg[: len(opt) + 2 + (nxt.start() if nxt else len(seg))]
        assert "default:" in seg or "<bool>" in seg, f"{command} {opt}: {seg}"  # flags: off


def test_run_help_lists_choices_and_the_ignored_option_warnings(cli):
    text = re.sub(r"\s+", " ", re.sub(r"[│╭╮╰╯─]", " ", cli("run", "--help").stdout))
    for name in (*cli_mod.SCENARIOS, *cli_mod.CONTROLLERS, *cli_mod.COMPENSATIONS):
        assert name in text
    assert "..." not in text
    assert text.count("Ignored, with a warning") == 2
