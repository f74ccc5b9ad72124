"""A short Plan A run with an obstacle, written once for the figure and animation tests."""

from __future__ import annotations

import pytest

SHORT_PLAN_A = """
track: dart-short
controller: plan-a
compensation: full
compute_delay: normal:0.04,0.01
actuation_delay: 0.02
t_max: 3.0
start: {s: 120.0, e: null, v: 15.0}
controller_config: {speed_scale: 0.6, tube: false}
opponents:
  - {name: cone, kind: obstacle, s: 150.0, e: 3.0, length: 1.0, width: 1.0}
"""


@pytest.fixture(scope="session")
def short_run(tmp_path_factory):
    """Folder of a 3 s Plan A run past a cone (``run --out``)."""
    from dartmpc.sim.run import run_scenario

    root = tmp_path_factory.mktemp("short-run")
    yaml = root / "short.yaml"
    yaml.write_text(SHORT_PLAN_A)
    run_scenario(yaml, {"seed": 0}, out_dir=root / "run", progress=False)
    return root / "run"
