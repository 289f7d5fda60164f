"""The package graph is a directed acyclic graph (DESIGN sec. 1, docs/INTERFACES.md "Layout"):

    guidance  <-  mav_bridge  <-  sitl_mock  <-  lab

Every module of each package is read: its imports (those inside functions too, relative ones
resolved) and every string that names one of our modules (``importlib.import_module("...")``
tables, ``__import__``, ``python -m PKG`` argv) count as imports. A package may import only
itself and the packages to its left, with two narrower rules: the world reads the team file
through ``mav_bridge``'s configuration but never touches the daemon (it judges the bridge only
by the MAVLink it receives), and the mock's core modules import nothing of ours outside
``sitl_mock`` (tests/test_mock_imports.py).
"""

from __future__ import annotations

import ast
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGES = ("guidance", "mav_bridge", "sitl_mock", "lab")
#: package -> the packages of ours it may import (itself included)
ALLOWED = {p: set(PACKAGES[: i + 1]) for i, p in enumerate(PACKAGES)}
#: mav_bridge modules the world may use: the configuration (to read the team file), its errors, the geo frame
WORLD_MAY_USE = ("mav_bridge.config", "mav_bridge.errors", "mav_bridge.geo")
#: a string that names one of our modules: a package alone ("lab"), a dotted module ("lab.report"), or
#: the start of one an f-string completes (f"lab.{name}")
_MODULE_STRING = re.compile(r"(guidance|mav_bridge|sitl_mock|lab)(\.[A-Za-z_][A-Za-z0-9_]*)*\.?")


def _module_name(root: pathlib.Path, path: pathlib.Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def references(root: pathlib.Path, path: pathlib.Path):
    """(line, module) for every module of ours that ``path`` imports or names in a string."""
    me = _module_name(root, path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            yield node.lineno, mod
            for a in node.names:             # `from . import report` imports a module too
                yield node.lineno, f"{mod}.{a.name}"
        elif isinstance(node, (ast.List, ast.Tuple)):
            elts = node.elts
            for a, b in zip(elts, elts[1:]):     # [python, "-m", "PKG", ...]
                if (isinstance(a, ast.Constant) and a.value == "-m" and isinstance(b, ast.Constant)
                        and isinstance(b.value, str)):
                    yield b.lineno, b.value
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and _MODULE_STRING.fullmatch(node.value):
            yield node.lineno, node.value.rstrip(".")


def violations(root: pathlib.Path) -> list[str]:
    """Every import of ours that breaks the layering, as 'file:line: what'."""
    bad = []
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            rel = path.relative_to(root)
            for line, mod in references(root, path):
                top = mod.split(".")[0]
                if top not in PACKAGES:
                    continue
                if top not in ALLOWED[pkg]:
                    bad.append(f"{rel}:{line}: {pkg} may not import {mod} ({top} sits above it)")
                elif pkg == "sitl_mock" and top == "mav_bridge" and not (
                        mod == "mav_bridge" or mod.startswith(WORLD_MAY_USE)):
                    bad.append(f"{rel}:{line}: the world may not import {mod} (only {', '.join(WORLD_MAY_USE)})")
    return bad


def test_every_package_has_modules():
    for pkg in PACKAGES:
        assert len(list((ROOT / pkg).rglob("*.py"))) >= 2, pkg


def test_packages_form_the_documented_dag():
    assert violations(ROOT) == []


def test_boat_software_carries_no_lab():
    """What goes onto a companion computer imports neither the world nor the lab (no harness aboard)."""
    mods = {m for p in (ROOT / "mav_bridge").rglob("*.py") for _, m in references(ROOT, p)}
    assert not {m for m in mods if m.split(".")[0] in ("sitl_mock", "lab")}


def _scratch(tmp_path: pathlib.Path) -> pathlib.Path:
    root = tmp_path / "tree"
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, root / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return root


@pytest.mark.parametrize("where, text, expect", [
    ("mav_bridge/geo.py", "def _f():\n    from lab import report\n", "mav_bridge may not import lab.report"),
    ("mav_bridge/daemon/app.py", "def _f():\n    from ...sitl_mock import world\n",
     "mav_bridge may not import sitl_mock.world"),
    ("guidance/margin.py", "import importlib\n_M = importlib.import_module('mav_bridge.config')\n",
     "guidance may not import mav_bridge.config"),
    ("sitl_mock/world.py", "def _f():\n    import lab.cmd_demo\n", "sitl_mock may not import lab.cmd_demo"),
    ("sitl_mock/world.py", "def _f():\n    from mav_bridge.daemon import app\n",
     "the world may not import mav_bridge.daemon"),
    ("mav_bridge/cli.py", "_ARGV = ['python', '-m', 'lab', 'demo']\n", "mav_bridge may not import lab"),
    ("mav_bridge/cli.py", "import importlib\n_M = importlib.import_module('sitl_mock')\n",
     "mav_bridge may not import sitl_mock"),
    ("mav_bridge/cli.py", "def _f(x):\n    return __import__(f'lab.{x}')\n", "mav_bridge may not import lab"),
    ("guidance/margin.py", "_PKG = 'mav_bridge'\n", "guidance may not import mav_bridge"),
    ("sitl_mock/world.py", "def _f():\n    from mav_bridge.cli import dispatch\n",
     "the world may not import mav_bridge.cli"),
])
def test_checker_catches_an_upward_import(tmp_path, where, text, expect):
    root = _scratch(tmp_path)
    assert violations(root) == []
    target = root / where
    target.write_text(target.read_text(encoding="utf-8") + "\n" + text, encoding="utf-8")
    found = violations(root)
    assert any(expect in v for v in found), found


def test_boat_command_line_runs_without_the_lab(tmp_path):
    """`python -m mav_bridge daemon --help` works on a tree that holds no lab and no world."""
    root = tmp_path / "boat"
    for pkg in ("guidance", "mav_bridge"):
        shutil.copytree(ROOT / pkg, root / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    probe = (
        "import sys\n"
        "class NoLab:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('lab', 'sitl_mock'):\n"
        "            raise ImportError('the boat has no ' + name)\n"
        "sys.meta_path.insert(0, NoLab())\n"
        "sys.path.insert(0, sys.argv[1])\n"
        "sys.argv[1:] = ['daemon', '--help']\n"
        "import runpy\n"
        "runpy.run_module('mav_bridge', run_name='__main__')\n")
    out = subprocess.run([sys.executable, "-I", "-c", probe, str(root)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert "--boat" in out.stdout
