"""guidance/ stays pure (DESIGN sec. 1): no sockets, clocks, asyncio, threads,
subprocesses, logging handlers, and nothing of ours outside guidance."""

import ast
import pathlib

import pytest

GUIDANCE = pathlib.Path(__file__).resolve().parent.parent / "guidance"
FORBIDDEN = {
    "socket", "asyncio", "time", "threading", "subprocess", "selectors",
    "multiprocessing", "logging.handlers", "mav_bridge", "sitl_mock", "serial",
}


def _imports(path: pathlib.Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module
            for a in node.names:
                yield node.lineno, f"{node.module}.{a.name}"


def _offending(name: str) -> bool:
    return any(name == f or name.startswith(f + ".") for f in FORBIDDEN)


FILES = sorted(GUIDANCE.rglob("*.py"))


def test_guidance_has_modules():
    assert len(FILES) >= 2


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(GUIDANCE)))
def test_guidance_imports_are_pure(path):
    bad = [(line, name) for line, name in _imports(path) if _offending(name)]
    assert not bad, f"{path.name} imports {bad}"


def test_checker_catches_forbidden_import(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import os\nfrom logging.handlers import RotatingFileHandler\nimport asyncio.tasks\n")
    found = [n for _, n in _imports(f) if _offending(n)]
    assert "logging.handlers" in found and "asyncio.tasks" in found and "os" not in found
