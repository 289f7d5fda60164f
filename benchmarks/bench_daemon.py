"""Benchmarks of the guidance daemon (numbers only, not tests).

Run: .venv/bin/python benchmarks/bench_daemon.py [--seconds S] [--max-boats N] [--only latency|scale]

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
2. ``scale``: N boats = one ``usv-intercept mock`` process (N autopilots, radio
   hub, a greedy intruder) + N daemon processes, real time, for S seconds. A
   run keeps real time when, in the window (counters restarted with SIGUSR1),
   every daemon ran >= 95 % of its 10 Hz periods and missed (a tick later than
   half a period) at most 1 % of them. A bare asyncio 10 Hz ticker runs beside
   them as a control: on a shared machine it misses periods too (the machine
   stalls every process at once), so zero misses is not attainable there. N
   grows (1, 2, 3, 4, 6, 8, 10, 12, ...) until a run fails; prints the largest
   passing N with the CPU per daemon and the machine's load average.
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


def _daemon(team: pathlib.Path, boat: str, log: pathlib.Path, scale: float = 1.0) -> subprocess.Popen:
    with open(log, "w") as err:
        return subprocess.Popen([sys.executable, "-m", "mav_bridge", "daemon", str(team), "--boat", boat,
                                 "--clock-scale", str(scale)], stdout=subprocess.DEVNULL, stderr=err,
                                cwd=ROOT, preexec_fn=_preexec)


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

def _scale_run(n: int, seconds: float, tmp: pathlib.Path) -> dict:
    ports = _free_udp_ports(2 * n)
    team = write_site(tmp / f"n{n}", n, list(zip(ports[0::2], ports[1::2])))
    mock_log = tmp / f"mock{n}.log"
    with open(mock_log, "w") as err:
        mock = subprocess.Popen([sys.executable, "-m", "lab", "mock", str(team), "--speedup", "1", "--gps-lock", "1",
                                 "--results", str(tmp / f"res{n}.json")], stdout=subprocess.DEVNULL, stderr=err,
                                cwd=ROOT, preexec_fn=_preexec)
    time.sleep(1.5)
    logs = [tmp / f"n{n}_b{i}.log" for i in range(1, n + 1)]
    procs = [_daemon(team, f"b{i}", logs[i - 1]) for i in range(1, n + 1)]
    pss = [psutil.Process(p.pid) for p in procs]
    time.sleep(4.0 + 0.15 * n)     # start-up: imports, engagement
    for p in procs:
        p.send_signal(signal.SIGUSR1)           # counters restart: the window is steady state only
    probe = subprocess.Popen([sys.executable, "-c", _PROBE, str(seconds)], stdout=subprocess.PIPE, text=True,
                             preexec_fn=_preexec)
    c0 = [p.cpu_times() for p in pss]
    mc0 = psutil.Process(mock.pid).cpu_times()
    w0 = time.perf_counter()
    time.sleep(seconds)
    c1 = [p.cpu_times() for p in pss]
    mc1 = psutil.Process(mock.pid).cpu_times()
    w1 = time.perf_counter()
    for p in procs:
        p.send_signal(signal.SIGUSR1)           # the window's counters
    time.sleep(0.5)
    for p in procs:
        p.send_signal(signal.SIGTERM)
    rcs = [p.wait(10) for p in procs]
    mock.send_signal(signal.SIGTERM)
    try:
        mock.wait(10)
    except subprocess.TimeoutExpired:
        mock.kill()
    probe_late, probe_ticks = (int(v) for v in probe.communicate(timeout=30)[0].split())
    sums = [_exit_summary(lg, "stats") for lg in logs]
    cpu = [(b.user + b.system - a.user - a.system) / (w1 - w0) for a, b in zip(c0, c1)]
    missed = [int(s.get("late_ticks", -1)) for s in sums]
    jit = [float(s.get("tick_jitter_ms_p99", math.nan)) for s in sums]
    periods = [int(s.get("periods", 0)) for s in sums]
    ok = (all(0 <= m <= 0.01 * p for m, p in zip(missed, periods)) and all(p >= 0.95 * 10 * seconds for p in periods)
          and all(rc == 0 for rc in rcs))
    return {"n": n, "ok": ok, "missed": missed, "jitter_ms_p99_max": max(jit),
            "cpu_per_daemon_mean": statistics.mean(cpu), "cpu_mock": (mc1.user + mc1.system - mc0.user - mc0.system)
            / (w1 - w0), "latency_ms_median": [s.get("latency_median_ms") for s in sums],
            "load_avg_1min": os.getloadavg()[0], "periods": periods, "probe_late": probe_late,
            "probe_ticks": probe_ticks}


def bench_scale(seconds: float, max_boats: int) -> list[dict]:
    out = []
    with tempfile.TemporaryDirectory() as d:
        for n in [1, 2, 3, 4, 6, 8, 10, 12, 16, 20, 24, 32]:
            if n > max_boats:
                break
            r = _scale_run(n, seconds, pathlib.Path(d))
            out.append(r)
            print(f"  n={n:3d} {'OK  ' if r['ok'] else 'FAIL'} missed={sum(max(m, 0) for m in r['missed'])} "
                  f"of {sum(r['periods'])} periods (control ticker: {r['probe_late']} of {r['probe_ticks']}), "
                  f"jitter p99 max {r['jitter_ms_p99_max']:.1f} ms, CPU/daemon {100 * r['cpu_per_daemon_mean']:.1f} %, "
                  f"mock {100 * r['cpu_mock']:.1f} %, load {r['load_avg_1min']:.1f}", flush=True)
            if not r["ok"]:
                break
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="measurement window per run (wall s)")
    ap.add_argument("--max-boats", type=int, default=32)
    ap.add_argument("--only", choices=("latency", "scale"), default=None)
    ap.add_argument("--nice", type=int, default=0,
                    help="niceness for the daemons and the mock (negative = higher priority; needs root)")
    args = ap.parse_args(argv)
    global NICE
    NICE = args.nice
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (1 min) at start; "
          f"processes under test at nice {NICE}")
    if args.only in (None, "latency"):
        r = bench_latency(args.seconds)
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
        print("boats in real time (mock + N daemons, 10 Hz, <= 1 % ticks late by more than half a period in the window):")
        rs = bench_scale(args.seconds, args.max_boats)
        good = [r["n"] for r in rs if r["ok"]]
        print(f"largest N in real time: {max(good) if good else 0}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
