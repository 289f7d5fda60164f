"""Fence enforcement in the mock autopilot (ArduPilot Rover and PX4 rules), the SYS_STATUS health bits
and POSITION_TARGET_GLOBAL_INT, sans-IO on a manual clock, judged by the TRUE state."""

import pytest

from sitl_mock.mav import mavlink2 as ml
from sitl_mock.mission import FENCE
from test_mock_autopilot import LAT0, LON0, VEL_ONLY, Rig

INCL = ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
EXCL = ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION


def _ll(r, north_m, east_m):
    return r.ap.state.frame.to_latlon(r.ap.state.north_m * 0 + north_m, east_m)


def _upload_fence(r, polys):
    """polys: [(command, [(north_m, east_m), ...])] relative to the start; every request answered."""
    items = [(cmd, len(v), *_ll(r, n, e)) for cmd, v in polys for n, e in v]
    got = r.send(ml.MAVLink_mission_count_message(1, 1, len(items), FENCE))
    for _ in range(len(items)):
        seq = [m.seq for m in got if m.get_type().startswith("MISSION_REQUEST")][-1]
        cmd, n, lat, lon = items[seq]
        got = r.send(ml.MAVLink_mission_item_int_message(1, 1, seq, 0, cmd, 0, 1, n, 0, 0, 0, int(round(lat * 1e7)),
                                                         int(round(lon * 1e7)), 0.0, FENCE))
    assert [m.type for m in got if m.get_type() == "MISSION_ACK"] == [ml.MAV_MISSION_ACCEPTED]


def _set(r, name, value):
    r.send(ml.MAVLink_param_set_message(1, 1, name.encode(), float(value), ml.MAV_PARAM_TYPE_REAL32))
    assert r.ap.params[name] == value


def _status(r):
    return [m for m in r.run(1.0) if m.get_type() == "SYS_STATUS"][-1]


BOX = [(-20.0, -20.0), (20.0, -20.0), (20.0, 20.0), (-20.0, 20.0)]     # 40 m square about the start


def test_sys_status_prearm_bit_follows_arming_and_no_geofence_breach_without_a_fence():
    r = Rig(gps_lock_s=2.0)
    st = _status(r)
    assert st.onboard_control_sensors_present & ml.MAV_SYS_STATUS_PREARM_CHECK
    assert not st.onboard_control_sensors_health & ml.MAV_SYS_STATUS_PREARM_CHECK
    assert r.cmd(400, 1) == ml.MAV_RESULT_FAILED
    r.run(1.5)
    st = _status(r)
    assert st.onboard_control_sensors_health & ml.MAV_SYS_STATUS_PREARM_CHECK
    assert r.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED
    # no fence: MAVProxy's rule (present and enabled and not healthy = breach) never fires
    fence = ml.MAV_SYS_STATUS_GEOFENCE
    assert not st.onboard_control_sensors_present & fence and st.onboard_control_sensors_health & fence
    names = {m.param_id for m in r.send(ml.MAVLink_param_request_list_message(1, 1))
             if m.get_type() == "PARAM_VALUE"}
    assert {"FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_MARGIN", "FENCE_TOTAL"} <= names
    assert (r.ap.params["FENCE_ENABLE"], r.ap.params["FENCE_TYPE"], r.ap.params["FENCE_ACTION"]) == (0, 6, 1)


@pytest.mark.parametrize("action, mode", [(2, "HOLD"), (1, "RTL"), (0, "GUIDED")])
def test_ardupilot_breach_statustext_action_health_bit_and_outward_setpoints_refused(action, mode):
    r = Rig()
    r.run(0.1)
    _upload_fence(r, [(INCL, BOX)])
    _set(r, "FENCE_ENABLE", 1)
    _set(r, "FENCE_TYPE", 4)              # polygon only (6 adds FENCE_RADIUS about home)
    _set(r, "FENCE_ACTION", action)
    st = _status(r)
    assert st.onboard_control_sensors_enabled & ml.MAV_SYS_STATUS_GEOFENCE
    assert st.onboard_control_sensors_health & ml.MAV_SYS_STATUS_GEOFENCE
    r.guided()
    for _ in range(150):                                     # north, out through the edge at 20 m
        r.run(0.1, every=lambda: r.velocity(3.0, 0.0))
        if r.ap.fence_breaches:
            break
    assert r.ap.fence_breached and "Polygon fence breached" in r.texts()
    assert r.ap.mode == mode
    st = [m for m in r.run(1.0, every=lambda: r.velocity(3.0, 0.0)) if m.get_type() == "SYS_STATUS"][-1]
    assert not st.onboard_control_sensors_health & ml.MAV_SYS_STATUS_GEOFENCE
    n_out = r.ap.state.north_m
    print(f"FENCE_ACTION {action}: {mode}, breached {n_out - 20:.1f} m beyond the edge")
    if mode != "GUIDED":
        return
    # report only: still GUIDED; a setpoint further out is refused, one back in is accepted
    refused = r.ap.counters["setpoints_refused_fence"]
    r.run(3.0, every=lambda: r.velocity(3.0, 0.0))
    assert r.ap.counters["setpoints_refused_fence"] > refused
    assert r.ap.state.north_m < n_out + 8.0 and abs(r.ap.state.speed_m_s) < 0.5      # stopped, not driven out
    r.run(10.0, every=lambda: r.velocity(-3.0, 0.0))
    assert r.ap.state.north_m < 20.0 and not r.ap.fence_breached


def test_ardupilot_fence_enable_off_means_no_breach_and_exclusion_polygons_count():
    r = Rig()
    r.run(0.1)
    hole = [(5.0, -5.0), (15.0, -5.0), (15.0, 5.0), (5.0, 5.0)]
    _upload_fence(r, [(INCL, BOX), (EXCL, hole)])
    r.guided()
    r.run(5.0, every=lambda: r.velocity(3.0, 0.0))
    assert not r.ap.fence_breached                  # FENCE_ENABLE 0 (the default): nothing enforced
    r2 = Rig()
    r2.run(0.1)
    _upload_fence(r2, [(INCL, BOX), (EXCL, hole)])
    _set(r2, "FENCE_ENABLE", 1)
    _set(r2, "FENCE_ACTION", 2)
    r2.guided()
    r2.run(5.0, every=lambda: r2.velocity(3.0, 0.0))
    assert r2.ap.fence_breached and r2.ap.mode == "HOLD" and 5.0 < r2.ap.state.north_m < 20.0


def test_px4_breach_with_gf_action_2_gives_the_texts_and_hold():
    r = Rig("px4")
    r.run(0.1)
    _upload_fence(r, [(INCL, BOX)])
    assert r.ap.params["GF_ACTION"] == 2
    assert r.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED
    r.velocity(3.0, 0.0)
    assert r.cmd(176, 1, 6, 0) == ml.MAV_RESULT_ACCEPTED
    r.run(12.0, every=lambda: r.velocity(3.0, 0.0))
    texts = r.ap.statustexts
    assert "Geofence: approaching or outside geofence" in texts and "Failsafe activated" in texts
    assert r.ap.mode == "HOLD" and r.ap.armed
    r.run(5.0)
    assert abs(r.ap.state.speed_m_s) < 1e-6


def test_position_target_global_int_reports_the_setpoint_in_guided():
    r = Rig()
    r.run(0.1)
    r.guided()
    out = r.run(1.0, every=lambda: r.velocity(1.5, -0.5))
    pt = [m for m in out if m.get_type() == "POSITION_TARGET_GLOBAL_INT"]
    assert 3 <= len(pt) <= 5                            # 4 Hz
    assert (pt[-1].vx, pt[-1].vy) == pytest.approx((1.5, -0.5)) and pt[-1].type_mask & 0x7 == 0x7
    assert pt[-1].type_mask & VEL_ONLY == VEL_ONLY
    lat, lon = _ll(r, 30.0, 10.0)
    r.send(ml.MAVLink_set_position_target_global_int_message(0, 1, 1, 6, 0x0DF8, int(round(lat * 1e7)),
                                                             int(round(lon * 1e7)), 0, 0, 0, 0, 0, 0, 0, 0, 0))
    pt = [m for m in r.run(1.0) if m.get_type() == "POSITION_TARGET_GLOBAL_INT"]
    assert pt and pt[-1].type_mask == 0xFFF8 and pt[-1].coordinate_frame == ml.MAV_FRAME_GLOBAL
    assert (pt[-1].lat_int, pt[-1].lon_int) == (int(round(lat * 1e7)), int(round(lon * 1e7)))
    assert r.cmd(176, 1, 4) == ml.MAV_RESULT_ACCEPTED   # HOLD: nothing to report
    assert not [m for m in r.run(1.0) if m.get_type() == "POSITION_TARGET_GLOBAL_INT"]
