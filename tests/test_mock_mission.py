"""The mission microservice of the mock autopilot (mission, fence, rally), as ArduPilot and PX4 do it.

Sans-IO on a manual clock for the protocol's rules (results, resends, timeouts, the PX4 request
sequence, replies to the requesting link); then over loopback: a pymavlink-codec client on a boat's
ground-station TCP port (ArduPilot), and MAVSDK 4.1's mission_raw and geofence plugins in their own
process (PX4), judged by the mock's stores.
"""

import json
import socket
import subprocess
import sys
import textwrap
import time

import pytest

from sitl_mock.autopilot import Autopilot, AutopilotConfig
from sitl_mock.clock import ManualClock
from sitl_mock.dynamics import BoatState
from sitl_mock.harness import BackgroundWorld
from sitl_mock.mav import Codec, mavlink2 as ml
from sitl_mock.mission import FENCE, MISSION, RALLY
from sitl_mock.world import BoatSpec, WorldConfig

LAT0, LON0 = -33.83, 151.30
INCL, EXCL = ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
SQUARE = [(-33.829, 151.299), (-33.829, 151.301), (-33.831, 151.301), (-33.831, 151.299)]


class Gcs:
    """A ground station on one link of a sans-IO autopilot (as system 255, component 190)."""

    def __init__(self, ap, link=None, sysid=255):
        self.ap, self.link = ap, link
        self.codec = Codec(sysid, 190)
        self.inbox = []
        if link is not None:
            ap.open_link(link)

    def send(self, msg):
        out = self.ap.handle(self.codec.encode(msg), self.link)
        return self.take(out)

    def take(self, out):
        got = [m for k, d in out if k == self.link for m in self.codec.decode(d)]
        self.inbox += got
        return got


def _rig(flavour, **cfg):
    clock = ManualClock()
    ap = Autopilot(AutopilotConfig(sysid=1, flavour=flavour, gps_lock_s=0.0, **cfg), BoatState.at(LAT0, LON0), clock)
    return clock, ap, Gcs(ap)


def _run(clock, ap, gcs, sim_s, dt=0.05):
    out = []
    for _ in range(int(round(sim_s / dt))):
        clock.advance(dt)
        out += gcs.take(ap.step(dt))
    return out


def _fence_items(polys=((INCL, SQUARE),)):
    items = []
    for cmd, verts in polys:
        for lat, lon in verts:
            items.append((cmd, float(len(verts)), lat, lon))
    return items


def _item(seq, cmd, p1, lat, lon, mtype, frame=0):
    return ml.MAVLink_mission_item_int_message(1, 1, seq, frame, cmd, 0, 1, p1, 0, 0, 0,
                                               int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, mtype)


def _upload(gcs, items, mtype, frame=0):
    """Answer every request; return what came back to us."""
    got = gcs.send(ml.MAVLink_mission_count_message(1, 1, len(items), mtype))
    seen = list(got)
    for _ in range(len(items) + 2):
        req = [m for m in got if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]
        if not req:
            break
        cmd, p1, lat, lon = items[req[-1].seq]
        got = gcs.send(_item(req[-1].seq, cmd, p1, lat, lon, mtype, frame))
        seen += got
    return seen


def _download(gcs, mtype, *, as_int=True):
    got = gcs.send(ml.MAVLink_mission_request_list_message(1, 1, mtype))
    count = [m.count for m in got if m.get_type() == "MISSION_COUNT"][0]
    req = ml.MAVLink_mission_request_int_message if as_int else ml.MAVLink_mission_request_message
    items = []
    for seq in range(count):
        items += [m for m in gcs.send(req(1, 1, seq, mtype)) if m.get_type().startswith("MISSION_ITEM")]
    gcs.send(ml.MAVLink_mission_ack_message(1, 1, ml.MAV_MISSION_ACCEPTED, mtype))
    return items


def _acks(msgs):
    return [m.type for m in msgs if m.get_type() == "MISSION_ACK"]


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_fence_upload_download_clear(flavour):
    clock, ap, gcs = _rig(flavour)
    items = _fence_items(((INCL, SQUARE), (EXCL, SQUARE[:3])))
    got = _upload(gcs, items, FENCE)
    assert _acks(got) == [ml.MAV_MISSION_ACCEPTED]
    reqs = [m.get_type() for m in got if m.get_type().startswith("MISSION_REQUEST")]
    if flavour == "px4":        # as the real PX4: item 0 with MISSION_REQUEST, the rest with _INT
        assert reqs == ["MISSION_REQUEST"] + ["MISSION_REQUEST_INT"] * 6
    else:
        assert reqs == ["MISSION_REQUEST_INT"] * 7
        total = [m.param_value for m in got if m.get_type() == "PARAM_VALUE" and m.param_id == "FENCE_TOTAL"]
        assert total == [7.0] and ap.params["FENCE_TOTAL"] == 7
    back = _download(gcs, FENCE)
    assert [(m.command, m.param1, m.x, m.y) for m in back] == [
        (c, p, int(round(la * 1e7)), int(round(lo * 1e7))) for c, p, la, lo in items]
    assert len(ap.fence.inclusions) == 1 and len(ap.fence.exclusions) == 1
    # MISSION_REQUEST (float) is answered with MISSION_ITEM in degrees
    flt = _download(gcs, FENCE, as_int=False)
    assert flt[0].get_type() == "MISSION_ITEM" and flt[0].x == pytest.approx(SQUARE[0][0], abs=1e-5)   # float32
    assert _acks(gcs.send(ml.MAVLink_mission_clear_all_message(1, 1, FENCE))) == [ml.MAV_MISSION_ACCEPTED]
    assert _download(gcs, FENCE) == [] and ap.fence.empty


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_mission_and_rally_round_trip(flavour):
    clock, ap, gcs = _rig(flavour)
    wps = [(ml.MAV_CMD_NAV_WAYPOINT, 0.0, LAT0 + 1e-4 * k, LON0) for k in range(4)]
    got = _upload(gcs, wps, MISSION, frame=6)
    assert _acks(got) == [ml.MAV_MISSION_ACCEPTED]
    back = _download(gcs, MISSION)
    assert len(back) == 4
    first = 1 if flavour == "ardupilot" else 0     # ArduPilot's item 0 is home
    assert [m.x for m in back[first:]] == [int(round(la * 1e7)) for _, _, la, _ in wps[first:]]
    if flavour == "ardupilot":
        assert "Flight plan received" in ap.statustexts
        assert back[0].x == int(round(LAT0 * 1e7))
    rally = [(ml.MAV_CMD_NAV_RALLY_POINT, 0.0, LAT0, LON0 + 2e-4)]
    assert _acks(_upload(gcs, rally, RALLY, frame=3)) == [ml.MAV_MISSION_ACCEPTED]
    assert [m.y for m in _download(gcs, RALLY)] == [int(round((LON0 + 2e-4) * 1e7))]
    for mtype in (MISSION, RALLY):
        assert _acks(gcs.send(ml.MAVLink_mission_clear_all_message(1, 1, mtype))) == [ml.MAV_MISSION_ACCEPTED]
    assert len(_download(gcs, MISSION)) == (1 if flavour == "ardupilot" else 0)
    assert _download(gcs, RALLY) == []


def test_ardupilot_results_no_space_sequence_denied_unsupported_frame():
    clock, ap, gcs = _rig("ardupilot")
    got = gcs.send(ml.MAVLink_mission_count_message(1, 1, 101, FENCE))
    assert _acks(got) == [ml.MAV_MISSION_NO_SPACE] and "Only 100 items are supported" in ap.statustexts
    assert _acks(gcs.send(ml.MAVLink_mission_count_message(1, 1, 3, 7))) == [ml.MAV_MISSION_UNSUPPORTED]
    gcs.send(ml.MAVLink_mission_count_message(1, 1, 4, FENCE))
    assert _acks(gcs.send(_item(2, INCL, 4, *SQUARE[2], FENCE))) == [ml.MAV_MISSION_INVALID_SEQUENCE]
    other = Gcs(ap, sysid=250)
    assert _acks(other.send(ml.MAVLink_mission_count_message(1, 1, 4, FENCE))) == [ml.MAV_MISSION_DENIED]
    assert _acks(other.send(ml.MAVLink_mission_request_list_message(1, 1, FENCE))) == [ml.MAV_MISSION_DENIED]
    assert _acks(gcs.send(ml.MAVLink_mission_clear_all_message(1, 1, FENCE))) == [ml.MAV_MISSION_ERROR]
    # the transfer went on: item 0 in a local frame is refused and ends it
    assert _acks(gcs.send(_item(0, INCL, 4, *SQUARE[0], FENCE, frame=1))) == [ml.MAV_MISSION_UNSUPPORTED_FRAME]
    assert not ap.mission.busy
    # vertex counts that do not add up: the fence is refused when complete, the old one kept
    bad = [(INCL, 4.0, la, lo) for la, lo in SQUARE[:3]]
    assert _acks(_upload(gcs, bad, FENCE)) == [ml.MAV_MISSION_ERROR] and ap.fence.empty


@pytest.mark.parametrize("flavour, resend_s", [("ardupilot", 1.0), ("px4", 0.25)])
def test_a_lost_request_is_resent(flavour, resend_s):
    clock, ap, gcs = _rig(flavour)
    first = gcs.send(ml.MAVLink_mission_count_message(1, 1, 4, FENCE))
    assert [m.seq for m in first if m.get_type().startswith("MISSION_REQUEST")] == [0]
    out = _run(clock, ap, gcs, resend_s * 0.8)
    assert not [m for m in out if m.get_type().startswith("MISSION_REQUEST")]
    out = _run(clock, ap, gcs, resend_s * 0.5)
    assert [m.seq for m in out if m.get_type().startswith("MISSION_REQUEST")] == [0]
    # answering the resent request completes the upload
    items = _fence_items()
    got = []
    for seq in range(4):
        cmd, p1, la, lo = items[seq]
        got += gcs.send(_item(seq, cmd, p1, la, lo, FENCE))
    assert _acks(got) == [ml.MAV_MISSION_ACCEPTED] and len(ap.fence.inclusions) == 1


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_a_partial_upload_times_out_cleanly(flavour):
    clock, ap, gcs = _rig(flavour)
    assert _acks(_upload(gcs, _fence_items(), FENCE)) == [ml.MAV_MISSION_ACCEPTED]
    before = ap.mission.items(FENCE)
    gcs.send(ml.MAVLink_mission_count_message(1, 1, 5, FENCE))
    gcs.send(_item(0, INCL, 5, *SQUARE[0], FENCE))
    gcs.send(_item(1, INCL, 5, *SQUARE[1], FENCE))
    timeout_s = 8.0 if flavour == "ardupilot" else 5.0
    out = _run(clock, ap, gcs, timeout_s - 0.5)
    assert ap.mission.busy and not _acks(out)
    out = _run(clock, ap, gcs, 1.0)
    assert not ap.mission.busy
    if flavour == "ardupilot":
        assert _acks(out) == [ml.MAV_MISSION_OPERATION_CANCELLED] and "Fence upload timeout" in ap.statustexts
    else:
        assert _acks(out) == [] and "Operation timeout" in ap.statustexts
    assert ap.mission.items(FENCE) == before and len(ap.fence.inclusions) == 1     # the old fence is kept
    out = _run(clock, ap, gcs, 3.0)
    assert not [m for m in out if m.get_type().startswith("MISSION_REQUEST")]      # nothing more asked
    assert _acks(_upload(gcs, _fence_items(), FENCE)) == [ml.MAV_MISSION_ACCEPTED]  # a new upload works


def test_px4_an_unacknowledged_download_keeps_it_busy_until_the_ack_or_the_timeout():
    """Measured on PX4 SITL: after an empty fence download without the client's MISSION_ACK, the next
    MISSION_COUNT got ACK ERROR ("WPM: IGN MISSION_COUNT: Busy"). ArduPilot's downloads hold nothing."""
    clock, ap, gcs = _rig("px4")
    got = gcs.send(ml.MAVLink_mission_request_list_message(1, 1, FENCE))
    assert [m.count for m in got if m.get_type() == "MISSION_COUNT"] == [0]
    assert ap.mission.busy
    out = gcs.send(ml.MAVLink_mission_count_message(1, 1, 4, FENCE))
    assert _acks(out) == [ml.MAV_MISSION_ERROR] and "WPM: IGN MISSION_COUNT: Busy" in ap.statustexts
    gcs.send(ml.MAVLink_mission_ack_message(1, 1, ml.MAV_MISSION_ACCEPTED, FENCE))
    assert not ap.mission.busy
    assert _acks(_upload(gcs, _fence_items(), FENCE)) == [ml.MAV_MISSION_ACCEPTED]
    gcs.send(ml.MAVLink_mission_request_list_message(1, 1, FENCE))       # again, never acknowledged
    _run(clock, ap, gcs, 5.5)
    assert not ap.mission.busy and ap.statustexts.count("Operation timeout") == 1
    _c, ap2, gcs2 = _rig("ardupilot")
    gcs2.send(ml.MAVLink_mission_request_list_message(1, 1, FENCE))
    assert _acks(_upload(gcs2, _fence_items(), FENCE)) == [ml.MAV_MISSION_ACCEPTED]


def test_ardupilot_refuses_to_clear_the_mission_it_is_running_armed_in_auto():
    """AP_Mission::clear: not while armed with the mission running; disarmed it clears."""
    clock, ap, gcs = _rig("ardupilot")
    ap.armed, ap.mode = True, "AUTO"
    assert _acks(gcs.send(ml.MAVLink_mission_clear_all_message(1, 1, MISSION))) == [ml.MAV_MISSION_ERROR]
    assert _acks(gcs.send(ml.MAVLink_mission_clear_all_message(1, 1, FENCE))) == [ml.MAV_MISSION_ACCEPTED]
    ap.armed = False
    assert _acks(gcs.send(ml.MAVLink_mission_clear_all_message(1, 1, MISSION))) == [ml.MAV_MISSION_ACCEPTED]


def test_px4_lost_final_ack_is_acknowledged_again():
    clock, ap, gcs = _rig("px4")
    items = _fence_items()
    assert _acks(_upload(gcs, items, FENCE)) == [ml.MAV_MISSION_ACCEPTED]
    cmd, p1, la, lo = items[-1]
    assert _acks(gcs.send(_item(3, cmd, p1, la, lo, FENCE))) == [ml.MAV_MISSION_ACCEPTED]


def test_replies_go_to_the_requesting_link_telemetry_and_texts_to_every_link():
    clock = ManualClock()
    ap = Autopilot(AutopilotConfig(sysid=1, gps_lock_s=0.0), BoatState.at(LAT0, LON0), clock, default_link=False)
    a, b = Gcs(ap, "a"), Gcs(ap, "b", sysid=250)
    ap.step(0.0)                                  # the start-up texts and first telemetry, to both
    out = ap.handle(a.codec.encode(ml.MAVLink_mission_request_list_message(1, 1, FENCE)), "a")
    assert [m.get_type() for m in a.take(out)] == ["MISSION_COUNT"] and b.take(out) == []
    out = ap.handle(a.codec.encode(ml.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)), "a")
    assert [m.get_type() for m in a.take(out)] == ["COMMAND_ACK"] and b.take(out) == []
    # a stream rate set on link a changes only link a
    ap.handle(a.codec.encode(ml.MAVLink_command_long_message(1, 1, 511, 0, 33, 1e6, 0, 0, 0, 0, 0)), "a")
    got_a, got_b = [], []
    for _ in range(20):
        clock.advance(0.1)
        out = ap.step(0.1)
        got_a += a.take(out)
        got_b += b.take(out)
    n = lambda ms, t: sum(m.get_type() == t for m in ms)
    assert n(got_a, "GLOBAL_POSITION_INT") in (2, 3) and n(got_b, "GLOBAL_POSITION_INT") == 20
    assert n(got_a, "HEARTBEAT") == n(got_b, "HEARTBEAT") >= 2
    # each link has its own sequence numbers (no false packet loss at a ground station)
    seqs = [m.get_seq() for m in got_b]
    assert all((y - x) % 256 == 1 for x, y in zip(seqs, seqs[1:]))
    # a parameter change is heard on every link
    out = ap.handle(b.codec.encode(ml.MAVLink_param_set_message(1, 1, b"FENCE_ENABLE", 1.0, 9)), "b")
    assert [m.param_id for m in a.take(out) if m.get_type() == "PARAM_VALUE"] == ["FENCE_ENABLE"]


# ---------------------------------------------------------------------------- over loopback
def _tcp_client(port):
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    s.settimeout(0.2)
    return s


_BACKLOG: dict = {}


def _recv_until(sock, codec, pred, timeout_s=10.0):
    """The first message matching ``pred``; the messages read after it are kept for the next call."""
    backlog = _BACKLOG.setdefault(id(sock), [])
    t_end = time.monotonic() + timeout_s
    while True:
        while backlog:
            m = backlog.pop(0)
            if pred(m):
                return m
        if time.monotonic() > t_end:
            raise AssertionError("no matching message")
        try:
            backlog += codec.decode(sock.recv(65536), stream=True)
        except socket.timeout:
            continue


def test_fence_upload_over_a_ground_station_tcp_port_then_download_on_the_other():
    """ArduPilot flavour (DESIGN sec. 7: upload on one client, a second client downloads the same items)."""
    cfg = WorldConfig(boats=[BoatSpec("b1", 1, 0, LON0, LAT0, gps_lock_s=0.0)], speedup=5.0, gcs_tcp_base=0)
    with BackgroundWorld(cfg) as bw:
        p1, p2 = bw.gcs_ports("b1")
        s1, s2 = _tcp_client(p1), _tcp_client(p2)
        try:
            c1, c2 = Codec(255, 190), Codec(254, 190)
            items = _fence_items()
            s1.sendall(c1.encode(ml.MAVLink_mission_count_message(1, 1, len(items), FENCE)))
            for _ in range(len(items)):
                req = _recv_until(s1, c1, lambda m: m.get_type() == "MISSION_REQUEST_INT")
                cmd, p1_, la, lo = items[req.seq]
                s1.sendall(c1.encode(_item(req.seq, cmd, p1_, la, lo, FENCE)))
            ack = _recv_until(s1, c1, lambda m: m.get_type() == "MISSION_ACK")
            assert ack.type == ml.MAV_MISSION_ACCEPTED and ack.target_system == 255
            _recv_until(s1, c1, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "FENCE_TOTAL")
            s2.sendall(c2.encode(ml.MAVLink_mission_request_list_message(1, 1, FENCE)))
            cnt = _recv_until(s2, c2, lambda m: m.get_type() == "MISSION_COUNT")
            assert cnt.count == 4 and cnt.target_system == 254
            got = []
            for seq in range(4):
                s2.sendall(c2.encode(ml.MAVLink_mission_request_int_message(1, 1, seq, FENCE)))
                got.append(_recv_until(s2, c2, lambda m: m.get_type() == "MISSION_ITEM_INT"))
            assert [(m.command, m.param1) for m in got] == [(INCL, 4.0)] * 4
        finally:
            s1.close()
            s2.close()
        assert bw.call(lambda w: len(w.autopilots["b1"].fence.inclusions)) == 1


MAVSDK_CLIENT = textwrap.dedent("""
    import asyncio, json, sys
    from mavsdk.asyncio import Mavsdk, Configuration, ComponentType
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync, MissionItem
    from mavsdk.asyncio.plugins.geofence import GeofenceAsync, GeofenceData, Polygon, Point, FenceType

    def say(**kw):
        sys.stdout.write(json.dumps(kw) + "\\n"); sys.stdout.flush()

    def raw(x):
        return [[i.seq, i.command, i.param1, i.x, i.y, i.mission_type] for i in x]

    async def main(port):
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await m.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=20)
        if system is None:
            say(step="no_autopilot"); return
        mr, gf = MissionRawAsync(system), GeofenceAsync(system)
        wps = [MissionItem(k, 6, 16, 1 if k == 0 else 0, 1, 0, 0, 0, float("nan"),
                           int((-33.83 + 1e-4 * k) * 1e7), int(151.30 * 1e7), 0.0, 0) for k in range(3)]
        await mr.upload_mission(wps)
        say(step="mission", items=raw(await mr.download_mission()))
        await mr.clear_mission()
        try:
            left = raw(await mr.download_mission())
        except Exception as exc:
            left = str(type(exc).__name__)
        say(step="cleared", items=left)
        square = [Point(-33.829, 151.299), Point(-33.829, 151.301), Point(-33.831, 151.301), Point(-33.831, 151.299)]
        hole = [Point(-33.8299, 151.2999), Point(-33.8299, 151.3001), Point(-33.8301, 151.3)]
        await gf.upload_geofence(GeofenceData([Polygon(square, FenceType.INCLUSION), Polygon(hole, FenceType.EXCLUSION)], []))
        say(step="fence", items=raw(await mr.download_geofence()))
        rally = [MissionItem(0, 3, 5100, 0, 1, 0, 0, 0, 0, int(-33.8305 * 1e7), int(151.3005 * 1e7), 0.0, 2)]
        await mr.upload_rally_points(rally)
        say(step="rally", items=raw(await mr.download_rallypoints()))
        await gf.clear_geofence()
        say(step="fence_cleared")

    asyncio.run(main(int(sys.argv[1])))
""")


def test_mavsdk_mission_raw_and_geofence_against_px4(tmp_path):
    script = tmp_path / "mavsdk_mission.py"
    script.write_text(MAVSDK_CLIENT)
    cfg = WorldConfig(boats=[BoatSpec("b1", 1, 0, LON0, LAT0, flavour="px4", gps_lock_s=0.0)], speedup=2.0)
    with BackgroundWorld(cfg) as bw:
        p = subprocess.Popen([sys.executable, str(script), str(bw.autopilot_port("b1"))], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True)
        try:
            out, _ = p.communicate(timeout=90)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait(10)
        recs = {r["step"]: r for r in map(json.loads, out.splitlines())}
        stores = bw.call(lambda w: {t: [(i.command, i.param1) for i in w.autopilots["b1"].mission.items(t)]
                                    for t in (MISSION, FENCE, RALLY)})
    assert "no_autopilot" not in recs, out
    assert [i[1] for i in recs["mission"]["items"]] == [16, 16, 16]
    assert [i[3] for i in recs["mission"]["items"]] == [int((-33.83 + 1e-4 * k) * 1e7) for k in range(3)]
    assert recs["cleared"]["items"] in ([], "MissionRawError")
    fence = recs["fence"]["items"]
    assert [(i[1], i[2]) for i in fence] == [(INCL, 4.0)] * 4 + [(EXCL, 3.0)] * 3
    assert [i[1] for i in recs["rally"]["items"]] == [5100]
    assert "fence_cleared" in recs
    assert stores[MISSION] == [] and stores[FENCE] == [] and stores[RALLY] == [(5100, 0.0)]
