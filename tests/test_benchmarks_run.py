"""The benchmarks are not run in CI (they measure speed, and take minutes), but they must stay
runnable: each parses, and each answers --help with exit 0 (argument parsing and imports)."""

import ast
import pathlib
import subprocess
import sys

import pytest

BENCH = pathlib.Path(__file__).resolve().parent.parent / "benchmarks"
SCRIPTS = sorted(BENCH.glob("bench_*.py"))


def test_there_are_benchmarks():
    assert len(SCRIPTS) >= 4


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_benchmark_parses_and_answers_help(path):
    ast.parse(path.read_text(), filename=str(path))
    proc = subprocess.run([sys.executable, str(path), "--help"], capture_output=True, text=True, timeout=120,
                          cwd=BENCH.parent)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "usage" in proc.stdout.lower()


def test_bench_decide_quick_mode_runs():
    """bench_decide --quick: the two non-convex v_r > v_i cases (both laws), 10 decide calls each, one row each."""
    proc = subprocess.run([sys.executable, str(BENCH / "bench_decide.py"), "--quick"], capture_output=True, text=True,
                          timeout=300, cwd=BENCH.parent)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [ln for ln in proc.stdout.splitlines() if ln.startswith("harbour-breakwater")]
    assert len(rows) == 2 and not any("refused" in r for r in rows), proc.stdout
    assert "worst over the cases timed" in proc.stdout


def test_bench_daemon_scale_quick_run(tmp_path):
    """``bench_daemon.py --only scale`` in quick mode (1 boat, 2 s window): the team engages, the window's
    counters come back from both sides (daemons and mock autopilots) with every field of the row."""
    import json

    out = tmp_path / "scale.json"
    proc = subprocess.run([sys.executable, str(BENCH / "bench_daemon.py"), "--only", "scale", "--boats", "1",
                           "--seconds", "2", "--settle-s", "0.5", "--json", str(out)],
                          capture_output=True, text=True, timeout=240, cwd=BENCH.parent)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (r,) = json.loads(out.read_text())["scale"]
    print(proc.stdout)
    assert r["n"] == 1 and r["engaged"] == 1 and r["rcs"] == [0]
    assert r["periods_min"] > 0 and r["gaps_daemon"] >= 0 and r["gaps_autopilot"] >= 0
    assert 0 < r["cpu_per_daemon_mean"] < 1 and r["rss_mb_max"] > 20 and isinstance(r["harness_ok"], bool)
    assert "n=  1" in proc.stdout and "harness" in proc.stdout and "RSS/daemon" in proc.stdout
