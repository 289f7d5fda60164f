"""A real pymavlink client against the mock ArduPilot boat over loopback UDP.

Judged against the mock's TRUE state (STYLE: ask the simulator where the
vehicle really is), never against what the autopilot reports.
"""

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil

# another module may have imported mavutil before MAVLINK20 was set: make sure we speak MAVLink 2
mavutil.set_dialect("ardupilotmega")

from sitl_mock.dynamics import BoatParams
from sitl_mock.harness import BackgroundWorld
from sitl_mock.world import BoatSpec, WorldConfig
from waiting import wait_for as _wait

SPEEDUP = 2.0
LAT0, LON0 = -33.8300, 151.3000
VEL_ONLY = 0x0DC7




def _recv(conn, type_, timeout_s, cond=lambda m: True):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        m = conn.recv_match(type=type_, blocking=True, timeout=0.2)
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {type_} within {timeout_s} s")


def _command(conn, cmd, *p, timeout_s=5.0):
    p = list(p) + [0.0] * (7 - len(p))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return _recv(conn, "COMMAND_ACK", timeout_s, lambda m: m.command == cmd)


def _true(bw, bid="b1"):
    def read(w):
        ap = w.autopilots[bid]
        return (w.clock.now_s(), ap.state.north_m, ap.state.east_m, ap.state.speed_m_s, ap.state.heading_rad,
                ap.mode, ap.armed, dict(ap.counters))
    return bw.call(read)


@pytest.fixture
def world(tmp_path):
    cfg = WorldConfig(
        boats=[BoatSpec("b1", 1, 0, LON0, LAT0, gps_lock_s=1.0,
                        boat=BoatParams(max_speed_m_s=5.0, max_accel_m_s2=2.0, max_turn_rate_deg_s=90.0))],
        speedup=SPEEDUP, tlog_dir=tmp_path / "tlogs")
    with BackgroundWorld(cfg) as bw:
        yield bw


@pytest.fixture
def client(world):
    port = world.autopilot_port("b1")
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    yield conn
    conn.close()


def _arm_guided(world, conn):
    hb = _recv(conn, "HEARTBEAT", 10, lambda m: m.get_srcComponent() == 1)
    assert hb.type == mavutil.mavlink.MAV_TYPE_SURFACE_BOAT
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    _wait(lambda: _true(world)[-1] is not None and world.call(lambda w: w.autopilots["b1"].position_valid),
          10, "position valid")
    ack = _command(conn, 400, 1)
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    ack = _command(conn, 176, 1, 15)
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    _recv(conn, "HEARTBEAT", 5, lambda m: m.get_srcComponent() == 1 and m.custom_mode == 15
          and m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def _stream(conn, vn, ve, sim_s, mask=VEL_ONLY):
    """Send velocity setpoints at 10 Hz simulated for sim_s simulated seconds; return how many."""
    n = int(sim_s * 10)
    for _ in range(n):
        conn.mav.set_position_target_global_int_send(0, 1, 1, 6, mask, 0, 0, 0, vn, ve, 0, 0, 0, 0, 0, 0)
        time.sleep(0.1 / SPEEDUP)
    return n


def test_pymavlink_client_drives_the_boat_at_the_commanded_velocity(world, client):
    """Arm, GUIDED, 0x0DC7 north-east stream: the TRUE boat moves that way at about that speed."""
    _arm_guided(world, client)
    vn, ve = 2.0, 2.0            # 2.83 m/s toward 045
    _stream(client, vn, ve, 3.0)          # accelerate and turn
    t1, n1, e1, *_ = _true(world)
    _stream(client, vn, ve, 6.0)
    t2, n2, e2, speed, heading, mode, armed, counters = _true(world)
    v_meas = math.hypot(n2 - n1, e2 - e1) / (t2 - t1)
    course = math.degrees(math.atan2(e2 - e1, n2 - n1))
    print(f"measured {v_meas:.3f} m/s on {course:.2f} deg over {t2 - t1:.2f} s (commanded 2.828 m/s on 45 deg)")
    assert mode == "GUIDED" and armed
    assert abs(v_meas - math.hypot(vn, ve)) < 0.05 * math.hypot(vn, ve)
    assert abs(course - 45.0) < 2.0
    assert abs(math.degrees(heading) - 45.0) < 1.0
    assert counters["setpoints_accepted"] == counters["setpoints_received"] > 80


def test_guided_timeout_stops_the_boat_but_stays_guided(world, client):
    """No setpoint for 3 s: STATUSTEXT, the boat stops, the heartbeat still says GUIDED."""
    _arm_guided(world, client)
    _stream(client, 3.0, 0.0, 4.0)
    assert _true(world)[3] > 2.5
    text = _recv(client, "STATUSTEXT", 15, lambda m: "target not received" in m.text)
    assert text.text == "target not received last 3secs, stopping"
    _wait(lambda: abs(_true(world)[3]) < 1e-6, 15, "the boat to stop")
    hb = _recv(client, "HEARTBEAT", 5, lambda m: m.get_srcComponent() == 1)
    assert hb.custom_mode == 15
    t, n, e, *_ = _true(world)
    time.sleep(1.0 / SPEEDUP)
    t2, n2, e2, *_ = _true(world)
    assert math.hypot(n2 - n, e2 - e) < 1e-6, "a stopped boat (no current) stays put"


def test_acceleration_not_ignored_is_dropped_with_statustext(world, client):
    """A mask without ACC_IGNORE is dropped ("set ACC_IGNORE in mask") and the boat does not move."""
    _arm_guided(world, client)
    _, n0, e0, *_ = _true(world)
    _stream(client, 3.0, 0.0, 1.0, mask=VEL_ONLY & ~(64 | 128 | 256))
    first = _recv(client, "STATUSTEXT", 5, lambda m: m.text.startswith("Ignoring SET_POSITION"))
    rest = _recv(client, "STATUSTEXT", 5, lambda m: m.id == first.id and m.chunk_seq == 1)
    assert first.id != 0 and first.chunk_seq == 0      # MAVLink 2 chunks of one 63-character text
    assert first.text + rest.text == "Ignoring SET_POSITION_TARGET_GLOBAL_INT; set ACC_IGNORE in mask"
    _, n1, e1, speed, *_, counters = _true(world)
    assert counters["setpoints_dropped_mask"] == counters["setpoints_received"] == 10
    assert counters["setpoints_accepted"] == 0
    assert math.hypot(n1 - n0, e1 - e0) < 1e-6 and speed == 0.0


def test_setpoints_outside_guided_are_ignored(world, client):
    _recv(client, "HEARTBEAT", 10, lambda m: m.get_srcComponent() == 1)
    _wait(lambda: world.call(lambda w: w.autopilots["b1"].position_valid), 10, "position valid")
    assert _command(client, 400, 1).result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    _stream(client, 3.0, 0.0, 1.0)
    *_, speed, _, mode, armed, counters = _true(world)
    assert mode == "MANUAL" and armed and speed == 0.0
    assert counters["setpoints_ignored_mode"] == 10 and counters["setpoints_accepted"] == 0


def test_tlog_parses_and_holds_the_setpoints(tmp_path):
    """A short run's .tlog reads back with pymavlink and holds every setpoint the mock received."""
    cfg = WorldConfig(boats=[BoatSpec("b1", 1, 0, LON0, LAT0, gps_lock_s=0.5)], speedup=SPEEDUP,
                      tlog_dir=tmp_path / "tlogs")
    with BackgroundWorld(cfg) as bw:
        port = bw.autopilot_port("b1")
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        try:
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)
            _arm_guided(bw, conn)
            sent = _stream(conn, 1.5, -0.5, 2.0)
            received = _true(bw)[-1]["setpoints_received"]
        finally:
            conn.close()
    path = tmp_path / "tlogs" / "b1.tlog"
    log = mavutil.mavlink_connection(str(path))
    setpoints, heartbeats, stamps = [], 0, []
    try:
        while True:
            m = log.recv_match()
            if m is None:
                break
            stamps.append(m._timestamp)
            if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
                setpoints.append((m.vx, m.vy, m.type_mask))
            elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                heartbeats += 1
    finally:
        log.close()          # an unclosed log file is a ResourceWarning (an error here) when collected
    assert received == sent == len(setpoints) == 20
    assert all(s == (pytest.approx(1.5), pytest.approx(-0.5), VEL_ONLY) for s in setpoints)
    assert heartbeats >= 2
    assert stamps == sorted(stamps) and stamps[0] > 1.6e9    # UNIX seconds, simulated time line
    # and pymavlink's own log tool reads it
    import subprocess
    import sys
    tool = os.path.join(os.path.dirname(sys.executable), "mavlogdump.py")
    if os.path.exists(tool):
        out = subprocess.run([sys.executable, tool, "--types", "SET_POSITION_TARGET_GLOBAL_INT", str(path)],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0 and out.stdout.count("SET_POSITION_TARGET_GLOBAL_INT") == 20, out.stderr


def test_signed_pymavlink_client_works_unsigned_setpoints_refused():
    """With a signing key on the boat: a pymavlink client signing with it arms and drives the boat; an
    unsigned client's setpoints are refused, counted, and do not move it."""
    from sitl_mock.mav import signing_key
    key = signing_key("harbour watch b1")
    cfg = WorldConfig(boats=[BoatSpec("b1", 1, 0, LON0, LAT0, gps_lock_s=0.5, signing_key=key)], speedup=SPEEDUP)
    with BackgroundWorld(cfg) as bw:
        port = bw.autopilot_port("b1")
        signed = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        unsigned = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254, source_component=190)
        try:
            signed.setup_signing(key, sign_outgoing=True)
            signed.mav.heartbeat_send(6, 8, 0, 0, 0)
            _arm_guided(bw, signed)
            _stream(signed, 2.0, 0.0, 3.0)
            assert _true(bw)[3] > 1.5
            _wait(lambda: abs(_true(bw)[3]) < 1e-9, 20, "the guided timeout to stop the boat")
            before = _true(bw)[-1]
            _, n0, e0, *_ = _true(bw)
            _stream(unsigned, 3.0, 0.0, 2.0)
            _, n1, e1, speed, *_, after = _true(bw)
        finally:
            signed.close()
            unsigned.close()
    assert after["refused_unsigned"] - before["refused_unsigned"] == 20
    assert after["setpoints_received"] == before["setpoints_received"]
    assert speed == 0.0 and math.hypot(n1 - n0, e1 - e0) < 1e-6


def _serve_upload(conn, loader, mission_type, timeout_s=20.0):
    """Answer the autopilot's item requests from a pymavlink loader until its MISSION_ACK."""
    conn.mav.mission_count_send(1, 1, loader.count(), mission_type)
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                            timeout=0.2)
        if m is None or getattr(m, "mission_type", 0) != mission_type:
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type
        it = loader.item(m.seq)
        it.target_system, it.target_component = 1, 1
        conn.mav.send(it)
    raise AssertionError("no MISSION_ACK")


def _fetch(conn, mission_type, timeout_s=20.0):
    conn.mav.mission_request_list_send(1, 1, mission_type)
    count = _recv(conn, "MISSION_COUNT", timeout_s, lambda m: m.mission_type == mission_type).count
    got = []
    for seq in range(count):
        conn.mav.mission_request_int_send(1, 1, seq, mission_type)
        got.append(_recv(conn, "MISSION_ITEM_INT", timeout_s, lambda m: m.seq == seq))
    conn.mav.mission_ack_send(1, 1, mavutil.mavlink.MAV_MISSION_ACCEPTED, mission_type)
    return got


def test_pymavlink_mission_helpers_upload_download_clear_fence_and_waypoints(world, client):
    """pymavlink's own mission containers (mavwp.MissionItemProtocol_Fence, MAVWPLoader) and the
    mavfile waypoint helpers against the mock ArduPilot: the site-style fence and a waypoint list go
    up, come back equal, and clear."""
    from pymavlink import mavwp

    _recv(client, "HEARTBEAT", 10, lambda m: m.get_srcComponent() == 1)
    fence_t = mavutil.mavlink.MAV_MISSION_TYPE_FENCE
    square = [(LAT0 + 0.001, LON0 - 0.001), (LAT0 + 0.001, LON0 + 0.001), (LAT0 - 0.001, LON0 + 0.001),
              (LAT0 - 0.001, LON0 - 0.001)]
    fence = mavwp.MissionItemProtocol_Fence()
    for i, (la, lo) in enumerate(square):
        fence.add(mavutil.mavlink.MAVLink_mission_item_int_message(
            1, 1, i, mavutil.mavlink.MAV_FRAME_GLOBAL, mavutil.mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            0, 0, 4, 0, 0, 0, int(la * 1e7), int(lo * 1e7), 0, fence_t))
    assert fence.mav_mission_type() == fence_t
    assert _serve_upload(client, fence, fence_t) == mavutil.mavlink.MAV_MISSION_ACCEPTED
    back = _fetch(client, fence_t)
    assert [(m.command, m.param1, m.x, m.y) for m in back] == \
        [(fence.item(i).command, fence.item(i).param1, fence.item(i).x, fence.item(i).y) for i in range(4)]
    assert len(world.call(lambda w: w.autopilots["b1"].fence.inclusions)) == 1
    # waypoints with MAVWPLoader and the mavfile helpers (mission type 0, MAVLink's oldest path)
    wps = mavwp.MAVWPLoader(target_system=1, target_component=1)
    for i, (la, lo) in enumerate([(LAT0, LON0)] + square[:2]):
        wps.add(mavutil.mavlink.MAVLink_mission_item_int_message(
            1, 1, i, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavutil.mavlink.MAV_CMD_NAV_WAYPOINT,
            0, 1, 0, 0, 0, 0, int(la * 1e7), int(lo * 1e7), 0, 0))
    assert _serve_upload(client, wps, 0) == mavutil.mavlink.MAV_MISSION_ACCEPTED
    client.waypoint_request_list_send()
    assert _recv(client, "MISSION_COUNT", 10, lambda m: m.mission_type == 0).count == 3
    client.mav.mission_ack_send(1, 1, mavutil.mavlink.MAV_MISSION_ACCEPTED, 0)
    client.waypoint_clear_all_send()
    assert _recv(client, "MISSION_ACK", 10, lambda m: m.mission_type == 0).type == \
        mavutil.mavlink.MAV_MISSION_ACCEPTED
    client.mav.mission_clear_all_send(1, 1, fence_t)
    assert _recv(client, "MISSION_ACK", 10, lambda m: m.mission_type == fence_t).type == \
        mavutil.mavlink.MAV_MISSION_ACCEPTED
    assert _fetch(client, fence_t) == []
