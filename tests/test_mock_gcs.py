"""A ground station on a mock boat's TCP port while the boat's daemon runs on its UDP port.

One mock boat (ArduPilot flavour, in a thread, speed-up 5) and one real ``python -m mav_bridge
daemon`` process that engages by itself. A pymavlink-codec client connects to the boat's first
ground-station port (ArduPilot SITL's 5762 + 10 N, here a free port), watches, asks for the
parameter list and a slower position stream on its own link, and at the end switches the boat to
HOLD. Judged by the mock: the daemon's setpoint stream has no gap beyond its tolerance while the
client works, the daemon's link never carries the client's replies, and the client sees heartbeats
and positions and gets its own replies.
"""

import os
import socket
import subprocess
import sys
import time

import pytest

from mav_bridge.config import load_team
from sitl_mock.harness import BackgroundWorld
from sitl_mock.mav import Codec, mavlink2 as ml
from sitl_mock.world import BoatSpec, WorldConfig
from test_daemon_integration import HULL, _tlog, _write_site, _write_team
from waiting import wait_for

SPEEDUP = 5.0
#: the daemon streams at 10 Hz; the autopilot stops after 3 s without one. A gap beyond this many
#: simulated seconds would mean the ground station disturbed the daemon's link (generous: a busy host)
GAP_TOLERANCE_S = 1.0


class TcpGcs:
    """A ground station (system 255, component 190) on a TCP port, reading in the test's thread."""

    def __init__(self, port):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.sock.settimeout(0.05)
        self.codec = Codec(255, 190)
        self.msgs = []

    def send(self, msg):
        self.sock.sendall(self.codec.encode(msg))

    def pump(self, wall_s):
        t_end = time.monotonic() + wall_s
        while time.monotonic() < t_end:
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                continue
            if not data:
                break
            self.msgs += self.codec.decode(data, stream=True)

    def of(self, t):
        return [m for m in self.msgs if m.get_type() == t]

    def close(self):
        self.sock.close()


@pytest.fixture
def boat_and_daemon(tmp_path):
    folder = _write_site(tmp_path / "site", signing=False)
    site = load_team(_write_team(folder, {"b1": (40000, 40001)}, signing=False)).site
    lon, lat = (float(v) for v in site.lonlat_at(300.0))
    spec = BoatSpec("b1", 1, 0, lon, lat, team_port=0, heading_deg=90.0, gps_lock_s=0.0, boat=HULL)
    cfg = WorldConfig(boats=[spec], speedup=SPEEDUP, seed=1, gcs_tcp_base=0, tlog_dir=tmp_path / "tlog")
    with BackgroundWorld(cfg) as bw:
        team = _write_team(folder, {"b1": (bw.autopilot_port("b1"), bw.team_port("b1"))}, signing=False)
        log = tmp_path / "b1.log"
        with open(log, "w") as err:
            proc = subprocess.Popen([sys.executable, "-m", "mav_bridge", "daemon", str(team), "--boat", "b1",
                                     "--clock-scale", str(SPEEDUP)], stdout=subprocess.DEVNULL, stderr=err,
                                    env=dict(os.environ, PYTHONUNBUFFERED="1"))
        try:
            yield bw, proc, log, tmp_path
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)


def _ap(bw):
    return bw.call(lambda w: (w.autopilots["b1"].mode, w.autopilots["b1"].armed, dict(w.autopilots["b1"].counters),
                              w.clock.now_s(), list(w.autopilots["b1"].statustexts)))


def test_a_ground_station_beside_the_daemon_disturbs_nothing(boat_and_daemon):
    bw, proc, log, tmp = boat_and_daemon
    wait_for(lambda: (lambda s: s[0] == "GUIDED" and s[1] and s[2]["setpoints_accepted"] > 20)(_ap(bw)), 60,
             f"the daemon to engage (log: {log})")
    port = bw.gcs_ports("b1")[0]
    gcs = TcpGcs(port)
    try:
        gcs.pump(0.5)
        gaps_before = _ap(bw)[2]["setpoint_gaps_long"]
        t0 = _ap(bw)[3]
        gcs.send(ml.MAVLink_heartbeat_message(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        gcs.send(ml.MAVLink_param_request_list_message(1, 1))
        gcs.send(ml.MAVLink_command_long_message(1, 1, ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                 ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 500000, 0, 0, 0, 0, 0))
        gcs.pump(3.0)                                   # about 15 s simulated beside the daemon
        mode, armed, counters, t1, texts = _ap(bw)
        assert proc.poll() is None, log.read_text()
        assert (mode, armed) == ("GUIDED", True)
        print(f"\nground station beside the daemon for {t1 - t0:.1f} s simulated: longest setpoint gap "
              f"{counters['setpoint_gap_max_ms']} ms, {counters['setpoint_gaps_long'] - gaps_before} gaps > 0.15 s")
        assert counters["setpoint_gap_max_ms"] <= GAP_TOLERANCE_S * 1000
        assert not any("target not received" in t for t in texts)
        # the client watched and got its own replies
        assert len(gcs.of("HEARTBEAT")) >= 2 and gcs.of("GLOBAL_POSITION_INT")
        n_params = len(bw.call(lambda w: w.autopilots["b1"].params))
        assert len({m.param_id for m in gcs.of("PARAM_VALUE")}) == n_params
        assert [a.result for a in gcs.of("COMMAND_ACK") if a.command == 511] == [ml.MAV_RESULT_ACCEPTED]
        # its slower position stream is its own (2 Hz); the daemon's link keeps the default 10 Hz
        gcs.msgs.clear()
        gcs.pump(2.0)
        pos_hz = len(gcs.of("GLOBAL_POSITION_INT")) / (2.0 * SPEEDUP)
        assert 1.0 <= pos_hz <= 3.0, pos_hz
        # the operator takes over from the ground station: HOLD, acknowledged to it
        gcs.send(ml.MAVLink_command_long_message(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0))
        wait_for(lambda: _ap(bw)[0] == "HOLD", 10, "HOLD from the ground station")
        gcs.pump(0.5)
        assert [a.result for a in gcs.of("COMMAND_ACK") if a.command == 176] == [ml.MAV_RESULT_ACCEPTED]
    finally:
        gcs.close()
    proc.terminate()
    proc.wait(10)
    bw.stop()
    sent = [m for _, m in _tlog(tmp / "tlog" / "b1.tlog") if m.get_srcSystem() == 1]
    # the daemon's link never carried what the ground station asked for
    assert not [m for m in sent if m.get_type() == "COMMAND_ACK" and m.target_system == 255]
    assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in sent) > 100
