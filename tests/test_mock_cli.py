"""`usv-intercept mock`: bad arguments exit 2 with one line; SIGINT/SIGTERM exit 0 with the ports freed;
--exit-when-done writes results, trace and tlogs."""

import json
import selectors
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mock_site import demo_team_on_free_ports


@pytest.fixture
def team(tmp_path):
    return demo_team_on_free_ports(tmp_path)


def _mock(*args):
    return [sys.executable, "-m", "lab", "mock", *map(str, args)]


def _main_in_process(capsys, *args):
    """Run the real dispatcher in this process (no interpreter start-up per case)."""
    from lab.cli import main
    rc = main(["mock", *map(str, args)])
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("extra,needle", [
    (["--attacker", "bogus"], "--attacker 'bogus' is not a policy (choose from straight, greedy, slide"),
    (["--speedup", "-1"], "--speedup"),
    (["--partition", "zz@1-2"], "unknown links ['zz']"),
    (["--link-cut", "b1@5-1"], "T0 <= T1"),
    (["--t-max", "0"], "--t-max"),
])
def test_bad_arguments_exit_2_with_one_line(team, capsys, extra, needle):
    rc, err = _main_in_process(capsys, team[0], *extra)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


def test_missing_team_file_and_bad_faults_key(team, tmp_path, capsys):
    rc, err = _main_in_process(capsys, tmp_path / "nope.toml")
    assert rc == 2 and len(err.strip().splitlines()) == 1
    faults = tmp_path / "faults.toml"
    faults.write_text("[radio]\nlos = 0.1\n")
    rc, err = _main_in_process(capsys, team[0], "--faults", faults)
    line = err.strip()
    assert rc == 2 and "radio.los" in line and str(faults) in line and "\n" not in line


def test_help_names_the_ground_station_ports_choices_defaults_and_units(capsys):
    from lab.cli import main
    with pytest.raises(SystemExit):
        main(["mock", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for needle in ("--speedup X", "--tlog-dir DIR", "--attacker POLICY", "straight, greedy, slide, feint, waypoints, random",
                   "TCP 5762 + 10 N and 5763 + 10 N", "mavproxy.py --master tcp:127.0.0.1:5762", "--gcs-tcp-base PORT",
                   "(default: 5762;", "(default 0)"):
        assert needle in out, needle


def test_start_up_lines_say_how_a_ground_station_connects(team):
    path, _ = team
    proc = subprocess.Popen(_mock(path, "--speedup", 5, "--gps-lock", 1, "--gcs-tcp-base", 0), stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True)
    try:
        seen = "".join(_wait_line(proc, "SIGINT/SIGTERM to stop"))
        lines = [ln for ln in seen.splitlines() if "ground stations: tcp 127.0.0.1:" in ln]
        assert len(lines) == 3 and all("mavproxy.py --master tcp:127.0.0.1:" in ln for ln in lines), seen
        port = int(lines[0].split("--master tcp:127.0.0.1:")[1].split(";")[0])
        with socket.create_connection(("127.0.0.1", port), timeout=5) as c:
            c.settimeout(5)
            assert c.recv(4096)                  # telemetry flows on the ground-station port
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        proc.stderr.close()


def test_bad_arguments_exit_2_from_the_console_script(team):
    """The same through a real process (the installed entry point path)."""
    p = subprocess.run(_mock(team[0], "--attacker", "bogus"), capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1


def _wait_line(proc, needle, timeout_s=30):
    sel = selectors.DefaultSelector()
    sel.register(proc.stderr, selectors.EVENT_READ)
    seen = []
    t_end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < t_end:
            if not sel.select(0.2):
                continue
            line = proc.stderr.readline()
            if not line:
                break
            seen.append(line)
            if needle in line:
                return seen
    finally:
        sel.close()
    raise AssertionError(f"no {needle!r} in the mock's log within {timeout_s} s: {''.join(seen)[-2000:]}")


def _port_free(port):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))          # no SO_REUSEADDR: fails if anything still holds it
        return True
    except OSError:
        return False
    finally:
        s.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_exits_0_and_frees_every_port(team, sig):
    path, ports = team
    proc = subprocess.Popen(_mock(path, "--speedup", 5, "--gps-lock", 1), stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True)
    try:
        _wait_line(proc, "SIGINT/SIGTERM to stop")
        assert not any(_port_free(p) for p in ports), "the mock should hold every port while running"
        proc.send_signal(sig)
        rc = proc.wait(20)
        rest = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        proc.stderr.close()
    assert rc == 0, rest
    assert "world: stopped (signal)" in rest
    assert all(_port_free(p) for p in ports)


def test_exit_when_done_writes_results_trace_and_tlogs(team, tmp_path):
    path, _ = team
    out = tmp_path / "out"
    p = subprocess.run(_mock(path, "--speedup", 20, "--gps-lock", 1, "--intruder-go", "immediate",
                             "--attacker", "straight", "--results", out / "results.json", "--trace",
                             out / "trace.jsonl", "--tlog-dir", out / "tlogs", "--exit-when-done", "--t-max", 200),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "results.json").read_text())
    rec = res["intruders"][0]
    assert rec["outcome"] in ("intercepted", "escaped") and rec["miss_m"] >= 0
    assert set(res["boats"]) == {"b1", "b2", "b3"} and set(res["radio"]) >= {"b1", "b2", "b3", "intruder"}
    trace = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines()]
    assert trace[-1]["t_s"] >= rec["t_cross_s"]
    assert sorted(trace[0]["boats"]) == ["b1", "b2", "b3"]
    assert sorted(f.name for f in (out / "tlogs").iterdir()) == ["b1.tlog", "b2.tlog", "b3.tlog"]
    assert "reached S" in p.stderr and "every intruder decided" in p.stderr


def test_documented_faults_file_example_loads(team, tmp_path):
    """The faults file example in docs/INTERFACES.md ("Mock") is valid and means what it says."""
    import argparse
    import math

    from mav_bridge.config import load_team
    from sitl_mock.cli import add_arguments, build_world_config, load_faults

    doc = (Path(__file__).resolve().parent.parent / "docs" / "INTERFACES.md").read_text()
    section = doc[doc.index("## Mock"):]
    example = section[section.index("```toml") + len("```toml"):]
    example = example[:example.index("```")]
    faults = tmp_path / "faults.toml"
    faults.write_text(example)
    parser = argparse.ArgumentParser()
    add_arguments(parser, "mock")
    args = parser.parse_args([str(team[0]), "--faults", str(faults), "--partition", "b1/b2@5-"])
    cfg = build_world_config(load_team(team[0]), args, load_faults(faults))
    assert cfg.radio_default.loss == 0.05 and cfg.radio_default.latency_s == 0.05
    b2 = cfg.radio_links["b2"]
    assert (b2.loss, b2.jitter_s, b2.start_s, b2.end_s) == (0.5, 0.02, 60.0, 90.0)
    assert [p.groups for p in cfg.partitions] == [(("b1", "b2"), ("b3",)), (("b1",), ("b2",))]
    assert cfg.partitions[1].end_s == math.inf
    boats = {b.id: b for b in cfg.boats}
    assert boats["b1"].gps_noise_m == 3.0 and boats["b2"].gps_noise_m == 0.0
    assert boats["b3"].link_cuts == ((40.0, 45.0),)
    assert boats["b1"].boat.max_speed_m_s == 10.0 and boats["b1"].boat.max_accel_m_s2 == 1.0


def test_flavour_override_and_listening_daemons(team, tmp_path):
    """--flavour applies to every boat; a daemon that listens (udpin) gets the autopilot's and the radio's
    traffic sent to it instead."""
    import argparse

    from mav_bridge.config import load_team
    from sitl_mock.cli import add_arguments, build_world_config

    path, ports = team
    text = path.read_text().replace(f'autopilot = "udpout:127.0.0.1:{ports[0]}"',
                                    f'autopilot = "udpin:127.0.0.1:{ports[0]}"')
    text = text.replace(f'team_link = "udpout:127.0.0.1:{ports[1]}"', f'team_link = "udpin:127.0.0.1:{ports[1]}"')
    path.write_text(text)
    parser = argparse.ArgumentParser()
    add_arguments(parser, "mock")
    cfg = build_world_config(load_team(path), parser.parse_args([str(path), "--flavour", "px4"]), {})
    b1, b2 = cfg.boats[0], cfg.boats[1]
    assert {b.flavour for b in cfg.boats} == {"px4"}
    assert (b1.autopilot_port, b1.udpout) == (0, ("127.0.0.1", ports[0]))
    assert (b1.team_port, b1.team_peer) == (0, ("127.0.0.1", ports[1]))
    assert (b2.autopilot_port, b2.udpout, b2.team_peer) == (ports[2], None, None)
