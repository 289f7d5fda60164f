"""Benchmarks of the guidance daemon (numbers only, not tests).

Run: .venv/bin/python benchmarks/bench_daemon.py [--seconds S] [--boats 5,10,20,30,50] [--only latency|scale]

1. ``latency``: one daemon process in real time (``--clock-scale 1``) against a
   minimal autopilot in this process that sends GLOBAL_POSITION_INT at 10 Hz
   (absolute schedule) and HEARTBEAT at 1 Hz, armed in GUIDED. Measured here,
   with ``time.perf_counter`` on both ends of loopback UDP:
   - latency: a GLOBAL_POSITION_INT leaving the autopilot -> the first
     SET_POSITION_TARGET_GLOBAL_INT arriving after it (median, p99);
   - setpoint period jitter at 10 Hz: |interval - 100 ms| (median, p99, max);
   - CPU of the daemon process (psutil user+system over the window / wall).
   The daemon's own view (fix arrival -> setpoint sent, tick jitter, missed
   periods) is read from its exit log line.
2. ``scale`` (issue 17, point 3): a team of n = 5, 10, 20, 30, 50 boats (``--boats``) on the
   default site, sydney-heads (L = 1866.7 m holds 50 boats: n * min_spacing_m = 250 m, static-barrier
   starts 37.3 m apart), its threat and team values, a team file generated for n boats and a faults
   file that sends a new intruder 1-2 s after each outcome (a live track all through the window, the
   daemons' dearest state). One mock world (``usv-intercept mock``'s own argument parser and world
   builder, run on a thread of this process so that its counters can be restarted at the window's
   start; its radio coalesces each boat's datagrams for ``--coalesce-ms``) and one daemon process per
   boat, at 1x (``--speed``). Once every boat is armed in GUIDED and ``--settle-s`` more have passed,
   both sides restart their counters (daemons: SIGUSR1) and the window runs ``--seconds`` (60).
   Printed per n: setpoint gaps beyond the 0.5 s tolerance as the daemons and as the autopilots saw
   them, late ticks (> half a period), CPU per daemon and of the mock's thread, RSS per daemon, the
   mock's harness check (setpoint delay growth <= 0.25 s and clock lag <= 1 s in the window, the
   limits of ``lab.cmd_faults.harness_ok``), the load average, a bare 10 Hz ticker beside them (how
   often the machine stalls any sleeper), and the team's CPU demand at 10 Hz (CPU per daemon period
   times 10 n, plus the mock's CPU per simulated second), and how many of the machine's busy cores
   were others' work. The kernel's autogroup scheduler shares the CPU among sessions, not processes:
   each daemon runs in a session of its own (a boat is a computer of its own; ``lab.sitl`` starts its
   daemons so too), the mock world in this one. Real time: every boat engaged, no gap beyond
   tolerance on either side, harness held, >= 95 % of the 10 Hz periods run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import pathlib
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time

import psutil
from pymavlink.dialects.v20 import common as mav2

ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:        # the scale runs' in-process mock world: this tree's, like the daemons'
    sys.path.insert(0, str(ROOT))
LON0, LAT0 = 151.20, -33.90


def _ll(x_m, y_m):
    return (LON0 + x_m / (111_320.0 * math.cos(math.radians(LAT0))), LAT0 + y_m / 110_574.0)


def _free_udp_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def write_site(folder: pathlib.Path, n_boats: int, ports: list[tuple[int, int]], *, length_m=None):
    """A straight S (100 m per boat, at least 600 m) with water to the north; a team of n boats."""
    folder.mkdir(parents=True, exist_ok=True)
    L = length_m or max(600.0, 100.0 * n_boats)
    p1, p2 = _ll(0, 0), _ll(L, 0)
    ring = [p1, p2, _ll(L, 500), _ll(0, 500), p1]
    gj = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"role": "water"},
         "geometry": {"type": "Polygon", "coordinates": [[list(p) for p in ring]]}},
        {"type": "Feature", "properties": {"role": "guarded"},
         "geometry": {"type": "LineString", "coordinates": [list(p1), list(p2)]}}]}
    (folder / "site.geojson").write_text(json.dumps(gj))
    lines = ["[site]", 'geojson = "site.geojson"', "[threat]", "v_i_m_s = 7.5", "eps_m = 20.0",
             "[team]", "v_r_m_s = 5.0", 'law = "certified"', 'engage = "auto"', ""]
    for i, (ap, tl) in enumerate(ports, start=1):
        lines += ["[[boat]]", f'id = "b{i}"', f"sysid = {i}", f'autopilot = "udpout:127.0.0.1:{ap}"',
                  f'team_link = "udpout:127.0.0.1:{tl}"', ""]
    lon, lat = _ll(L / 2, 400.0)
    lines += ["[mock]", 'attacker = "greedy"', f"intruder_start = [{lon:.7f}, {lat:.7f}]"]
    (folder / "team.toml").write_text("\n".join(lines))
    return folder / "team.toml"


#: niceness of the processes under test (``--nice``): on a shared machine the other users' load
#: otherwise decides whether a 10 Hz tick is late; on a boat, run the daemon with a raised priority
NICE = 0


def _preexec():
    if NICE:
        os.nice(NICE)


def _daemon(team: pathlib.Path, boat: str, log: pathlib.Path, scale: float = 1.0, *,
            own_session: bool = False) -> subprocess.Popen:
    """One daemon process; ``own_session``: in a session of its own, as ``lab.sitl`` starts them (the
    kernel's autogroup scheduler shares the CPU among sessions: a team in one session gets one share)."""
    with open(log, "w") as err:
        return subprocess.Popen([sys.executable, "-m", "mav_bridge", "daemon", str(team), "--boat", boat,
                                 "--clock-scale", str(scale)], stdout=subprocess.DEVNULL, stderr=err,
                                cwd=ROOT, preexec_fn=_preexec, start_new_session=own_session)


def _exit_summary(log: pathlib.Path, event: str = "exit") -> dict:
    """The key=value fields of the daemon's last ``event=exit`` (or ``event=stats``) log line."""
    for line in reversed(log.read_text().splitlines()):
        if f"event={event}" in line:
            return {k: _num(v) for k, v in re.findall(r"(\w+)=(\S+)", line)}
    return {}


def _num(v):
    try:
        return float(v)
    except ValueError:
        return v


def _q(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else math.nan


# -- 1. latency and jitter ---------------------------------------------------------------
class MiniAutopilot(asyncio.DatagramProtocol):
    """ArduPilot-like enough for the daemon: armed, GUIDED, positions at 10 Hz, ACKs."""

    def __init__(self, sysid: int, lon: float, lat: float):
        self.mav = mav2.MAVLink(None, sysid, 1)
        self.lon, self.lat = lon, lat
        self.peer = None
        self.sent_pos: list[float] = []
        self.got_sp: list[float] = []

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        t = time.perf_counter()
        self.peer = addr
        for m in self.mav.parse_buffer(data) or []:
            if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
                self.got_sp.append(t)
            elif m.get_type() == "COMMAND_LONG":
                self.send(self.mav.command_ack_encode(m.command, 0))

    def send(self, msg):
        if self.peer is not None:
            self.transport.sendto(msg.pack(self.mav), self.peer)
            self.mav.seq = (self.mav.seq + 1) % 256

    async def run(self, seconds: float):
        t0 = time.perf_counter()
        k = 0
        while time.perf_counter() - t0 < seconds:
            if k % 10 == 0:
                self.send(self.mav.heartbeat_encode(11, 3, 129 | 80, 15, 4))
            self.lat += 1e-7
            if self.peer is not None:
                self.sent_pos.append(time.perf_counter())
            self.send(self.mav.global_position_int_encode(int(1000 * (time.perf_counter() - t0)),
                                                          int(self.lat * 1e7), int(self.lon * 1e7), 0, 0,
                                                          11, 0, 0, 0))
            k += 1
            await asyncio.sleep(max(0.0, t0 + k * 0.1 - time.perf_counter()))


async def _latency_run(seconds: float, tmp: pathlib.Path) -> dict:
    loop = asyncio.get_running_loop()
    lon, lat = _ll(300.0, 0.5)
    ap = MiniAutopilot(1, lon, lat)
    transport, _ = await loop.create_datagram_endpoint(lambda: ap, local_addr=("127.0.0.1", 0))
    ap_port = transport.get_extra_info("sockname")[1]
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    team = write_site(tmp / "lat", 1, [(ap_port, sink.getsockname()[1])])
    log = tmp / "lat.log"
    proc = _daemon(team, "b1", log)
    ps = psutil.Process(proc.pid)
    warm = 4.0          # imports, first heartbeat, engagement, phase lock
    runner = asyncio.ensure_future(ap.run(warm + seconds))
    await asyncio.sleep(warm)
    c0, w0 = ps.cpu_times(), time.perf_counter()
    n_pos0, n_sp0 = len(ap.sent_pos), len(ap.got_sp)
    await runner
    c1, w1 = ps.cpu_times(), time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    t_sig = time.perf_counter()
    rc = proc.wait(10)
    exit_s = time.perf_counter() - t_sig
    transport.close()
    sink.close()
    sp = ap.got_sp[n_sp0:]
    lat_ms = []
    j = 0
    for t in ap.sent_pos[n_pos0:]:
        while j < len(sp) and sp[j] < t:
            j += 1
        if j < len(sp):
            lat_ms.append(1e3 * (sp[j] - t))
    iv = [1e3 * (b - a) for a, b in zip(sp, sp[1:])]
    dev = [abs(x - 100.0) for x in iv]
    cpu = (c1.user + c1.system - c0.user - c0.system) / (w1 - w0)
    return {"latency_ms_median": statistics.median(lat_ms), "latency_ms_p99": _q(lat_ms, 0.99),
            "period_ms_median": statistics.median(iv), "jitter_ms_median": statistics.median(dev),
            "jitter_ms_p99": _q(dev, 0.99), "jitter_ms_max": max(dev), "setpoints": len(sp),
            "cpu_fraction": cpu, "sigterm_exit_s": exit_s, "rc": rc, "daemon": _exit_summary(log)}


def bench_latency(seconds: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        return asyncio.run(_latency_run(seconds, pathlib.Path(d)))


# -- 2. how many boats in real time --------------------------------------------------------
#: the team sizes of the scale table (``--boats`` picks others)
SCALE_BOATS = (5, 10, 20, 30, 50)
#: the site of the scale runs: the default site holds 50 boats (n * min_spacing_m = 250 m <= L = 1866.7 m;
#: the static-barrier start points are L / n = 37.3 m apart, each boat's standoff line in the water)
SCALE_SITE = ROOT / "configs" / "sydney-heads"
#: the mock's harness check (lab.cmd_faults.harness_ok, sitl_mock.world.OVERLOAD_DELAY_S): in the window
#: the autopilots' setpoint delay grew by at most this much, and the world's clock lost at most this much
HARNESS_DELAY_LIMIT_S = 0.25
HARNESS_CLOCK_LAG_LIMIT_S = 1.0
#: wall seconds between the last boat's engagement and the window (``--settle-s``)
SETTLE_S = 5.0
#: the mock radio gathers the datagrams for one boat during this many wall seconds into one
#: (sitl_mock.radio.RadioHub.coalesce_s; ``--coalesce-ms``, 0 = off): n (n - 1) sends a publish round
#: otherwise, 17,000 a second at 50 boats
RADIO_COALESCE_S = 0.01

#: a bare asyncio 10 Hz ticker, run beside the daemons as a control: how often the machine itself
#: stalls a sleeping process by more than half a period (other users' load, VM scheduling)
_PROBE = """
import asyncio, sys, time
async def main(seconds):
    t0 = time.monotonic(); late = 0; k = 0
    while time.monotonic() - t0 < seconds:
        k += 1
        target = t0 + k * 0.1
        await asyncio.sleep(max(0.0, target - time.monotonic()))
        late += (time.monotonic() - target) > 0.05
    print(late, k)
asyncio.run(main(float(sys.argv[1])))
"""


def write_scale_team(folder: pathlib.Path, n_boats: int, ports: list[tuple[int, int]], *,
                     law: str = "certified") -> pathlib.Path:
    """The default site (``configs/sydney-heads``: its geometry, threat and team values) with ``n_boats``
    boats engaging by themselves, and a faults file that sends a new intruder 1-2 s after each outcome,
    so that the boats answer a live track through the whole window (the daemons' most expensive state)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "site.geojson").write_text((SCALE_SITE / "site.geojson").read_text())
    (folder / "faults.toml").write_text("[soak]\nrespawn = true\ndelay_s = [1.0, 2.0]\nmin_distance_m = 600.0\n")
    lines = ["[site]", 'geojson = "site.geojson"', "[threat]", "v_i_m_s = 15.0", "eps_m = 20.0",
             "[team]", "v_r_m_s = 10.0", f'law = "{law}"', 'engage = "auto"', ""]
    for i, (ap, tl) in enumerate(ports, start=1):
        lines += ["[[boat]]", f'id = "b{i}"', f"sysid = {i}", f'autopilot = "udpout:127.0.0.1:{ap}"',
                  f'team_link = "udpout:127.0.0.1:{tl}"', ""]
    lines += ["[mock]", 'attacker = "greedy"', "intruder_start = [151.2950, -33.8310]", 'faults = "faults.toml"', ""]
    (folder / "team.toml").write_text("\n".join(lines))
    return folder / "team.toml"


def _mock_world(team: pathlib.Path, log_path: pathlib.Path, speed: float = 1.0):
    """The mock world of ``usv-intercept mock TEAM --speedup SPEED --gps-lock 1 --no-gcs-tcp`` (the same
    argument parser and world builder), run on a thread of this process so that its autopilots'
    counters can be restarted and read at the window's edges."""
    import logging

    from mav_bridge.config import load_team
    from sitl_mock import cli as mock_cli
    from sitl_mock.harness import BackgroundWorld
    from sitl_mock.teamfile import load_mock

    parser = argparse.ArgumentParser()
    mock_cli.add_arguments(parser, "mock")
    args = parser.parse_args([str(team), "--speedup", f"{speed:g}", "--gps-lock", "1", "--no-gcs-tcp"])
    team_cfg = load_team(team)
    mock = load_mock(team_cfg)
    args.faults = mock.faults
    config = mock_cli.build_world_config(team_cfg, args, mock_cli.load_faults(args.faults), mock)
    log = logging.getLogger(f"bench_daemon.mock.{log_path.stem}")
    log.propagate = False
    log.setLevel(logging.INFO)
    log.addHandler(logging.FileHandler(log_path))
    bw = BackgroundWorld(config, log=log)
    bw.world.hub.coalesce_s = RADIO_COALESCE_S
    return bw


def _window_start(world) -> dict:
    """Restart every autopilot's window counters; the clock's stall lag so far."""
    for ap in world.autopilots.values():
        ap.restart_window()
    return {"clock_lag_s": float(getattr(world.clock, "lag_s", 0.0))}


def _window_end(world, tol_s: float) -> dict:
    """The autopilots' view of the window: gaps beyond ``tol_s``, delay growth, modes."""
    aps = world.autopilots.values()
    return {"ap_gaps": sum(sum(1 for g in ap.setpoint_gaps_long_s if g > tol_s) for ap in aps),
            "ap_gap_max_s": max(ap.counters["setpoint_gap_max_ms"] for ap in aps) / 1e3,
            "delay_growth_s": max(ap.counters["setpoint_delay_growth_ms"] for ap in aps) / 1e3,
            "clock_lag_s": float(getattr(world.clock, "lag_s", 0.0)),
            "engaged": sum(1 for ap in aps if ap.armed and ap.mode in ("GUIDED", "OFFBOARD")),
            "intruders_decided": sum(1 for r in (world.actor.results() if world.actor else [])
                                     if r.get("outcome") is not None)}


def _thread_cpu_s(thread) -> float:
    """CPU seconds (user + system) of one thread of this process."""
    for t in psutil.Process().threads():
        if t.id == thread.native_id:
            return t.user_time + t.system_time
    return math.nan


def _machine_busy_s() -> float:
    """CPU seconds the whole machine has been busy (every process, every core; /proc/stat)."""
    t = psutil.cpu_times()
    return t.user + t.nice + t.system + getattr(t, "irq", 0.0) + getattr(t, "softirq", 0.0)


def _own_cpu_s() -> float:
    """CPU seconds of this process (the mock world's thread and the benchmark) and of its children."""
    me = psutil.Process()
    t = me.cpu_times()
    return t.user + t.system + sum(c.cpu_times().user + c.cpu_times().system for c in me.children(recursive=True))


def _wait(cond, timeout_s: float, step_s: float = 0.5) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(step_s)
    return cond()


def scale_law(n: int, law: str = "auto") -> tuple[str, str]:
    """The law of the n-boat team and why: ``auto`` is the site's certified law where the loader serves it
    in real time (mav_bridge.config.realtime: its several-intruder plan, at most 30 boats), else the
    paper's law, which the loader accepts on this convex site (what its refusal says to use)."""
    if law != "auto":
        return law, "asked"
    from mav_bridge.config import load_team
    from mav_bridge.errors import ConfigError

    with tempfile.TemporaryDirectory() as d:
        try:
            load_team(write_scale_team(pathlib.Path(d), n, [(1000 + i, 2000 + i) for i in range(n)]))
            return "certified", "the site's"
        except ConfigError as exc:
            text = str(exc).split("boat: ", 1)[-1]            # '<file>: boat: 50 boats with law ... : its plan ...'
            return "paper", f"the loader: {text.split(': ', 1)[0]}"


def _scale_run(n: int, seconds: float, tmp: pathlib.Path, *, settle_s: float = SETTLE_S, speed: float = 1.0,
               law: str = "auto") -> dict:
    """One mock world (this process) + ``n`` daemon processes at ``speed`` x real time (1: the real-time
    test; below 1 the team's CPU demand per period is measured on a machine too busy to give it real
    time); the window starts once every boat is armed in GUIDED and ``settle_s`` more have passed
    (counters restarted on both sides)."""
    ports = _free_udp_ports(2 * n)
    law, why = scale_law(n, law)
    team = write_scale_team(tmp / f"n{n}", n, list(zip(ports[0::2], ports[1::2])), law=law)
    tol_s = 0.5                                 # setpoint_gap_tolerance_s: the team file's default
    bw = _mock_world(team, tmp / f"mock{n}.log", speed)
    bw.start()
    procs, logs = [], [tmp / f"n{n}_b{i}.log" for i in range(1, n + 1)]
    try:
        t_launch = time.perf_counter()
        # each boat is a computer of its own: each daemon a session of its own (see _daemon)
        procs = [_daemon(team, f"b{i}", logs[i - 1], speed, own_session=True) for i in range(1, n + 1)]
        pss = [psutil.Process(p.pid) for p in procs]
        engaged = _wait(lambda: bw.call(lambda w: all(ap.armed and ap.mode == "GUIDED"
                                                       for ap in w.autopilots.values())), (60.0 + 3.0 * n) / min(speed, 1.0))
        startup_s = time.perf_counter() - t_launch
        time.sleep(settle_s)
        for p in procs:
            p.send_signal(signal.SIGUSR1)           # counters restart: the window is steady state only
        w_start = bw.call(_window_start)
        probe = subprocess.Popen([sys.executable, "-c", _PROBE, str(seconds)], stdout=subprocess.PIPE, text=True,
                                 preexec_fn=_preexec)
        c0 = [p.cpu_times() for p in pss]
        mc0, w0, m0, b0 = _thread_cpu_s(bw._thread), time.perf_counter(), _machine_busy_s(), _own_cpu_s()
        time.sleep(seconds)
        c1 = [p.cpu_times() for p in pss]
        mc1, w1, m1, b1 = _thread_cpu_s(bw._thread), time.perf_counter(), _machine_busy_s(), _own_cpu_s()
        rss = [p.memory_info().rss for p in pss]
        for p in procs:
            p.send_signal(signal.SIGUSR1)           # the window's counters
        w_end = bw.call(lambda w: _window_end(w, tol_s))
        load = os.getloadavg()
        time.sleep(0.5)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        rcs = []
        for p in procs:
            try:
                rcs.append(p.wait(15))
            except subprocess.TimeoutExpired:
                p.kill()
                rcs.append(p.wait())
        bw.stop()
    probe_late, probe_ticks = (int(v) for v in probe.communicate(timeout=30)[0].split())
    sums = [_exit_summary(lg, "stats") for lg in logs]
    cpu = [(b.user + b.system - a.user - a.system) / (w1 - w0) for a, b in zip(c0, c1)]
    gaps = [int(s.get("setpoint_gaps_over_tolerance", -1)) for s in sums]
    late = [int(s.get("late_ticks", -1)) for s in sums]
    periods = [int(s.get("periods", 0)) for s in sums]
    lag_s = w_end["clock_lag_s"] - w_start["clock_lag_s"]
    harness_ok = w_end["delay_growth_s"] <= HARNESS_DELAY_LIMIT_S and lag_s <= HARNESS_CLOCK_LAG_LIMIT_S
    ok = (engaged and w_end["engaged"] == n and all(g == 0 for g in gaps) and w_end["ap_gaps"] == 0 and harness_ok
          and all(p >= 0.95 * 10 * speed * seconds for p in periods) and all(rc == 0 for rc in rcs))
    # simulated seconds the mock kept up with; under half the window: its demand is not measurable
    sim_s = speed * (w1 - w0) - lag_s
    mock_demand = (mc1 - mc0) / sim_s if sim_s >= 0.5 * speed * (w1 - w0) else math.nan
    return {"n": n, "ok": ok, "law": law, "law_why": why, "seconds": seconds, "speed": speed, "startup_s": startup_s, "engaged": w_end["engaged"],
            "gaps_daemon": sum(max(g, 0) for g in gaps), "gaps_autopilot": w_end["ap_gaps"],
            "ap_gap_max_s": w_end["ap_gap_max_s"],
            "gap_max_daemon_s": max(float(s.get("setpoint_gap_max_s", math.nan)) for s in sums),
            "late_ticks": sum(max(x, 0) for x in late), "late_ticks_max": max(late),
            "periods": sum(periods), "periods_min": min(periods),
            "cpu_per_daemon_mean": statistics.mean(cpu), "cpu_per_daemon_max": max(cpu),
            # the team's demand at the full 10 Hz, whatever the machine gave it: CPU per period run
            "cpu_ms_per_period": 1e3 * sum(c * (w1 - w0) for c in cpu) / max(sum(periods), 1),
            "mock_cpu_s_per_sim_s": mock_demand,
            # the machine's CPU in the window, in cores: all of it, and what others used (not this team)
            "machine_cores_busy": (m1 - m0) / (w1 - w0),
            "others_cores": ((m1 - m0) - (b1 - b0)) / (w1 - w0),
            "cores_needed": sum(c * (w1 - w0) for c in cpu) / max(sum(periods), 1) * 10.0 * n + mock_demand,
            "cpu_mock": (mc1 - mc0) / (w1 - w0),
            "rss_mb_mean": statistics.mean(rss) / 2**20, "rss_mb_max": max(rss) / 2**20,
            "harness_ok": harness_ok, "delay_growth_s": w_end["delay_growth_s"], "clock_lag_s": lag_s,
            "intruders_decided": w_end["intruders_decided"],
            "jitter_ms_p99_max": max(float(s.get("tick_jitter_ms_p99", math.nan)) for s in sums),
            "load_avg": load, "probe_late": probe_late, "probe_ticks": probe_ticks, "rcs": sorted(set(rcs))}


def print_scale_row(r: dict) -> None:
    print(f"  n={r['n']:3d} {'OK  ' if r['ok'] else 'FAIL'} law {r['law']} ({r['law_why']}); gaps > 0.5 s: daemons {r['gaps_daemon']}, autopilots "
          f"{r['gaps_autopilot']} (longest {r['gap_max_daemon_s']:.2f} / {r['ap_gap_max_s']:.2f} s); late ticks "
          f"{r['late_ticks']} of {r['periods']} (control ticker {r['probe_late']} of {r['probe_ticks']}); "
          f"CPU/daemon {100 * r['cpu_per_daemon_mean']:.1f} % (max {100 * r['cpu_per_daemon_max']:.1f} %), "
          f"mock {100 * r['cpu_mock']:.1f} % ({r['cpu_ms_per_period']:.2f} ms CPU per daemon period: the team needs "
          f"{r['cores_needed']:.2f} cores at 10 Hz; the machine was busy {r['machine_cores_busy']:.2f} of "
          f"{os.cpu_count()} cores, {r['others_cores']:.2f} of them others' work); RSS/daemon {r['rss_mb_mean']:.1f} MB (max {r['rss_mb_max']:.1f}); "
          f"harness {'held' if r['harness_ok'] else 'FAILED'} (delay growth {r['delay_growth_s']:.2f} s, clock lag "
          f"{r['clock_lag_s']:.2f} s); engaged {r['engaged']}/{r['n']} after {r['startup_s']:.0f} s; "
          f"load {r['load_avg'][0]:.2f} {r['load_avg'][1]:.2f} {r['load_avg'][2]:.2f}", flush=True)


def bench_scale(seconds: float, boats: tuple[int, ...], speed: float = 1.0, settle_s: float = SETTLE_S,
                law: str = "auto") -> list[dict]:
    out = []
    for n in boats:
        with tempfile.TemporaryDirectory() as d:
            r = _scale_run(n, seconds, pathlib.Path(d), speed=speed, settle_s=settle_s, law=law)
        out.append(r)
        print_scale_row(r)
    return out


def _boat_list(text: str) -> tuple[int, ...]:
    try:
        ns = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--boats must be comma-separated integers (got {text!r})") from None
    if not ns or any(not 1 <= v <= 250 for v in ns):
        raise argparse.ArgumentTypeError(f"--boats: each team size must be in 1..250 (got {text!r})")
    return ns


def main(argv=None) -> int:
    global NICE, RADIO_COALESCE_S
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="measurement window per run (wall s; default 60)")
    ap.add_argument("--boats", type=_boat_list, default=",".join(map(str, SCALE_BOATS)), metavar="N,N,...",
                    help="team sizes of the scale runs (default: %(default)s)")
    ap.add_argument("--only", choices=("latency", "scale"), default=None)
    ap.add_argument("--coalesce-ms", type=float, default=1e3 * RADIO_COALESCE_S, metavar="MS",
                    help="scale runs: the mock radio gathers each boat's datagrams this long into one "
                         "(0 = off; default %(default)g)")
    ap.add_argument("--speed", type=float, default=1.0, metavar="X",
                    help="scale runs at X times real time (mock --speedup, daemons --clock-scale); below 1 the "
                         "CPU the team needs at 1x is measured where the machine cannot give it (default 1)")
    ap.add_argument("--law", choices=("auto", "certified", "paper"), default="auto",
                    help="scale runs: the team's law; auto = certified where the loader serves it in real time "
                         "(at most 30 boats), else paper (default auto)")
    ap.add_argument("--settle-s", type=float, default=SETTLE_S, metavar="S",
                    help="scale runs: wall seconds from the last boat's engagement to the window (default %(default)g)")
    ap.add_argument("--json", type=pathlib.Path, default=None, metavar="FILE", help="write every run's figures here")
    ap.add_argument("--nice", type=int, default=0,
                    help="niceness for the daemons (negative = higher priority; needs root)")
    args = ap.parse_args(argv)
    if not args.seconds > 0:
        ap.error(f"--seconds must be > 0 (got {args.seconds})")
    if not 0 <= args.settle_s <= 600:
        ap.error(f"--settle-s must be in [0, 600] (got {args.settle_s})")
    if not 0.05 <= args.speed <= 8:
        ap.error(f"--speed must be in [0.05, 8] (got {args.speed})")
    if not 0 <= args.coalesce_ms <= 100:
        ap.error(f"--coalesce-ms must be in [0, 100] (got {args.coalesce_ms})")
    NICE = args.nice
    RADIO_COALESCE_S = args.coalesce_ms / 1e3
    print(f"machine: {os.cpu_count()} CPUs, load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} at start; "
          f"processes under test at nice {NICE}")
    out = {}
    if args.only in (None, "latency"):
        r = out["latency"] = bench_latency(args.seconds)
        d = r["daemon"]
        print(f"latency (GLOBAL_POSITION_INT out -> setpoint in, loopback, {r['setpoints']} setpoints): "
              f"median {r['latency_ms_median']:.2f} ms, p99 {r['latency_ms_p99']:.2f} ms")
        print(f"setpoint period at 10 Hz: median {r['period_ms_median']:.2f} ms; jitter |dt - 100 ms| median "
              f"{r['jitter_ms_median']:.2f} ms, p99 {r['jitter_ms_p99']:.2f} ms, max {r['jitter_ms_max']:.2f} ms")
        print(f"CPU per daemon: {100 * r['cpu_fraction']:.1f} % of one core; SIGTERM -> exit {r['sigterm_exit_s']:.2f} s "
              f"(rc {r['rc']})")
        print(f"daemon's own view: fix -> setpoint median {d.get('latency_median_ms', math.nan):.2f} ms, "
              f"p99 {d.get('latency_p99_ms', math.nan):.2f} ms; tick jitter p99 "
              f"{d.get('tick_jitter_ms_p99', math.nan):.2f} ms; late ticks {d.get('late_ticks')}, "
              f"setpoint gaps beyond tolerance {d.get('setpoint_gaps_over_tolerance')}")
    if args.only in (None, "scale"):
        print(f"boats in real time on {SCALE_SITE.name} (one mock world + one daemon process per boat, {args.speed:g}x, "
              f"{args.seconds:g} s window once every boat is engaged; real time = no setpoint gap beyond 0.5 s at "
              "the daemons and at the autopilots, harness held, >= 95 % of the 10 Hz periods; radio coalescing "
              f"{1e3 * RADIO_COALESCE_S:g} ms):")
        rs = out["scale"] = bench_scale(args.seconds, args.boats, args.speed, args.settle_s, args.law)
        good = [r["n"] for r in rs if r["ok"]]
        print(f"largest N in real time: {max(good) if good else 0}")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
