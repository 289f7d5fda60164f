"""sitl_mock's dependency rules (DESIGN sec. 1): the autopilot, dynamics, radio and clock judge the
bridge only by the MAVLink they receive, so they import neither guidance nor mav_bridge; the physics
never reads the wall clock; nothing in sitl_mock prints or uses mavutil."""

import ast
import pathlib

import pytest

SITL = pathlib.Path(__file__).resolve().parent.parent / "sitl_mock"
CORE = ["autopilot.py", "dynamics.py", "radio.py", "clock.py", "mav.py", "tlog.py", "mission.py", "fence.py", "links.py"]


def _imports(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.level == 0:
                yield node.module
            else:                                   # relative: resolve inside sitl_mock
                yield f"sitl_mock.{node.module}"


def _top(name):
    return name.split(".")[0]


def _closure(name, seen=None):
    """Modules of sitl_mock reachable from sitl_mock/<name> by relative or absolute imports."""
    seen = set() if seen is None else seen
    if name in seen:
        return seen
    seen.add(name)
    for imp in _imports(SITL / name):
        if imp.startswith("sitl_mock."):
            _closure(imp.split(".", 1)[1].split(".")[0] + ".py", seen)
    return seen


@pytest.mark.parametrize("name", CORE)
def test_core_modules_import_neither_guidance_nor_mav_bridge(name):
    bad = [(mod, imp) for mod in sorted(_closure(name)) for imp in _imports(SITL / mod)
           if _top(imp) in ("guidance", "mav_bridge")]
    assert not bad, f"{name} reaches {bad}"


@pytest.mark.parametrize("name", ["dynamics.py", "autopilot.py", "radio.py", "mission.py", "fence.py", "links.py"])
def test_physics_and_state_machines_do_not_read_the_wall_clock(name):
    assert not {"time", "datetime"} & {_top(i) for i in _imports(SITL / name)}


@pytest.mark.parametrize("path", sorted(SITL.glob("*.py")), ids=lambda p: p.name)
def test_no_print_no_mavutil(path):
    tree = ast.parse(path.read_text())
    prints = [n.lineno for n in ast.walk(tree)
              if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "print"]
    assert not prints, f"{path.name} prints at lines {prints}"
    assert not [i for i in _imports(path) if i.endswith("mavutil")], f"{path.name} imports mavutil"


def test_checker_sees_a_forbidden_import(tmp_path, monkeypatch):
    bad = tmp_path / "x.py"
    bad.write_text("from guidance.attackers import make_attacker\nfrom .dynamics import step\n")
    assert {_top(i) for i in _imports(bad)} == {"guidance", "sitl_mock"}
