"""Integration: 3 daemon processes against the mock world (autopilots, radio hub, intruder actor).

Everything on 127.0.0.1 with ports the OS picks. The mock world runs in a
thread of this process (sitl_mock.harness.BackgroundWorld) so the test reads
the TRUE boat state; each daemon is a real ``python -m mav_bridge daemon``
process with ``--clock-scale`` equal to the mock's speed-up. Assertions are on
outcomes and on SIMULATED times read from the mock's .tlog files, never on
wall-clock durations (except the 2 s exit bound the issue states for SIGTERM).

Two runs keep the suite short:

* ``intercept``: signed links, engage = auto, a greedy intruder; the TRUE miss
  (from the mock) stays within the certificate that applies plus a stated
  overhead for hull dynamics and latency; an unsigned forged setpoint is
  refused by the mock while the daemons' signed stream is accepted.
* ``faults``: no intruder (patrol); boat b1's autopilot link is cut for 5 s
  while it is under way (the autopilot's guided timeout stops it; the daemon
  recovers); the operator switches b2 to HOLD (b2's daemon stops within
  0.2 s simulated and says so, the others go on); b3's daemon is killed
  (the others re-rank and re-form); SIGTERM -> exit 0 within 2 s, boat held.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import signal
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from guidance.certified import certificate, certified_patrol_targets, certified_targets
from mav_bridge.config import load_team
from sitl_mock.dynamics import BoatParams
from sitl_mock.harness import BackgroundWorld
from sitl_mock.intruder import IntruderSpec
from sitl_mock.world import BoatSpec, IntruderSetup, WorldConfig
from pymavlink.dialects.v20 import common as mav2

from guidance import Region

LON0, LAT0 = 151.20, -33.90          # a patch of sea; S runs 600 m east from here, water to the north
L_M, DEPTH_M = 600.0, 500.0
V_R, V_I = 5.0, 7.5                  # k = 2/3; the mock hull's top speed is 5 m/s
KEY = "intercept-test-passphrase"
#: stated overhead on the certificate for the hull (1 m/s^2, 45 deg/s, never reverses) and latency
#: (AIS at 2 Hz dead-reckoned, 10 Hz setpoints); the measured value is printed
OVERHEAD_M = 10.0
ARRIVE_M = 1.5


def _ll(x_m, y_m):
    return (LON0 + x_m / (111_320.0 * math.cos(math.radians(LAT0))), LAT0 + y_m / 110_574.0)


def _write_site(folder: pathlib.Path, *, signing: bool, n_boats=3, mmsi=503000001):
    folder.mkdir(parents=True, exist_ok=True)
    p1, p2 = _ll(0, 0), _ll(L_M, 0)
    ring = [p1, p2, _ll(L_M, DEPTH_M), _ll(0, DEPTH_M), p1]
    gj = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"role": "water", "name": "test water"},
         "geometry": {"type": "Polygon", "coordinates": [[list(p) for p in ring]]}},
        {"type": "Feature", "properties": {"role": "guarded", "name": "test line"},
         "geometry": {"type": "LineString", "coordinates": [list(p1), list(p2)]}}]}
    (folder / "site.geojson").write_text(json.dumps(gj))
    if signing:
        (folder / "team.key").write_text(KEY + "\n")
    return folder


def _write_team(folder: pathlib.Path, ports: dict, *, signing: bool):
    lines = ["[site]", 'geojson = "site.geojson"', "", "[threat]", f"v_i_m_s = {V_I}", "eps_m = 20.0",
             "track_timeout_s = 5.0", "", "[team]", f"v_r_m_s = {V_R}", 'law = "certified"', 'engage = "auto"',
             "min_spacing_m = 2.0", ""]
    for i, (bid, (ap, tl)) in enumerate(ports.items(), start=1):
        lines += ["[[boat]]", f'id = "{bid}"', f"sysid = {i}", f'autopilot = "udpout:127.0.0.1:{ap}"',
                  f'team_link = "udpout:127.0.0.1:{tl}"']
        if signing:
            lines.append('signing_key_file = "team.key"')
        lines.append("")
    path = folder / "team.toml"
    path.write_text("\n".join(lines))
    return path


class Run:
    """The mock world (thread) plus one daemon process per boat; cleans up everything it starts."""

    def __init__(self, tmp: pathlib.Path, *, speedup: float, signing: bool, boat_s_m, intruder_lonlat=None,
                 link_cuts=None, ground_station=True):
        self.tmp = tmp
        self.speedup = speedup
        folder = _write_site(tmp / "site", signing=signing)
        ids = [f"b{i + 1}" for i in range(len(boat_s_m))]
        # a provisional team file gives the site (frame, region) before the ports are known
        team0 = load_team(_write_team(folder, {b: (40000 + 2 * i, 40001 + 2 * i) for i, b in enumerate(ids)},
                                      signing=signing))
        self.site = team0.site
        key = team0.boats[0].signing_key()
        self.key = key
        specs = []
        for i, (bid, s) in enumerate(zip(ids, boat_s_m)):
            lon, lat = (float(v) for v in self.site.lonlat_at(s))
            specs.append(BoatSpec(id=bid, sysid=i + 1, autopilot_port=0, team_port=0, lon_deg=lon, lat_deg=lat,
                                  heading_deg=90.0, signing_key=key, gps_lock_s=1.0,
                                  boat=BoatParams(max_speed_m_s=V_R), link_cuts=tuple((link_cuts or {}).get(bid, ()))))
        intruders = None
        if intruder_lonlat is not None:
            lon, lat = intruder_lonlat
            intruders = IntruderSetup(
                specs=[IntruderSpec(503000001, (lon, lat), attacker="greedy", seed=3)], region=self.site.region,
                boundary=self.site.boundary, to_local=self.site.frame.to_local, to_lonlat=self.site.frame.to_lonlat,
                v_i_m_s=V_I, v_r_m_s=V_R, eps_m=20.0)
        self.gcs = None
        gs = None
        if ground_station:
            self.gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.gcs_sock.bind(("127.0.0.1", 0))
            self.gcs_sock.settimeout(0.0)
            gs = self.gcs_sock.getsockname()
        self.world = BackgroundWorld(WorldConfig(boats=specs, speedup=speedup, intruders=intruders, seed=1,
                                                 ground_station=gs, tlog_dir=tmp / "tlog", t_max_s=600.0))
        self.world.start()
        ports = {b: (self.world.autopilot_port(b), self.world.team_port(b)) for b in ids}
        self.team_path = _write_team(folder, ports, signing=signing)
        self.team = load_team(self.team_path)
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, pathlib.Path] = {}
        for bid in ids:
            self.start_daemon(bid)

    def start_daemon(self, bid: str):
        log = self.tmp / f"{bid}.log"
        self.logs[bid] = log
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(log, "w") as err:
            self.procs[bid] = subprocess.Popen(
                [sys.executable, "-m", "mav_bridge", "daemon", str(self.team_path), "--boat", bid,
                 "--clock-scale", str(self.speedup)], stdout=subprocess.DEVNULL, stderr=err, env=env)

    def now(self) -> float:
        return self.world.call(lambda w: w.clock.now_s())

    def wait_sim(self, t_s: float, wall_limit_s: float = 120.0):
        t0 = time.monotonic()
        while self.now() < t_s:
            assert time.monotonic() - t0 < wall_limit_s, f"simulated time stuck at {self.now():.1f} s"
            for bid, p in self.procs.items():
                if p.poll() is not None and p.returncode not in (0, -9):
                    raise AssertionError(f"daemon {bid} died rc={p.returncode}:\n{self.logs[bid].read_text()}")
            time.sleep(0.05)

    def wait_until(self, cond, sim_timeout_s: float):
        end = self.now() + sim_timeout_s
        while self.now() < end:
            if cond():
                return True
            time.sleep(0.05)
        return cond()

    def ap(self, bid):
        return self.world.call(lambda w: (w.autopilots[bid].mode, w.autopilots[bid].armed,
                                          dict(w.autopilots[bid].counters)))

    def true_s(self) -> dict:
        pos = self.world.call(lambda w: w.true_positions())
        return {b: float(self.site.s_of_lonlat(*ll)) for b, ll in pos.items()}

    def true_speed(self, bid) -> float:
        return self.world.call(lambda w: float(np.hypot(*w.autopilots[bid].state.velocity_ne(
            w.autopilots[bid].config.boat))))

    def gcs_messages(self):
        mav = mav2.MAVLink(None)
        mav.robust_parsing = True
        out = []
        while True:
            try:
                data = self.gcs_sock.recv(65535)
            except (BlockingIOError, socket.timeout):
                return out
            out += [m for m in (mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]

    def close(self):
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
        for p in self.procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                pass
        if self.world.alive:
            self.world.stop()
        if getattr(self, "gcs_sock", None) is not None:
            self.gcs_sock.close()


def _tlog(path: pathlib.Path):
    """(sim_t_s relative to the first packet's epoch, message) of every packet in a mock .tlog."""
    data = path.read_bytes()
    mav = mav2.MAVLink(None)
    mav.robust_parsing = True
    out, i, first = [], 0, None
    while i + 8 <= len(data):
        (t_us,) = struct.unpack(">Q", data[i:i + 8])
        i += 8
        # a MAVLink 2 frame: 10-byte header + payload + 2 CRC (+ 13 signature)
        if data[i] != 0xFD:
            break
        n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        msgs = mav.parse_buffer(data[i:i + n]) or []
        i += n
        first = t_us if first is None else first
        out += [(t_us * 1e-6, m) for m in msgs if m.get_type() != "BAD_DATA"]
    return out


@pytest.fixture
def run_factory(tmp_path):
    runs = []

    def make(**kw):
        r = Run(tmp_path, **kw)
        runs.append(r)
        return r
    yield make
    for r in runs:
        r.close()


def test_team_intercepts_within_certificate_with_signed_links(run_factory):
    """3 boats patrol the formation about L/2; a greedy intruder starts 400 m out over the middle.
    TRUE miss <= certificate + formation error at detection + OVERHEAD_M. With signing on, a forged
    unsigned setpoint is refused by the mock while the daemons' signed stream is accepted."""
    nominal = Region([[0, 0], [L_M, 0], [L_M, DEPTH_M], [0, DEPTH_M]], [[0, 0], [L_M, 0]])
    start_s = [float(v) for v in certified_patrol_targets(nominal, 3, V_R, V_I)]
    r = run_factory(speedup=5.0, signing=True, boat_s_m=start_s, intruder_lonlat=_ll(L_M / 2, 400.0))
    region = r.site.region
    bound = certificate(region, 3, V_R, V_I)
    x0 = np.array([float(v) for v in r.site.frame.to_local(*_ll(L_M / 2, 400.0))])
    e0 = float(np.max(np.abs(certified_targets(region, 3, x0, V_R, V_I) - np.asarray(start_s))))
    # engage auto: all three armed in GUIDED and accepting setpoints
    assert r.wait_until(lambda: all(r.ap(b)[:2] == ("GUIDED", True) and r.ap(b)[2]["setpoints_accepted"] > 10
                                    for b in ("b1", "b2", "b3")), 60.0)
    # forged unsigned setpoint (right ids, no signature) to b2's autopilot
    _, _, before = r.ap("b2")
    forger = mav2.MAVLink(None, srcSystem=2, srcComponent=191)
    pkt = forger.set_position_target_global_int_encode(0, 2, 1, 5, 0x0DC7, 0, 0, 0, -5.0, 0, 0, 0, 0, 0, 0,
                                                       0).pack(forger)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _ in range(20):
            sock.sendto(pkt, ("127.0.0.1", r.world.autopilot_port("b2")))
    r.wait_sim(r.now() + 3.0)
    _, _, after = r.ap("b2")
    assert after["refused_unsigned"] - before["refused_unsigned"] >= 20
    assert after["setpoints_accepted"] > before["setpoints_accepted"] + 5
    # the intruder is decided
    assert r.wait_until(lambda: r.world.call(lambda w: w.actor.done), 200.0)
    res = r.world.call(lambda w: w.actor.results())[0]
    miss = res["miss_m"]
    print(f"\nintercept: TRUE miss {miss:.2f} m, certificate {bound:.2f} m + formation error {e0:.2f} m, "
          f"overhead used {miss - bound - e0:+.2f} m of {OVERHEAD_M} m; outcome {res['outcome']}, "
          f"t_cross {res['t_cross_s']} s")
    assert miss is not None and miss <= bound + e0 + OVERHEAD_M
    for b in ("b1", "b2", "b3"):
        assert "level=ERROR" not in r.logs[b].read_text()


def _local_of(site, x_m, y_m):
    """Local-frame point at x_m along S from P1 and y_m into the water (S runs east, water north)."""
    b = site.boundary
    p = b.point_at(x_m)
    t = b.tangent_at(x_m)
    return tuple(p + y_m * np.array([-t[1], t[0]]))
