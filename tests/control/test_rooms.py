"""control/ is split into rooms whose imports run one way (issue 20, item 3).

Floors, bottom up: the protocol (``base``, ``modes``), the controller model (``model/``) and
the measurement's health checks (``gate``, ``grip``), the parts built on them (``tube/``, ``qp/``, ``traffic/``, ``compensation``), Plan B's learned parts
(``learned/``), the controllers (``controllers/``), the registry. A module may import its own
room and the rooms below it, never a room above it; no controller imports another controller.
Lazy imports inside functions count too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import dartmpc.control

ROOT = Path(dartmpc.control.__file__).parent
FLOOR = {"base": 0, "modes": 0, "model": 1, "gate": 1, "grip": 1, "tube": 2, "qp": 2, "traffic": 2,
         "compensation": 2, "learned": 3, "delay_aware": 3, "controllers": 4, "registry": 5}


def _room(module: str) -> str | None:
    """The room of a ``dartmpc.control.*`` module name (None: outside control/)."""
    parts = module.split(".")
    if parts[:2] != ["dartmpc", "control"] or len(parts) < 3:
        return None
    return parts[2]


def _imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            # "from dartmpc.control import x" names the room x
            names += ([f"{node.module}.{a.name}" for a in node.names]
                      if node.module == "dartmpc.control" else [node.module])
        elif (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "__import__"
              and node.args and isinstance(node.args[0], ast.Constant)):
            names.append(str(node.args[0].value))
    return names


def _modules() -> list[tuple[str, str, Path]]:
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.name == "__init__.py" and len(rel.parts) == 1:
            continue
        room = rel.parts[0].removesuffix(".py")
        out.append((room, ".".join(("dartmpc", "control", *rel.with_suffix("").parts)), path))
    return out


def test_every_module_of_control_sits_in_a_known_room():
    rooms = {room for room, _, _ in _modules()}
    assert rooms == set(FLOOR), f"rooms on disk {sorted(rooms)} vs floors {sorted(FLOOR)}"


def _violations(modules: list[tuple[str, str, Path]]) -> list[str]:
    bad = []
    for room, module, path in modules:
        for name in _imports(path):
            target = _room(name)
            if target is None or target == room:
                if room == "controllers" and target == "controllers" and name != module:
                    bad.append(f"{module} imports the controller {name}")
                continue
            if target not in FLOOR:
                bad.append(f"{module} imports {name}: no such room")
            elif FLOOR[target] > FLOOR[room]:
                bad.append(f"{module} (floor {FLOOR[room]}) imports {name} "
                           f"(floor {FLOOR[target]})")
    return bad


def test_imports_run_one_way_and_no_controller_imports_another():
    bad = _violations(_modules())
    assert not bad, "\n".join(bad)


def test_the_checker_sees_an_upward_import(tmp_path):
    """The rule can fail: a lazy upward import and a controller importing another are caught."""
    up = tmp_path / "up.py"
    up.write_text("def f():\n    from dartmpc.control.qp.tube_mpc import MPCConfig\n")
    peer = tmp_path / "peer.py"
    peer.write_text("from dartmpc.control.controllers import plan_a\n")
    bad = _violations([("model", "dartmpc.control.model.up", up),
                       ("controllers", "dartmpc.control.controllers.peer", peer)])
    assert len(bad) == 2 and "floor 2" in bad[0] and "imports the controller" in bad[1]
