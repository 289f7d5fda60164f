"""The SITL backend (lab/sitl.py) without a SITL: the build lookup, the truth reader on encoded SITL
messages, the clock, stopping process groups, and a two-boat run against a stand-in that speaks MAVLink
over TCP the way SITL does (tests/sitl_standin.py: the mock's autopilot behind SITL's three TCP ports,
started from a fake ArduPilot tree's build/sitl/bin/ardurover). The end-to-end test on a real SITL
build is marked ``sitl`` and runs only when selected (``-m sitl``) on a machine that has the build."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from lab import sitl
from mav_bridge.errors import UsageError

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "tests" / "data" / "demo-site"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                    # a zombie is gone for our purposes
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _fake_tree(root: Path, exe: str) -> Path:
    (root / "build/sitl/bin").mkdir(parents=True)
    for p in sitl.DEFAULT_PARAMS:
        (root / p).parent.mkdir(parents=True, exist_ok=True)
        (root / p).write_text("")
    binary = root / sitl.BINARY
    binary.write_text(exe)
    binary.chmod(0o755)
    return root


# ---------------------------------------------------------------------------- build and command line
def test_no_build_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    from lab.cli import main

    monkeypatch.setenv("ARDUPILOT_DIR", str(tmp_path / "nowhere"))
    for command in ("demo", "faults"):
        assert main([command, str(DEMO), "--backend", "sitl", "--out", str(tmp_path / command)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert "no ArduPilot SITL build" in err[0] and str(tmp_path / "nowhere" / sitl.BINARY) in err[0]
        assert not (tmp_path / command).exists(), "nothing may start before the build is found"


def test_build_defaults_to_home_ardupilot(tmp_path):
    _fake_tree(tmp_path / "ardupilot", "#!/bin/sh\n")
    build = sitl.find_build({"HOME": str(tmp_path)})
    assert build.binary == (tmp_path / "ardupilot" / sitl.BINARY).resolve()
    with pytest.raises(UsageError, match="ARDUPILOT_DIR unset"):
        sitl.find_build({"HOME": str(tmp_path / "elsewhere")})


def test_sitl_command_line_and_homes():
    from mav_bridge.config import load_team
    from sitl_mock.teamfile import load_mock

    team = load_team(DEMO / "team.toml")
    homes = sitl.boat_homes(team, load_mock(team))
    assert len(homes) == 3
    # every boat starts at its start point heading along S, P1 -> P2 (the demo site's S runs due north)
    (lon1, lat1), (lon2, lat2) = team.site.guarded_lonlat[0], team.site.guarded_lonlat[-1]
    bearing = math.degrees(math.atan2((lon2 - lon1) * math.cos(math.radians(lat1)), lat2 - lat1)) % 360
    assert all(abs((h[2] - bearing + 180) % 360 - 180) < 0.5 for h in homes), (homes, bearing)
    assert [c for h in homes for c in (h[1], h[0])] == pytest.approx([c for p in load_mock(team).boat_start for c in p])
    build = sitl.SitlBuild(Path("/ap"), Path("/ap/ardurover"), (Path("/ap/a.parm"), Path("/ap/b.parm")))
    argv = sitl.sitl_argv(build, instance=3, sysid=7, lat_deg=-33.85, lon_deg=151.3, heading_deg=450.0, speedup=2)
    assert argv == ["/ap/ardurover", "--model", "motorboat", "--defaults", "/ap/a.parm,/ap/b.parm", "-I", "3",
                    "--sysid", "7", "--home", "-33.85000000,151.30000000,0,90.0", "-w", "--speedup", "2"]


# ---------------------------------------------------------------------------- truth reader, sans IO
def _encoder(sysid=1, compid=1):
    from pymavlink.dialects.v20 import ardupilotmega as m

    out = []

    class Sink:
        def write(self, data):
            out.append(bytes(data))

    codec = m.MAVLink(Sink(), srcSystem=sysid, srcComponent=compid)

    def enc(msg) -> bytes:
        codec.send(msg)
        data = b"".join(out)
        out.clear()
        return data
    return m, enc


def test_truth_takes_the_simulators_state_not_the_estimate():
    m, enc = _encoder()
    _, other = _encoder(sysid=2)
    wall = [100.0]
    events = []
    t = sitl.SitlTruth("b1", 1, "127.0.0.1", 1, lat_deg=-33.85, lon_deg=151.30, params={"WP_SPEED": 8.0},
                       speedup=1.0, on_event=events.append, wall=lambda: wall[0])
    t._m, t._codec = t._mav()
    sent = []
    t._writer = type("W", (), {"write": lambda self, d: sent.append(d), "close": lambda self: None})()
    lat, lon = -33.8500, 151.3010                      # about 92.6 m east of the start
    t._feed(enc(m.MAVLink_heartbeat_message(11, 3, 128 | 1, 15, 4, 3)))
    t._feed(enc(m.MAVLink_system_time_message(0, 50_000)))
    t._feed(enc(m.MAVLink_sim_state_message(1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, lat, lon, 0, 0, 0,
                                             3.0, 4.0, 0, int(lat * 1e7), int(lon * 1e7))))
    # the autopilot's estimate, 50 m off, does not replace the simulator's truth
    t._feed(enc(m.MAVLink_global_position_int_message(50_000, int((lat + 0.00045) * 1e7), int(lon * 1e7),
                                                       0, 0, 0, 0, 0, 0)))
    t._feed(other(m.MAVLink_heartbeat_message(11, 3, 0, 4, 4, 3)))        # another boat: not ours
    assert (t.mode, t.armed, t.truth_source) == ("GUIDED", True, "SIM_STATE")
    n, e = t.state.frame.to_ne(lat, lon)
    assert (t.state.north_m, t.state.east_m) == pytest.approx((n, e), abs=0.02)     # degE7: about 1 cm
    assert t.state.velocity_ne(t.config.boat) == pytest.approx((3.0, 4.0))
    back_lat, back_lon = t.state.frame.to_latlon(t.state.north_m, t.state.east_m)
    assert (back_lat, back_lon) == pytest.approx((lat, lon), abs=2e-7)
    t._feed(enc(m.MAVLink_autopilot_version_message(0, (4 << 24) | (7 << 16), 0, 0, 0,
                                                     list(b"2598e9d4"), [0] * 8, [0] * 8, 0, 0, 0)))
    assert t.firmware == "4.7.0-dev (git 2598e9d4)"
    t._feed(enc(m.MAVLink_param_value_message(b"WP_SPEED", 7.0, 9, 1, 0)))     # not yet the value set
    assert t.params_confirmed == {}
    t._feed(enc(m.MAVLink_param_value_message(b"WP_SPEED", 8.0, 9, 1, 0)))
    assert t.params_confirmed == {"WP_SPEED": 8.0}
    # harness: TIMESYNC answered with SITL's time; a SITL 0.4 s behind its speed-up shows as growth
    for send_wall, sim_s, reply_wall in ((100.0, 50.0, 100.01), (110.0, 59.6, 110.01)):
        t._timesync_sent = send_wall
        wall[0] = reply_wall
        t._feed(enc(m.MAVLink_timesync_message(int(sim_s * 1e9), int(send_wall * 1e9))))
    assert t.counters["timesync_replies"] == 2
    assert t.counters["sim_lag_growth_ms"] == 400
    assert t.counters["setpoint_delay_growth_ms"] == 400
    assert any("firmware ArduPilot 4.7.0-dev" in e for e in events)


def test_truth_falls_back_to_global_position_without_sim_state():
    m, enc = _encoder()
    wall = [10.0]
    t = sitl.SitlTruth("b1", 1, "127.0.0.1", 1, lat_deg=-33.85, lon_deg=151.30, wall=lambda: wall[0])
    t._m, t._codec = t._mav()
    t._feed(enc(m.MAVLink_global_position_int_message(12_000, int(-33.8501 * 1e7), int(151.3002 * 1e7),
                                                       0, 0, 150, -200, 0, 0)))
    assert t.truth_source == "GLOBAL_POSITION_INT"
    assert t.state.velocity_ne(t.config.boat) == pytest.approx((1.5, -2.0))
    assert t.sim_elapsed_s(10.0) == 0.0          # its time_boot_ms is the clock while no SYSTEM_TIME comes
    wall[0] = 11.0
    t._feed(enc(m.MAVLink_global_position_int_message(13_000, 0, 0, 0, 0, 0, 0, 0, 0)))
    assert t.sim_elapsed_s(11.0) == pytest.approx(1.0)


def test_clock_follows_the_slowest_sitl_and_waits_for_all():
    class Fake:
        def __init__(self):
            self.t = None

        def sim_elapsed_s(self, wall):
            return self.t

    a, b = Fake(), Fake()
    clock = sitl.SitlClock([a, b], 1.0, max_step_s=0.25, wall=lambda: 0.0)
    a.t = 5.0
    assert clock.tick() == 0.0 and clock.now_s() == 0.0        # b has not sent its time yet
    b.t = 0.2
    assert clock.tick() == pytest.approx(0.2)
    b.t = 3.0
    assert clock.tick() == pytest.approx(0.25) and clock.lag_s == pytest.approx(2.55)
    b.t = 0.1                                                     # never backwards
    assert clock.tick() == 0.0 and clock.now_s() == pytest.approx(0.45)


# ---------------------------------------------------------------------------- processes
def test_fleet_stops_each_process_group_even_when_sigterm_is_ignored(tmp_path):
    script = tmp_path / "stubborn.sh"
    script.write_text("#!/bin/sh\ntrap '' TERM\nsleep 60 &\necho $! > child.pid\nwait\n")
    script.chmod(0o755)
    fleet = sitl.SitlFleet()
    with fleet:
        s = fleet.start("b1", 0, [str(script)], tmp_path)
        deadline = time.monotonic() + 5
        while not ((s.cwd / "child.pid").exists() and (s.cwd / "child.pid").read_text().strip()) \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        child = int((s.cwd / "child.pid").read_text())
        assert os.getpgid(s.popen.pid) == s.popen.pid != os.getpgid(0)   # its own process group
        codes = fleet.stop(grace_s=0.5)
    assert codes == {"b1": -signal.SIGKILL}
    deadline = time.monotonic() + 3
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(s.popen.pid) and not _alive(child)


def test_two_boats_on_the_standin(tmp_path, monkeypatch):
    """The whole backend against the stand-in: SITLs started by their command line, daemons on the
    first TCP port, the world's truth on the second, parameters set, misses judged on TRUE positions,
    and every process gone afterwards."""
    from lab.loopback import RunSpec
    from mav_bridge.config import load_team

    standin = ROOT / "tests" / "sitl_standin.py"
    tree = _fake_tree(tmp_path / "ardupilot", f"#!/bin/sh\nexec {sys.executable} {standin} \"$@\"\n")
    mark = tmp_path / "standins.jsonl"
    monkeypatch.setenv("SITL_STANDIN_MARK", str(mark))
    site = tmp_path / "site"
    site.mkdir()
    (site / "site.geojson").write_text((DEMO / "site.geojson").read_text())
    text = (DEMO / "team.toml").read_text()
    text = text[:text.index('[[boat]]\nid = "b3"')] + text[text.index("[mock]"):]
    text = text.replace("intruder_start = [151.3014, -33.8491]", "intruder_start = [151.3012, -33.8494]")
    (site / "team.toml").write_text(text + "\n[autopilot_params]\nWP_SPEED = 3.0\n")
    team = load_team(site / "team.toml")
    base = tomllib.loads((site / "team.toml").read_text())

    class Status:
        def update(self, text):
            pass

    spec = RunSpec("straight", "certified", tmp_path / "run")
    build = sitl.find_build({"ARDUPILOT_DIR": str(tree)})
    raw = sitl.run_world(spec, team, base, 8.0, 60.0, Status(), build=build, first_instance=310)
    backend = raw["backend"]
    print(json.dumps(backend, indent=1))
    (intruder,) = raw["results"]["intruders"]
    assert intruder["outcome"] in ("intercepted", "escaped")
    trace = [json.loads(line) for line in raw["trace_path"].read_text().splitlines() if line.strip()]
    assert trace[-1]["boats"]["b1"][4] == "GUIDED" and trace[-1]["boats"]["b2"][5] is True
    # the miss is judged on the boats' TRUE positions: the nearest boat's arc length at the crossing
    site_cfg = team.site
    rec = min(trace, key=lambda r: abs(r["t_s"] - intruder["t_cross_s"]))
    c = [float(site_cfg.s_of_lonlat(b[0], b[1])) for b in rec["boats"].values()]
    assert intruder["miss_m"] == pytest.approx(min(abs(intruder["s_cross_m"] - x) for x in c), abs=2.0)
    # wiring: each daemon on its SITL's first port, each SITL started as SITL is, at its boat's start
    run_team = tomllib.loads(raw["team_path"].read_text())
    ports = {b["id"]: b["autopilot"] for b in run_team["boat"]}
    assert ports == {bid: f"tcp:127.0.0.1:{sitl.sitl_ports(n)[0]}" for bid, n in backend["instances"].items()}
    started = [json.loads(line) for line in mark.read_text().splitlines()]
    assert len(started) == 2
    argv = {tuple(s["argv"][s["argv"].index("-I") + 1:s["argv"].index("-I") + 4]) for s in started}
    inst = backend["instances"]
    assert argv == {(str(inst["b1"]), "--sysid", "1"), (str(inst["b2"]), "--sysid", "2")}
    assert backend["truth_source"] == ["GLOBAL_POSITION_INT"] and backend["firmware"] == ["4.7.0-dev"]
    log = (spec.folder / "mock.log").read_text()
    assert log.count("parameters set: WP_SPEED 3, SIM_WAVE_ENABLE 0, SIM_WIND_SPD 0") == 2, log
    assert raw["results"]["harness"]["setpoint_delay_growth_s"] is not None
    assert set(backend["sitl_exit_codes"].values()) <= {0, -signal.SIGTERM}
    gone = [name for name, pid in backend["pids"].items() if _alive(pid)]
    assert not gone, f"still running after the run: {gone}"


def test_sigterm_stops_every_sitl_daemon_and_world(tmp_path):
    """``demo --backend sitl`` on the stand-in, SIGTERM once the SITLs run: exit 143 and no process left."""
    import psutil

    standin = ROOT / "tests" / "sitl_standin.py"
    tree = _fake_tree(tmp_path / "ardupilot", f"#!/bin/sh\nexec {sys.executable} {standin} \"$@\"\n")
    mark = tmp_path / "standins.jsonl"
    env = {**os.environ, "ARDUPILOT_DIR": str(tree), "SITL_STANDIN_MARK": str(mark)}
    demo = subprocess.Popen([sys.executable, "-m", "lab", "demo", str(DEMO), "--backend", "sitl", "--no-compare",
                             "--attacker", "greedy", "--speedup", "4", "--out", str(tmp_path / "out")],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = {}
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not mark.exists() or len(mark.read_text().splitlines()) < 3
                                               or len(seen) < 3 + 3 + 1):
            seen.update({p.pid: p for p in psutil.Process(demo.pid).children(recursive=True)})
            time.sleep(0.1)
        assert len(seen) >= 7, f"expected 3 SITLs, 3 daemons and the world, saw {len(seen)}"
        demo.send_signal(signal.SIGTERM)
        out = demo.communicate(timeout=20)[0]
    finally:
        if demo.poll() is None:
            demo.kill()
        for p in seen.values():
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                p.kill()
    assert demo.returncode == 143, out
    assert "interrupted; every process stopped" in out
    left = []
    for p in seen.values():
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                left.append(p.pid)
        except psutil.NoSuchProcess:
            pass
    assert not left, f"still running after SIGTERM: {left}"


# ---------------------------------------------------------------------------- the real thing
def _real_build():
    try:
        return sitl.find_build()
    except UsageError as exc:
        return str(exc)


@pytest.mark.sitl
def test_two_real_sitl_boats_end_to_end(tmp_path, request):
    """Two ArduPilot SITL motor boats, their daemons and the world, one intrusion: the boats arm in
    GUIDED, the world reads the simulator's truth (SIM_STATE) and the firmware, the intruder's outcome
    is judged, and every SITL process is gone afterwards. About 2 minutes at 1x."""
    build = _real_build()
    if isinstance(build, str):
        pytest.skip(f"no ArduPilot SITL build here ({build})")
    if "sitl" not in (request.config.getoption("-m") or ""):
        pytest.skip(f"real SITL test (build at {build.root}): about 2 minutes, select it with -m sitl")
    from lab.loopback import RunSpec
    from mav_bridge.config import load_team

    site = tmp_path / "site"
    site.mkdir()
    src = ROOT / "configs" / "sydney-heads-sitl"
    (site / "site.geojson").write_text((src / "site.geojson").read_text())
    text = (src / "team.toml").read_text()
    cut = text.index('[[boat]]\nid = "b3"')
    text = text[:cut] + text[text.index("[mock]"):]
    (site / "team.toml").write_text(text)
    team = load_team(site / "team.toml")
    base = tomllib.loads((site / "team.toml").read_text())

    class Status:
        def update(self, text):
            pass

    spec = RunSpec("straight", "certified", tmp_path / "run")
    raw = sitl.run_world(spec, team, base, 1.0, 150.0, Status(), build=build)
    backend = raw["backend"]
    print(json.dumps(backend, indent=1))
    (intruder,) = raw["results"]["intruders"]
    assert intruder["outcome"] in ("intercepted", "escaped")
    assert backend["truth_source"] == ["SIM_STATE"]
    assert backend["firmware"] and backend["firmware"][0][0].isdigit()
    assert raw["t_go_s"] is not None
    gone = [name for name, pid in backend["pids"].items() if _alive(pid)]
    assert not gone, f"still running after the run: {gone}"
