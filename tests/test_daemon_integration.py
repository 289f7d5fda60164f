"""Integration: 3 daemon processes against the mock world (autopilots, radio hub, intruder actor).

Everything on 127.0.0.1 with ports the OS picks. The mock world runs in a
thread of this process (sitl_mock.harness.BackgroundWorld) so the test reads
the TRUE boat state; each daemon is a real ``python -m mav_bridge daemon``
process with ``--clock-scale`` equal to the mock's speed-up. Assertions are on
outcomes and on SIMULATED times read from the mock's .tlog files, never on
wall-clock durations (except the 2 s exit bound the issue states for SIGTERM).

Two runs keep the suite short:

* ``intercept``: engage = auto, a greedy intruder; the TRUE miss (from the
  mock) stays within the certificate that applies plus a stated overhead for
  hull dynamics and latency.
* ``faults``: signed links, no intruder (patrol; the mock's AIS actor does not
  sign, and a signed daemon refuses unsigned tracks); an unsigned forged
  setpoint is refused by the mock while the signed stream is accepted; boat
  b1's autopilot link is cut for 5 s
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
import threading
import time

import numpy as np
import pytest

from guidance.certified import certificate, certified_patrol_targets, certified_targets
from mav_bridge.config import load_team
from mav_bridge.daemon.links import signing_timestamp
from mav_bridge.config.hull import DEFAULT_ACCEL_M_S2, DEFAULT_TURN_RATE_DEG_S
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
#: The mock hull (the team file's default hull, mav_bridge.config.hull): 1 m/s^2, 45 deg/s, never reverses. The certificate
#: assumes boats that reverse along S at once; this hull needs a U-turn (pi / omega = 4 s) and
#: v_r / a = 5 s to get back to speed, so each reversal the intruder forces leaves the boats up to
#: v_r (pi / omega + v_r / 2a) behind targets that move at up to v_r: they cannot catch up. Plus
#: latency (AIS at 2 Hz, dead-reckoned; setpoints at 10 Hz): 0.3 s at v_r. Stated overhead:
HULL = BoatParams(max_speed_m_s=V_R, max_accel_m_s2=DEFAULT_ACCEL_M_S2, max_turn_rate_deg_s=DEFAULT_TURN_RATE_DEG_S)
OVERHEAD_M = V_R * (math.pi / math.radians(HULL.max_turn_rate_deg_s) + V_R / (2 * HULL.max_accel_m_s2) + 0.3)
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
        self._closed = False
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
                                  boat=HULL, link_cuts=tuple((link_cuts or {}).get(bid, ()))))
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
            self.gcs_sock.settimeout(0.2)
            gs = self.gcs_sock.getsockname()
            self._gcs_data: list[bytes] = []
            self._gcs_reader = threading.Thread(target=self._read_gcs, daemon=True)
            self._gcs_reader.start()
        self.world = BackgroundWorld(WorldConfig(boats=specs, speedup=speedup, intruders=intruders, seed=1,
                                                 ground_station=gs, tlog_dir=tmp / "tlog", t_max_s=600.0,
                                                 trace_path=tmp / "trace.jsonl"))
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

    def _read_gcs(self):
        """Drain the ground-station socket all along (a full buffer would drop the late messages)."""
        while not self._closed:
            try:
                self._gcs_data.append(self.gcs_sock.recv(65535))
            except socket.timeout:
                continue
            except OSError:
                return

    def gcs_messages(self):
        mav = mav2.MAVLink(None)
        mav.robust_parsing = True
        out = []
        for data in list(self._gcs_data):
            out += [m for m in (mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        return out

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
        self._closed = True
        if getattr(self, "gcs_sock", None) is not None:
            self._gcs_reader.join(2.0)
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


def test_team_intercepts_within_certificate(run_factory):
    """3 boats patrol the formation about L/2; a greedy intruder starts 400 m out over the middle.
    TRUE miss (from the mock) <= certificate + formation error at detection + OVERHEAD_M."""
    nominal = Region([[0, 0], [L_M, 0], [L_M, DEPTH_M], [0, DEPTH_M]], [[0, 0], [L_M, 0]])
    start_s = [float(v) for v in certified_patrol_targets(nominal, 3, V_R, V_I)]
    r = run_factory(speedup=5.0, signing=False, boat_s_m=start_s, intruder_lonlat=_ll(L_M / 2, 400.0))
    region = r.site.region
    bound = certificate(region, 3, V_R, V_I)
    x0 = np.array([float(v) for v in r.site.frame.to_local(*_ll(L_M / 2, 400.0))])
    e0 = float(np.max(np.abs(certified_targets(region, 3, x0, V_R, V_I) - np.asarray(start_s))))
    # engage auto: all three armed in GUIDED and accepting setpoints
    assert r.wait_until(lambda: all(r.ap(b)[:2] == ("GUIDED", True) and r.ap(b)[2]["setpoints_accepted"] > 10
                                    for b in ("b1", "b2", "b3")), 60.0)
    # the intruder is decided
    assert r.wait_until(lambda: r.world.call(lambda w: w.actor.done), 200.0)
    res = r.world.call(lambda w: w.actor.results())[0]
    miss = res["miss_m"]
    print(f"\nintercept: TRUE miss {miss:.2f} m, certificate {bound:.2f} m + formation error {e0:.2f} m, "
          f"overhead used {miss - bound - e0:+.2f} m of {OVERHEAD_M:.1f} m; outcome {res['outcome']}, "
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


def _trace(path: pathlib.Path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _speeds(trace, bid, t0, t1):
    return [math.hypot(r["boats"][bid][2], r["boats"][bid][3]) for r in trace if t0 <= r["t_s"] < t1]


def test_link_cut_override_lost_boat_signing_and_sigterm(run_factory):
    """Signed links (every boat and autopilot holds the team key), no intruder (patrol). b1 travels to its patrol point; its autopilot link is cut for 5 s:
    the autopilot's guided timeout slows it, the daemon recovers when the link returns. The operator
    switches b2 to HOLD: its daemon stops within 0.2 s (simulated) and says so, and never re-engages.
    b3's daemon is killed: b1 and b2 re-rank (n = 2) and b1 re-forms. An unsigned forged setpoint
    is refused by b1's autopilot while the daemon's signed stream is accepted. SIGTERM: exit 0
    within 2 s, b1 (engaged by itself) is switched to HOLD."""
    speedup = 1.5
    nominal = Region([[0, 0], [L_M, 0], [L_M, DEPTH_M], [0, DEPTH_M]], [[0, 0], [L_M, 0]])
    form3 = certified_patrol_targets(nominal, 3, V_R, V_I)
    form2 = certified_patrol_targets(nominal, 2, V_R, V_I)
    r = run_factory(speedup=speedup, signing=True, boat_s_m=[120.0, float(form3[1]), float(form3[2])])
    snaps = []

    def sample_until(t_s):
        while r.now() < t_s:
            snaps.append(r.world.call(lambda w: w.snapshot()))
            r.wait_sim(min(t_s, r.now() + 0.2))

    # the schedule follows the run (start-up takes longer on a busy machine): cut b1's autopilot
    # link for 5 s once b1 is under way toward its patrol point (it has 113 m to go)
    assert r.wait_until(lambda: r.true_speed("b1") > 3.5, 90.0), "b1 never got under way"
    cut0 = r.now() + 0.5
    cut1 = cut0 + 5.0

    def install_cut(w):
        clock = w.clock
        w.endpoints["b1"].link_up = lambda: not (cut0 <= clock.now_s() < cut1)
    r.world.call(install_cut)
    t_override = cut1 + 4.0
    t_kill = t_override + 3.0
    sample_until(t_override)
    # operator override on b2: a ground station on the autopilot's other telemetry channel sends
    # DO_SET_MODE HOLD (handed to the mock autopilot's sans-IO core, so the daemon's UDP peer is kept)
    gcs = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
    gcs.signing.secret_key, gcs.signing.sign_outgoing = r.key, True      # the operator's GCS has the key
    gcs.signing.timestamp = signing_timestamp()
    cmd = gcs.command_long_encode(2, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0).pack(gcs)
    t_cmd = r.world.call(lambda w: (w.autopilots["b2"].receive(cmd), w.clock.now_s())[1])
    sample_until(t_kill)
    r.procs["b3"].kill()
    # b1 re-forms for n = 2: wait (bounded) until it holds still near its new point
    r.wait_until(lambda: abs(r.true_s()["b1"] - float(form2[0])) < 3.0 and r.true_speed("b1") < 0.3, 90.0)
    sample_until(r.now() + 0.5)
    # signing: 20 forged unsigned setpoints (right ids, no signature) to b1's autopilot
    _, _, before = r.ap("b1")
    forger = mav2.MAVLink(None, srcSystem=1, srcComponent=191)
    pkt = forger.set_position_target_global_int_encode(0, 1, 1, 5, 0x0DC7, 0, 0, 0, -5.0, 0, 0, 0, 0, 0, 0,
                                                       0).pack(forger)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _ in range(20):
            sock.sendto(pkt, ("127.0.0.1", r.world.autopilot_port("b1")))
    r.wait_sim(r.now() + 2.0)
    _, _, after_forgery = r.ap("b1")
    s_true = r.true_s()
    gcs_msgs = r.gcs_messages()
    texts = [m.text for m in gcs_msgs if m.get_type() == "STATUSTEXT"]
    # SIGTERM: exit 0 within 2 s; b1 engaged by itself -> HOLD
    t0 = time.monotonic()
    for b in ("b1", "b2"):
        r.procs[b].send_signal(signal.SIGTERM)
    rcs = {b: r.procs[b].wait(10) for b in ("b1", "b2")}
    exit_s = time.monotonic() - t0
    r.wait_sim(r.now() + 1.0)
    mode_b1, mode_b2 = r.ap("b1")[0], r.ap("b2")[0]
    r.world.stop()
    b1_log, b2_log = _tlog(r.tmp / "tlog" / "b1.tlog"), _tlog(r.tmp / "tlog" / "b2.tlog")
    t_origin = r.world.world.epoch_s

    def sim_t(entries):
        return [(t - t_origin, m) for t, m in entries]

    b1_log, b2_log = sim_t(b1_log), sim_t(b2_log)
    print(f"\nfaults: SIGTERM exit {exit_s:.2f} s (rc {rcs}); b1 s = {s_true['b1']:.1f} m "
          f"(2-boat formation {form2[0]:.1f} m); modes b1 {mode_b1} b2 {mode_b2}")

    # link cut: b1 under way before the cut, slowed by the autopilot's guided timeout, recovered after
    v_before = max(_speeds(snaps, "b1", cut0 - 1.0, cut0))
    v_peak = max(_speeds(snaps, "b1", cut0, cut0 + 3.0))          # still driving its last velocity target
    v_late_cut = min(_speeds(snaps, "b1", cut1 - 0.6, cut1))     # guided timeout (3 s) -> braking
    sp_b1 = [t for t, m in b1_log if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"]
    assert v_before > 3.0, f"b1 not under way before the cut ({v_before:.2f} m/s)"
    assert v_late_cut < v_peak - 1.0, f"b1 did not slow during the cut ({v_peak:.2f} -> {v_late_cut:.2f})"
    assert not [t for t in sp_b1 if cut0 + 0.05 < t < cut1 - 0.05]
    assert len([t for t in sp_b1 if cut1 < t < cut1 + 5.0]) > 20, "b1's daemon did not recover"
    assert max(_speeds(snaps, "b1", cut1 + 3.0, cut1 + 10.0)) > 3.0

    # override: b2's daemon stops within 0.2 s of the mode switch, says so, never switches back
    after = [t for t, m in b2_log if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT" and t > t_cmd]
    last = max(after) if after else t_cmd
    print(f"override: last setpoint {last - t_cmd:.3f} s (simulated) after the mode switch")
    assert last - t_cmd <= 0.2
    assert any(t.startswith("b2: operator override") for t in texts)
    assert not [m for t, m in b2_log if m.get_type() == "COMMAND_LONG" and m.get_srcComponent() == 191
                and t > t_cmd and m.command == 176 and m.param2 == 15]
    assert mode_b2 == "HOLD"
    # the others kept going: b1 got setpoints after the override
    assert len([t for t in sp_b1 if t_override < t < t_kill]) > 20

    track = [(r_["t_s"], round(float(r.site.s_of_lonlat(*r_["boats"]["b1"][:2])), 1)) for r_ in snaps[::20]]
    print("b1 (t_s, s_m):", track)
    # lost boat: b1 and b2 re-rank to n = 2 and b1 holds the 2-boat formation point
    assert any(t.startswith("b1: rank 1/2") and "lost 3" in t for t in texts)
    assert any(t.startswith("b2: rank 2/2") and "lost 3" in t for t in texts)
    assert abs(s_true["b1"] - float(form2[0])) < 3.0

    # signing: the forgeries were refused, the daemon's signed stream accepted
    assert after_forgery["refused_unsigned"] - before["refused_unsigned"] >= 20
    assert after_forgery["setpoints_accepted"] > before["setpoints_accepted"] + 5

    # SIGTERM
    assert rcs == {"b1": 0, "b2": 0}
    assert exit_s < 2.0
    assert mode_b1 == "HOLD"
    assert [m for t, m in b1_log if m.get_type() == "COMMAND_LONG" and m.command == 176 and m.param2 == 4]
    for b in ("b1", "b2"):
        log = r.logs[b].read_text()
        assert "level=ERROR" not in log and "Traceback" not in log
