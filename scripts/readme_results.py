"""Regenerate every number of README.md from one run of the current code.

    python scripts/readme_results.py              # run every block, write the results file,
                                                  # the README's result tables and the gallery
    python scripts/readme_results.py --only racing --only delay-bounds   # some blocks only
    python scripts/readme_results.py --check      # README == results file, made by this code,
                                                  # no number in the prose (no runs; exit 1)
    python scripts/readme_results.py --render     # re-render the stored data (no runs) into the
                                                  # results file and the README's tables
    python scripts/readme_results.py --list       # the registered blocks

Budget: about 15 minutes on 2 cores with all extras (the quick paper report dominates).
Outputs: ``docs/results/readme_results.json`` (machine-readable: per block its data, the
command that reproduces it, the rendered Markdown, and the provenance of the code and
install that made it), the README's tables between markers and ``docs/gallery/*.png``.
Runs go to ``out/readme/`` (gitignored); stored runs are reused only while their cache key
(code, install, inputs) matches, so a re-run after a code change recomputes everything.

Result blocks (how to hook in your numbers)
-------------------------------------------
A block is one table (or figure gallery) of the README. Blocks live in
``scripts/readme_blocks/*.py``: each module there defines ``BLOCKS``, a list of dicts

    {"key": "my-table",                       # the README marker name
     "title": "What it shows",
     "command": "dartmpc run ... --json",      # how a reader reproduces the numbers
     "run": run_fn,                            # run_fn(ctx) -> data (JSON-able)
     "render": render_fn}                      # render_fn(data) -> Markdown (pure)

``ctx`` (:class:`Context`) offers ``ctx.run_scenario(name, overrides)`` (a result dict),
``ctx.paper()`` (the quick paper report's stored rows per experiment, run once and shared),
``ctx.cli(*args)`` (a ``dartmpc ... --json`` call in a subprocess, its JSON),
``ctx.sweep(config)`` (a campaign's rows; reuses ``out/sweep-NAME`` runs of this code),
``ctx.shared_data`` (the real data folder), ``ctx.root`` (the repository) and ``ctx.out``
(a scratch folder under ``out/readme``). Helpers for rendering: :func:`md_table`, :func:`fmt`.
Then put the markers in README.md where the table goes:

    <!-- results:my-table -->
    <!-- /results:my-table -->

and run ``python scripts/readme_results.py --only my-table``. ``--check`` (and the quick test
``tests/test_readme_results.py``) verifies that every marker's content equals its block's
rendering of the stored data, so a number typed by hand into a table fails the tests.

Numbers belong in blocks; the README's prose quotes none. ``--check`` and the quick test scan
the README outside the markers (code spans, code blocks and link targets excepted) and flag
every number that is not in ``ALLOWED_PHRASES`` (settings, defaults, input limits, test
tolerances, versions: each allowed as the phrase it appears in, nowhere else). Sections still
being converted are listed in ``PENDING_SECTIONS`` (reported, not failed).

Provenance: every stored block records the fingerprint of the code and install that made it
(``dartmpc.provenance.fingerprint_id``); ``--check`` fails on a block made by other code or
another install (rerun it), the quick test does not (every commit would turn it red). A block
marked ``"expensive": True`` (a campaign) is not rerun by a plain run while its stored entry
has this code's fingerprint (the same code and install give the same numbers); ``--force``
reruns it anyway.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
# this checkout's package, also for the worker processes (not another installed copy)
sys.path.insert(0, str(ROOT / "src"))
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(ROOT / "src"), *filter(None, [os.environ.get("PYTHONPATH")])])
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results" / "readme_results.json"
BLOCK_DIR = Path(__file__).resolve().parent / "readme_blocks"
COMMAND = "python scripts/readme_results.py"
MARKER = re.compile(r"<!-- results:(?P<key>[\w.-]+) -->\n(?P<body>.*?)<!-- /results:(?P=key) -->",
                    re.DOTALL)


@dataclass(frozen=True)
class Block:
    """One README result block (see the module docstring)."""

    key: str
    title: str
    command: str
    run: Callable[[Context], Any]
    render: Callable[[Any], str]
    module: str = ""
    expensive: bool = False


def load_blocks(folder: Path = BLOCK_DIR) -> dict[str, Block]:
    """Every block of ``folder/*.py`` (``BLOCKS`` lists), by key, in file then list order."""
    blocks: dict[str, Block] = {}
    for path in sorted(folder.glob("*.py")):
        if path.name.startswith("_"):
            continue
        spec = importlib.util.spec_from_file_location(f"readme_blocks.{path.stem}", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod   # so a block's functions pickle (worker processes)
        spec.loader.exec_module(mod)
        for b in getattr(mod, "BLOCKS", []):
            if b["key"] in blocks:
                raise SystemExit(f"readme block {b['key']!r} defined twice ({path.name})")
            blocks[b["key"]] = Block(b["key"], b["title"], b["command"], b["run"], b["render"],
                                     path.name, bool(b.get("expensive", False)))
    return blocks


# --- rendering helpers ------------------------------------------------------------------------

def fmt(value: Any, spec: str = "{}") -> str:
    """A table cell: None as an em dash, booleans as yes / no, numbers by ``spec``."""
    from dartmpc.experiments.paper import format_cell

    return format_cell(value, spec)


def md_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table (cells already formatted)."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


# --- running ----------------------------------------------------------------------------------

@dataclass
class Context:
    """What a block's ``run`` gets (see the module docstring)."""

    root: Path = ROOT
    out: Path = ROOT / "out" / "readme"
    workers: int = 2
    _paper: dict[str, list[dict[str, Any]]] | None = field(default=None, repr=False)

    @property
    def shared_data(self) -> Path:
        env = os.environ.get("DARTMPC_SHARED_DATA")
        return Path(env) if env else self.root.parent / "shared" / "data"

    def run_scenario(self, scenario: str, overrides: dict[str, Any]) -> dict[str, Any]:
        """One closed-loop run (``dartmpc run SCENARIO`` with these options), its result."""
        from dartmpc.sim.run import run_scenario

        return run_scenario(scenario, overrides, progress=False)

    def cli(self, *args: str) -> dict[str, Any]:
        """``dartmpc ARGS --json`` in a subprocess of this interpreter; its JSON object."""
        cmd = [sys.executable, "-c", "from dartmpc.cli import main; main()", *args, "--json"]
        res = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=self.root)
        if res.returncode != 0:
            raise SystemExit(f"`dartmpc {' '.join(args)}` failed: {res.stderr.strip()[-500:]}")
        return json.loads(res.stdout)

    def sweep(self, config: str | Path, out: str | Path | None = None) -> list[dict[str, Any]]:
        """``dartmpc sweep CONFIG --out OUT`` (default ``out/sweep-NAME``, the CLI's folder):
        every run's row in grid order. Runs stored there by this code and install are reused
        (the campaign cache is keyed by the provenance fingerprint), others are (re)run, so a
        campaign a reader ran with the documented command is not paid for twice."""
        from dartmpc.experiments.campaign import CampaignConfig, run_campaign

        cfg = CampaignConfig.load(self.root / config)
        dest = self.root / (out or f"out/sweep-{cfg.name}")

        def progress(row: dict[str, Any], done: int, total: int) -> None:
            print(f"[readme]   {cfg.name}: {done}/{total} {row.get('run_id', '')}",
                  file=sys.stderr, flush=True)

        return run_campaign(cfg, dest, workers=self.workers, on_row=progress, confirm=True)

    def paper(self) -> dict[str, list[dict[str, Any]]]:
        """The quick paper report (``dartmpc experiment paper --quick``): every run's stored
        row per experiment key, in the report's order; run once per script invocation."""
        if self._paper is None:
            from dartmpc.experiments.campaign import load_rows
            from dartmpc.experiments.paper import run_paper

            out = self.out / "paper"
            report = run_paper(out, quick=True, workers=self.workers)
            summary = json.loads((report.parent / "report.json").read_text())
            rows = load_rows(out)
            self._paper = {k: [rows[r["run_id"]] for r in v] for k, v in summary.items()}
        return self._paper


def _provenance() -> dict[str, Any]:
    from dartmpc.provenance import fingerprint_id, provenance

    return {**provenance(), "fingerprint": fingerprint_id()}


def run_blocks(blocks: dict[str, Block], keys: Sequence[str], ctx: Context,
               stored: dict[str, Any], force: bool = False,
               on_block: Callable[[dict[str, Any]], None] | None = None,
               failed: list[str] | None = None) -> dict[str, Any]:
    """Run ``keys`` and merge them into the ``stored`` results (other blocks kept).

    An ``expensive`` block whose stored entry was made by this code and install (the same
    provenance fingerprint) is reused, not rerun, unless ``force``. ``on_block(results)`` is
    called after every block (the script saves there, so a later failure loses nothing). With
    a ``failed`` list a block that raises is reported, appended to it and left as stored (its
    old entry keeps its old fingerprint, so ``--check`` still flags it); without one it raises.
    """
    out = dict(stored.get("blocks", {}))
    prov = _provenance()

    def results() -> dict[str, Any]:
        return {"generated_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                "generator": COMMAND, "provenance": prov,
                "blocks": {k: out[k] for k in blocks if k in out}}

    for key in keys:
        b = blocks[key]
        old = out.get(key)
        if (b.expensive and not force and old is not None
                and old.get("fingerprint") == prov["fingerprint"]):
            print(f"[readme] {key}: reused (made by this code and install; --force reruns)",
                  file=sys.stderr, flush=True)
            out[key] = {**old, "markdown": b.render(old["data"])}
            continue
        t0 = time.perf_counter()
        print(f"[readme] {key}: {b.title} ...", file=sys.stderr, flush=True)
        try:
            data = b.run(ctx)
            markdown = b.render(data)
        except (Exception, SystemExit) as exc:
            if failed is None:
                raise
            print(f"[readme] {key}: FAILED ({type(exc).__name__}: {exc})", file=sys.stderr,
                  flush=True)
            failed.append(key)
            continue
        out[key] = {"title": b.title, "command": b.command, "data": data,
                    "markdown": markdown, "wall_time_s": round(time.perf_counter() - t0, 1),
                    "code": prov["code"][:12], "fingerprint": prov["fingerprint"]}
        if on_block is not None:
            on_block(results())
    return results()


def save(results: dict[str, Any]) -> None:
    """Write the results file and the README's tables from ``results``."""
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=1, ensure_ascii=False) + "\n")
    README.write_text(write_readme(README.read_text(), results))


def rerender(results: dict[str, Any], blocks: dict[str, Block]) -> dict[str, Any]:
    """``results`` with every stored block's Markdown rendered again from its data by the
    current renderer (a changed table layout needs no rerun; the data and its fingerprint
    stay as they are)."""
    out = json.loads(json.dumps(results))
    for key, entry in out.get("blocks", {}).items():
        if key in blocks:
            entry["markdown"] = blocks[key].render(entry["data"])
    return out


def stale_blocks(results: dict[str, Any], fingerprint: str) -> list[str]:
    """Blocks of ``results`` not made by the code and install of ``fingerprint``."""
    return [k for k, v in results.get("blocks", {}).items() if v.get("fingerprint") != fingerprint]


def readme_segments(text: str) -> dict[str, str]:
    """Marker key -> the README's content between its markers."""
    return {m["key"]: m["body"] for m in MARKER.finditer(text)}


def write_readme(text: str, results: dict[str, Any]) -> str:
    """``text`` with every marker's content replaced by its block's Markdown."""
    blocks = results["blocks"]

    def sub(m: re.Match) -> str:
        key = m["key"]
        if key not in blocks:
            return m[0]
        return f"<!-- results:{key} -->\n{blocks[key]['markdown']}<!-- /results:{key} -->"

    return MARKER.sub(sub, text)


def check(readme_text: str, results: dict[str, Any], blocks: dict[str, Block],
          require_all: bool = True) -> list[str]:
    """Mismatches between README, results file and block renderings (empty = consistent).

    Every README marker must hold exactly its stored block's Markdown, and every stored block's
    Markdown must be the rendering of its data. A marker whose block was never run must be
    empty; with ``require_all`` a registered block that was never run is a problem too.
    """
    problems = []
    stored = results.get("blocks", {})
    segments = readme_segments(readme_text)
    for key, seg in segments.items():
        if key not in stored:
            if seg.strip() or require_all:
                problems.append(f"README marker {key!r} has no block in {RESULTS.name} "
                                f"(run: {COMMAND} --only {key})")
        elif seg != stored[key]["markdown"]:
            problems.append(f"README block {key!r} differs from {RESULTS.name} "
                            f"(regenerate: {COMMAND} --only {key})")
    for key, entry in stored.items():
        if key in blocks and blocks[key].render(entry["data"]) != entry["markdown"]:
            problems.append(f"block {key!r}: the stored Markdown is not the rendering of its data")
    if require_all:
        problems += [f"block {key!r} was never run (run: {COMMAND} --only {key})"
                     for key in blocks if key not in stored]
    return problems


# --- numbers outside the blocks ---------------------------------------------------------------

#: README sections (by heading) whose hand-typed numbers another change is turning into blocks:
#: ``--check`` reports their numbers as pending, not as problems. Empty when every section is
#: converted; a section listed here that holds no number any more is reported so it is removed.
PENDING_SECTIONS: tuple[str, ...] = ()

#: Numbers the README's prose may quote because they are not results: settings and defaults,
#: definitions, input limits, test tolerances, versions. Each entry is a phrase as it appears in
#: the prose (outside code); its numbers are allowed there and nowhere else. A measured value
#: belongs in a block's table, never here.
ALLOWED_PHRASES: tuple[str, ...] = (
    # versions, names, data sets
    "Python 3.11", "parameter set 2", "SET default 2", "1:10", "25 real circuits",
    # the paper's setting (the defaults of `dartmpc run`) and the delays' definitions
    "20 ms ticks", "clipped at 100 ms", "a 30 ms actuation delay", "K_δ = 11 1/s",
    "t_a = 0.03 s", "t_a = 0", "seed 0", "0.03 s, seed 0, 1 lap", "β = 2", "mean 50-200 ms",
    "20 m beyond the edge", "every third 5 s block",
    # the Gymnasium envs' interface (action range, observation size, defaults, horizon)
    "in [-1, 1]²", "(default 0.03 s)", "25 floats", "the guard's 1 s horizon",
    # targets (issue 19), not measurements
    "at least 3x faster than real time with 0 violations",
    # definitions of the outcome columns
    "finished with 0 boundary violations and 0 collisions",
    # the simulator's clocks, the runtime's and the speed profile's rules
    "fixed-step RK4 (2 ms)", "100 Hz", "the 10 ms grid", "at most 3 cycles in a row", "1.03 × calibrated grip",
    # the CommonRoad plants' settings (servo, steering rate as shipped / raised, ABS window)
    "a 20 1/s servo", "1/s, default 20", "as shipped (0.4 rad/s)", "raised to 0.8 rad/s",
    "between 2/3 and 4/3 of the tyre's peak",
    # input limits of dartmpc.validate / dartmpc.yamlsafe, exit codes
    "16 MiB", "64 levels deep", "256 aliases", "2·10⁶ nodes", "1e-4-0.05 s", "≤ 400",
    "≤ 10 s", "4 times their width", "10⁶ m", "200 m", "1000 runs", "exit code 130",
    "code 0 on success, 2 on bad input", "exit 0 or 2", "slower than 90 s",
    # test tolerances (what a test asserts, not what it measured)
    "to 1e-9", "to 1e-12",
)

_FENCE = re.compile(r"^```.*?^```[^\n]*$", re.DOTALL | re.MULTILINE)
_CODE = re.compile(r"`[^`]+`")
_LINK = re.compile(r"\]\([^)]*\)")
_COMMENT = re.compile(r"<!--.*?-->", re.DOTALL)
_NUMBER = re.compile(r"(?<![\w.·/^-])[-+−]?\d+(?:[.,]\d+)*(?![\w·])")
_UNIT_ONE = re.compile(r"\b1/s\b")


def _sections(text: str) -> list[tuple[str, str]]:
    """(heading, body) pairs of the README, split at every Markdown heading."""
    parts = re.split(r"^(#{1,6} .*)$", text, flags=re.MULTILINE)
    out = [("", parts[0])]
    out += [(parts[i].lstrip("#").strip(), parts[i] + "\n" + parts[i + 1])
            for i in range(1, len(parts) - 1, 2)]
    return out


def _prose(text: str) -> str:
    """``text`` without the blocks' content, code, links' targets and comments (blanked with
    spaces so line numbers stay), and without the allowed phrases."""
    def blank(m: re.Match) -> str:
        return re.sub(r"[^\n]", " ", m[0])

    text = MARKER.sub(blank, text)
    for pattern in (_FENCE, _COMMENT, _CODE, _LINK):
        text = pattern.sub(blank, text)
    for phrase in sorted(ALLOWED_PHRASES, key=len, reverse=True):
        text = re.sub(r"\s+".join(map(re.escape, phrase.split())), blank, text)
    return _UNIT_ONE.sub("   ", text)


def prose_numbers(readme_text: str) -> list[tuple[str, int, str]]:
    """Numbers in the README outside the result blocks: (section heading, line number, line)
    for every line of prose or hand-typed table that quotes one (code, commands and the
    allowed phrases excepted)."""
    found = []
    clean = _prose(readme_text)
    lines, raw = clean.split("\n"), readme_text.split("\n")
    heading = ""
    for i, (line, orig) in enumerate(zip(lines, raw, strict=True)):
        if re.match(r"#{1,6} ", orig):
            heading = orig.lstrip("#").strip()
        if _NUMBER.search(line):
            found.append((heading, i + 1, orig))
    return found


def _pending(heading: str) -> str | None:
    return next((p for p in PENDING_SECTIONS if heading.startswith(p)), None)


def check_prose(readme_text: str) -> tuple[list[str], list[str]]:
    """(problems, pending notes): a number in the prose of a section not in PENDING_SECTIONS is
    a problem; in a pending section a note; a pending section without numbers a problem (remove
    it from the list)."""
    problems, notes = [], []
    hits = prose_numbers(readme_text)
    for heading, line, text in hits:
        nums = ", ".join(m[0] for m in _NUMBER.finditer(_prose(text)))
        msg = f"README.md:{line} ({heading or 'top'}): number(s) {nums} outside a results block"
        (notes if _pending(heading) else problems).append(msg)
    headings = [h for h, _ in _sections(readme_text)]
    for p in PENDING_SECTIONS:
        if any(h.startswith(p) for h in headings) and not any(
                _pending(h) == p for h, _, _ in hits):
            problems.append(f"section {p!r} holds no hand-typed number any more: remove it from "
                            "PENDING_SECTIONS in scripts/readme_results.py")
    return problems, notes


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 on a mismatch")
    ap.add_argument("--only", action="append", default=[], help="run only this block")
    ap.add_argument("--list", action="store_true", help="list the registered blocks")
    ap.add_argument("--render", action="store_true",
                    help="re-render the stored data into the results file and the README's "
                         "tables (no runs)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--force", action="store_true",
                    help="rerun expensive blocks even when made by this code and install")
    args = ap.parse_args(argv)
    blocks = load_blocks()
    stored = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}
    if args.list:
        for b in blocks.values():
            print(f"{b.key:18s} {b.module:16s} {'expensive ' if b.expensive else ''}"
                  f"{b.title}  [{b.command}]")
        return 0
    if args.check:
        from dartmpc.provenance import fingerprint_id

        problems = check(README.read_text(), stored, blocks)
        prose, pending = check_prose(README.read_text())
        problems += prose
        problems += [f"block {k!r} was made by other code or another install (fingerprint "
                     f"{stored['blocks'][k].get('fingerprint') or 'none'}, this is "
                     f"{fingerprint_id()}; rerun: {COMMAND} --only {k})"
                     for k in stale_blocks(stored, fingerprint_id()) if k in blocks]
        if pending:
            print(f"pending ({len(pending)} lines in sections being converted to blocks: "
                  f"PENDING_SECTIONS):", file=sys.stderr)
            for n in pending:
                print("  " + n, file=sys.stderr)
        for p in problems:
            print(p, file=sys.stderr)
        print(f"[readme] {len(problems)} problem(s)" if problems else "[readme] consistent",
              file=sys.stderr)
        return 1 if problems else 0
    if args.render:
        save(rerender(stored, blocks))
        return 0
    unknown = [k for k in args.only if k not in blocks]
    if unknown:
        ap.error(f"unknown block {unknown[0]!r} (known: {', '.join(blocks)})")
    t0 = time.perf_counter()
    failed: list[str] = []
    results = run_blocks(blocks, args.only or list(blocks), Context(workers=args.workers),
                         stored, force=args.force, on_block=save, failed=failed)
    results["wall_time_s"] = round(time.perf_counter() - t0, 1)
    results["blocks_wall_time_s"] = round(sum(v.get("wall_time_s", 0.0)
                                              for v in results["blocks"].values()), 1)
    save(results)
    missing = [k for k in blocks if k not in readme_segments(README.read_text())]
    for k in missing:
        print(f"note: block {k!r} has no marker in README.md", file=sys.stderr)
    print(f"[readme] wrote {RESULTS.relative_to(ROOT)} and README.md in "
          f"{results['wall_time_s']:.0f} s", file=sys.stderr)
    if failed:
        print(f"[readme] {len(failed)} block(s) failed (kept as stored): {', '.join(failed)}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
