"""The demo end to end: mock world + one daemon process per boat over loopback MAVLink.

Small site (3 boats, 200 m line), one attack, mock speedup. Asserts the report
files, the summary fields against guidance's own certificate, and that no
child process survives the demo (normal end and Ctrl-C).
"""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "demo-site"


def _descendants(pid):
    try:
        return {p.pid: p for p in psutil.Process(pid).children(recursive=True)}
    except psutil.NoSuchProcess:
        return {}


def _alive(procs):
    out = []
    for p in procs.values():
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def _kill_left(procs):
    """SIGKILL whatever of ``procs`` still runs (psutil checks each is the process it recorded, so a
    reused pid is not touched): a failed test leaves nothing behind."""
    for p in _alive(procs):
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass


def _default_sigint():
    # a shell runs a background job ('cmd &', no job control) with SIGINT ignored, and an ignored
    # signal stays ignored across exec: Python then installs no KeyboardInterrupt handler. The demo
    # is started as from a terminal, where Ctrl-C reaches it (a CI run launched in the background
    # timed out here: the demo never saw the SIGINT)
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_demo(out, *extra):
    return subprocess.Popen(
        [sys.executable, "-m", "lab", "demo", str(SITE), "--attacker", "greedy", "--no-compare",
         "--speedup", "4", "--out", str(out), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT, preexec_fn=_default_sigint,
    )


def test_demo_runs_end_to_end_and_leaves_nothing_behind(tmp_path):
    out = tmp_path / "report"
    demo = _start_demo(out)
    seen = {}
    deadline = time.monotonic() + 240
    try:
        while demo.poll() is None and time.monotonic() < deadline:
            seen.update(_descendants(demo.pid))
            time.sleep(0.2)
        assert demo.poll() is not None, "demo did not finish within 240 s"
    finally:
        if demo.poll() is None:
            demo.kill()
        text = demo.communicate()[0]
        if demo.returncode == -9:
            _kill_left(seen)
    print(text)
    assert demo.returncode == 0, text
    assert len(seen) >= 4, f"expected a mock and 3 daemons as child processes, saw {len(seen)}"
    assert not _alive(seen), f"children survived the demo: {_alive(seen)}"
    for name in ("summary.json", "summary.md", "map.png", "timeline.png"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    (run,) = summary["runs"]
    assert run["attack"] == "greedy" and run["law"] == "certified"
    assert run["outcome"] in ("intercepted", "escaped")
    assert isinstance(run["miss_m"], float) and 0.0 <= run["miss_m"] < 200.0
    from guidance import certificate
    from mav_bridge.config import load_team

    cfg = load_team(SITE / "team.toml")
    cert = certificate(cfg.site.region, 3, cfg.team.v_r_m_s, cfg.threat.v_i_m_s)
    assert run["certificate_m"] == pytest.approx(cert, rel=1e-9)
    # issue 15: the run's own bound (dynamic certificate + formation error at t0) and its verdict
    from mav_bridge.config import team_certificate

    assert run["certificate_dynamic_m"] >= team_certificate(cfg).value_m - 1e-9
    assert run["certificate_tolerance_m"] == pytest.approx((cfg.threat.v_i_m_s + cfg.team.v_r_m_s) / 10.0)
    assert run["within_certificate"] == (run["miss_m"] <= run["certificate_dynamic_m"] + run["certificate_tolerance_m"])
    assert run["hull_fault"] is False
    assert isinstance(run["margin_t0_m"], float)
    assert run["setpoints_sent"] is None or run["setpoints_sent"] > 0
    assert -34 < run["cross_lat_deg"] < -33.8 and 151.29 < run["cross_lon_deg"] < 151.31
    tlogs = sorted((out / run["folder"] / "tlogs").glob("*.tlog"))
    assert len(tlogs) == 3
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(tlogs[0]))
    types = set()
    try:
        while (m := mlog.recv_match()) is not None:
            types.add(m.get_type())
    finally:
        mlog.close()
    assert "SET_POSITION_TARGET_GLOBAL_INT" in types and "GLOBAL_POSITION_INT" in types


def test_demo_ctrl_c_stops_everything_within_3_s(tmp_path):
    demo = _start_demo(tmp_path / "report", "--t-max", "600")
    seen = {}
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(seen) < 4:
            seen.update(_descendants(demo.pid))
            time.sleep(0.1)
        assert len(seen) >= 4, "the demo did not start its children"
        time.sleep(2.0)
        seen.update(_descendants(demo.pid))
        demo.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        demo.wait(timeout=10)
        elapsed = time.monotonic() - t0
    finally:
        seen.update(_descendants(demo.pid))
        if demo.poll() is None:
            demo.kill()
        text = demo.communicate()[0]
        print(text[-3000:])
        if demo.returncode == -9:               # it had to be killed: take its children down too
            _kill_left(seen)
    assert elapsed < 3.0, f"demo took {elapsed:.2f} s to stop after SIGINT"
    assert demo.returncode != 0
    deadline = time.monotonic() + 3
    while _alive(seen) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(seen), f"children survived Ctrl-C: {_alive(seen)}"
