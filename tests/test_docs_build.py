"""The docs build: the API reference generated from the docstrings (scripts/build_docs.py,
pdoc) and the hand-written pages that point into it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from conftest import load_repo_script

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

pytest.importorskip("pdoc", reason="the docs extra (pdoc) is not installed")


def _build_docs():
    return load_repo_script("scripts/build_docs.py")


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    out = tmp_path_factory.mktemp("api")
    pages = _build_docs().build(out)
    return out, pages


def test_every_module_gets_a_page_with_its_docstring(api):
    out, pages = api
    assert (out / "index.html").is_file()
    from dartmpc.control import base

    page = (out / "dartmpc" / "control" / "base.html").read_text()
    assert base.__doc__.splitlines()[0] in page
    assert "cycle_period" in page                        # a protocol member, documented
    for room in ("model/dynamics", "tube/robust", "qp/tube_mpc", "traffic/obstacles",
                 "learned/guard", "controllers/plan_a", "controllers/plan_b"):
        assert (out / "dartmpc" / "control" / f"{room}.html").is_file(), room
    assert len(pages) > 80


def test_the_modules_the_docs_name_exist(api):
    """Every ``dartmpc.x.y`` named in docs/*.md is a module (or a member of one) with a page:
    the hand-written pages cannot drift from the code's layout unnoticed."""
    out, _ = api
    missing = []
    for md in sorted(DOCS.glob("*.md")):
        for name in sorted(set(re.findall(r"`(dartmpc(?:\.\w+)+)", md.read_text()))):
            parts = name.split(".")
            while parts and not (out.joinpath(*parts[:-1], parts[-1] + ".html").is_file()):
                parts = parts[:-1]      # a member: strip to its module
            if len(parts) < 2 and name != "dartmpc":
                missing.append(f"{md.name}: {name}")
    assert not missing, missing


def test_code_links_to_tuning_sections_exist():
    """A docstring or comment that says ``docs/tuning.md, "Section"`` names a real section."""
    sections = set(re.findall(r"^## (.+)$", (DOCS / "tuning.md").read_text(), re.MULTILINE))
    cited = set()
    for path in (ROOT / "src").rglob("*.py"):
        cited |= set(re.findall(r'docs/tuning\.md(?:``)?, "([^"]+)"', path.read_text()))
    assert cited, "no code cites docs/tuning.md"
    assert cited <= sections, cited - sections
