"""Fuzz tier: the generated corpus of bad inputs (``tests/fuzz_corpus.py``) in real processes.

Every case must end within :data:`TIME_LIMIT_S` with exit code 0 or 2, no Python traceback,
and with ``--json`` and exit 0 exactly one JSON object on stdout; exit 2 ends stderr with one
``error:`` line (typer's own usage errors excepted). The whole corpus is in the slow tier, a
fixed sample in the quick tier.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fuzz_corpus import CASES

TIME_LIMIT_S = 90.0
"""A case that runs longer hangs (the slowest legitimate refusal takes a few seconds)."""

#: The quick-tier sample: every 40th case plus the first that used to hang (an alias bomb, a
#: grid of 400 000 runs) or crash the error printer (markup in a file name).
QUICK = sorted({c[0] for c in CASES[::40]} | {
    next(c[0] for c in CASES if k in " ".join(c[1])) for k in ("bomb", "[/]", "c_huge")
})


def _src() -> str:
    return str(Path(__file__).resolve().parents[1] / "src")


def run_case(case: tuple[str, list[str], dict[str, bytes]], folder: Path) -> str | None:
    """Run one case in ``folder``; return a description of what is wrong, or None."""
    cid, argv, files = case
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    args = [a.replace("{d}", str(folder)) for a in argv]
    env = dict(os.environ, PYTHONPATH=_src() + os.pathsep + os.environ.get("PYTHONPATH", ""))
    code = "import sys; from dartmpc.cli import main; sys.argv = ['dartmpc'] + sys.argv[1:]; main()"
    try:
        res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True,
                             text=True, timeout=TIME_LIMIT_S, cwd=folder, env=env, check=False)
    except subprocess.TimeoutExpired:
        return f"{cid}: hangs (> {TIME_LIMIT_S:.0f} s): {args}"
    if "Traceback" in res.stderr:
        return f"{cid}: traceback: {args}\n{res.stderr[-1500:]}"
    if res.returncode not in (0, 2):
        return f"{cid}: exit code {res.returncode}: {args}\n{res.stderr[-500:]}"
    if res.returncode == 0 and "--json" in args:
        try:
            json.loads(res.stdout)
        except json.JSONDecodeError:
            return f"{cid}: --json stdout is not one JSON object: {res.stdout[:200]!r}"
    if res.returncode == 2 and res.stdout.strip() and "--json" in args:
        return f"{cid}: an error printed on stdout: {res.stdout[:200]!r}"
    lines = res.stderr.strip().splitlines()
    usage = any("Usage:" in ln for ln in lines)
    if res.returncode == 2 and not usage and not (lines and lines[-1].startswith("error: ")):
        return f"{cid}: exit 2 without a one-line error: {lines[-3:]}"
    return None


def test_the_corpus_is_large_and_every_case_is_distinct():
    assert len(CASES) >= 300
    assert len({tuple(c[1]) for c in CASES}) == len(CASES)


@pytest.mark.parametrize("cid", QUICK)
def test_quick_sample_of_bad_inputs(cid, tmp_path):
    case = next(c for c in CASES if c[0] == cid)
    problem = run_case(case, tmp_path)
    assert problem is None, problem


@pytest.mark.slow
def test_whole_corpus_of_bad_inputs(tmp_path):
    with ThreadPoolExecutor(max_workers=2) as pool:
        problems = [p for p in pool.map(lambda c: run_case(c, tmp_path / c[0]), CASES) if p]
    assert not problems, f"{len(problems)} of {len(CASES)} cases fail:\n" + "\n".join(problems)
