"""The mock autopilot's state machine, sans-IO on a manual clock (DESIGN sec. 7 behaviours)."""

import math

import pytest

from sitl_mock.autopilot import Autopilot, AutopilotConfig, px4_custom_mode
from sitl_mock.clock import ManualClock
from sitl_mock.dynamics import BoatParams, BoatState
from sitl_mock.mav import Codec, mavlink2 as ml, signing_key

LAT0, LON0 = -33.83, 151.30
VEL_ONLY = 0x0DC7
MAVSDK_MASK = 0x09C7          # velocity + yaw used (MAVSDK offboard)


class Rig:
    """An autopilot, a manual clock and a ground station codec."""

    def __init__(self, flavour="ardupilot", *, gps_lock_s=0.0, key=None, client_key=None, **cfg):
        self.clock = ManualClock()
        boat = cfg.pop("boat", BoatParams(max_speed_m_s=5.0, max_accel_m_s2=2.0, max_turn_rate_deg_s=90.0))
        self.ap = Autopilot(AutopilotConfig(sysid=1, flavour=flavour, gps_lock_s=gps_lock_s, signing_key=key,
                                            boat=boat, **cfg),
                            BoatState.at(LAT0, LON0), self.clock)
        self.gcs = Codec(255, 190, key=client_key)
        self.inbox = []

    def send(self, msg):
        out = [m for d in self.ap.receive(self.gcs.encode(msg)) for m in self.gcs.decode(d)]
        self.inbox += out
        return out

    def run(self, sim_s, dt=0.05, every=None):
        """Advance sim_s seconds; call every() before each step if given."""
        out = []
        for _ in range(int(round(sim_s / dt))):
            if every is not None:
                every()
            self.clock.advance(dt)
            out += [m for d in self.ap.update(dt) for m in self.gcs.decode(d)]
        self.inbox += out
        return out

    def cmd(self, command, *p, target=1):
        p = list(p) + [0.0] * (7 - len(p))
        acks = [m for m in self.send(ml.MAVLink_command_long_message(target, 1, command, 0, *p))
                if m.get_type() == "COMMAND_ACK"]
        return acks[0].result if acks else None

    def velocity(self, vn, ve, *, mask=VEL_ONLY, yaw=0.0, target=1):
        return self.send(ml.MAVLink_set_position_target_global_int_message(
            0, target, 1, 6, mask, 0, 0, 0, vn, ve, 0, 0, 0, 0, yaw, 0))

    def texts(self):
        return [m.text for m in self.inbox if m.get_type() == "STATUSTEXT"]

    def guided(self):
        assert self.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED
        assert self.cmd(176, 1, 15) == ml.MAV_RESULT_ACCEPTED


def test_cold_start_refuses_arming_with_a_reason_until_position_valid():
    r = Rig(gps_lock_s=5.0)
    out = r.run(1.0)
    gps = [m for m in out if m.get_type() == "GPS_RAW_INT"]
    assert gps and all(m.fix_type == ml.GPS_FIX_TYPE_NO_FIX for m in gps)
    assert not [m for m in out if m.get_type() == "HOME_POSITION"]
    # ArduPilot sends GLOBAL_POSITION_INT before the fix, at lat = lon = 0 (measured on SITL)
    gpi = [m for m in out if m.get_type() == "GLOBAL_POSITION_INT"]
    assert gpi and all((m.lat, m.lon, m.vx, m.vy) == (0, 0, 0, 0) for m in gpi)
    assert r.cmd(400, 1) == ml.MAV_RESULT_FAILED
    assert "PreArm: Need Position Estimate" in r.texts()
    assert r.cmd(176, 1, 15) == ml.MAV_RESULT_FAILED            # GUIDED needs a position
    assert not r.ap.armed
    out = r.run(4.5)
    assert [m for m in out if m.get_type() == "GLOBAL_POSITION_INT" and m.lat == round(LAT0 * 1e7)]
    assert r.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED and r.ap.armed


def test_px4_cold_start_arming_temporarily_rejected():
    r = Rig("px4", gps_lock_s=5.0)
    r.run(0.5)
    assert r.cmd(400, 1, math.nan, *[math.nan] * 5) == ml.MAV_RESULT_TEMPORARILY_REJECTED
    assert any("no valid global position" in t for t in r.texts())


@pytest.mark.parametrize("flavour,params,result", [
    ("ardupilot", (1, 99), ml.MAV_RESULT_FAILED),                 # no such Rover mode
    ("ardupilot", (1, 9), ml.MAV_RESULT_FAILED),                  # CIRCLE: known, not in the mock
    ("ardupilot", (1, 10), ml.MAV_RESULT_FAILED),                 # AUTO without a mission
    ("ardupilot", (0, 15), ml.MAV_RESULT_UNSUPPORTED),            # custom-mode flag missing
    ("ardupilot", (1, 4), ml.MAV_RESULT_ACCEPTED),                # HOLD
    ("px4", (1, 4, 4), ml.MAV_RESULT_TEMPORARILY_REJECTED),       # Mission without a mission
    ("px4", (1, 6, 0), ml.MAV_RESULT_TEMPORARILY_REJECTED),       # OFFBOARD without a setpoint stream
    ("px4", (1, 4, 3), ml.MAV_RESULT_ACCEPTED),                   # Hold
    ("px4", (1, 1, 0), ml.MAV_RESULT_ACCEPTED),                   # Manual
])
def test_mode_change_results(flavour, params, result):
    r = Rig(flavour)
    r.run(0.1)
    before = r.ap.mode
    assert r.cmd(176, *params) == result
    if result != ml.MAV_RESULT_ACCEPTED:
        assert r.ap.mode == before


def test_unsupported_command_is_acked_unsupported_never_silent():
    r = Rig()
    assert r.cmd(ml.MAV_CMD_NAV_TAKEOFF) == ml.MAV_RESULT_UNSUPPORTED
    assert r.cmd(ml.MAV_CMD_REQUEST_MESSAGE, 9999) == ml.MAV_RESULT_UNSUPPORTED


def test_set_mode_message_is_acked_with_its_message_id():
    r = Rig()
    out = r.send(ml.MAVLink_set_mode_message(1, 1, 15))
    ack = [m for m in out if m.get_type() == "COMMAND_ACK"][0]
    assert ack.command == ml.MAVLINK_MSG_ID_SET_MODE and ack.result == ml.MAV_RESULT_ACCEPTED
    assert r.ap.mode == "GUIDED"


def test_another_system_id_is_ignored():
    r = Rig()
    assert r.cmd(400, 1, target=2) is None          # no ACK at all
    assert not r.ap.armed
    r.guided()
    r.run(1.0, every=lambda: r.velocity(3.0, 0.0, target=7))
    assert r.ap.state.speed_m_s == 0.0 and r.ap.counters["ignored_other_target"] == 21
    assert r.cmd(400, 1, target=0) == ml.MAV_RESULT_ACCEPTED     # broadcast is for everyone


def test_zero_velocity_means_stop_and_face_north():
    r = Rig()
    r.guided()
    r.run(4.0, every=lambda: r.velocity(0.0, 3.0))              # east at 3 m/s
    assert math.degrees(r.ap.state.heading_rad) == pytest.approx(90.0, abs=0.5)
    assert r.ap.state.speed_m_s == pytest.approx(3.0)
    r.run(4.0, every=lambda: r.velocity(0.0, 0.0))
    assert r.ap.state.speed_m_s == pytest.approx(0.0, abs=1e-9)
    assert math.degrees(r.ap.state.heading_rad) == pytest.approx(0.0, abs=1e-6)


def test_never_reverses_a_southward_command_turns_it_round():
    r = Rig()
    r.guided()
    r.run(3.0, every=lambda: r.velocity(3.0, 0.0))
    speeds = []
    r.run(6.0, every=lambda: (r.velocity(-3.0, 0.0), speeds.append(r.ap.state.speed_m_s)))
    assert min(speeds) >= 0.0
    assert abs(math.degrees(r.ap.state.heading_rad)) == pytest.approx(180.0, abs=0.5)
    assert r.ap.state.speed_m_s == pytest.approx(3.0)


def test_used_yaw_replaces_the_heading_and_negative_vx_reverses():
    """MAVSDK's mask (yaw used) against ArduPilot: yaw 0 with vx < 0 drives backwards."""
    r = Rig(boat=BoatParams(max_speed_m_s=5.0, max_reverse_speed_m_s=2.0, max_accel_m_s2=2.0,
                              max_turn_rate_deg_s=45.0))
    r.guided()
    r.run(3.0, every=lambda: r.velocity(-3.0, 0.0, mask=MAVSDK_MASK, yaw=0.0))
    assert r.ap.state.speed_m_s == pytest.approx(-2.0)        # reverse, at the reverse limit
    assert r.ap.state.north_m < -3.0
    assert math.degrees(r.ap.state.heading_rad) == pytest.approx(0.0, abs=1e-6)


def test_px4_ignores_yaw_and_goes_where_the_velocity_points():
    r = Rig("px4")
    r.run(0.1)
    assert r.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED
    r.velocity(-3.0, 0.0, mask=MAVSDK_MASK, yaw=0.0)
    assert r.cmd(176, 1, 6, 0) == ml.MAV_RESULT_ACCEPTED
    speeds = []
    r.run(5.0, every=lambda: (r.velocity(-3.0, 0.0, mask=MAVSDK_MASK), speeds.append(r.ap.state.speed_m_s)))
    assert min(speeds) >= 0.0 and r.ap.state.speed_m_s == pytest.approx(3.0)
    assert abs(math.degrees(r.ap.state.heading_rad)) == pytest.approx(180.0, abs=0.5)


def test_local_ned_dropped_until_ekf_origin_set():
    r = Rig(ekf_origin_auto=False)
    r.guided()

    def local():
        r.send(ml.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, VEL_ONLY, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0))
    r.run(1.0, every=local)
    assert r.ap.state.speed_m_s == 0.0 and r.ap.counters["setpoints_dropped_no_origin"] == 20
    assert not [t for t in r.texts() if "Ignoring" in t]       # silently
    r.send(ml.MAVLink_set_gps_global_origin_message(1, int(LAT0 * 1e7), int(LON0 * 1e7), 0))
    r.run(3.0, every=local)
    assert r.ap.state.speed_m_s == pytest.approx(2.0)
    assert r.ap.counters["setpoints_accepted"] == 60


def test_local_ned_works_once_the_origin_is_set_automatically_at_gps_lock():
    r = Rig(gps_lock_s=1.0)
    r.run(1.2)
    out = r.send(ml.MAVLink_command_long_message(1, 1, ml.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 ml.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0))
    origin = [m for m in out if m.get_type() == "GPS_GLOBAL_ORIGIN"][0]
    assert origin.latitude == round(LAT0 * 1e7)
    r.guided()
    r.run(3.0, every=lambda: r.send(ml.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, VEL_ONLY, 0, 0, 0, 0, -2.0, 0, 0, 0, 0, 0, 0)))
    assert r.ap.state.east_m < -2.0


def test_position_target_is_reached_and_held_without_timeout():
    r = Rig()
    r.guided()
    lat, lon = r.ap.state.frame.to_latlon(30.0, 40.0)           # 50 m away
    r.send(ml.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 6, 0x0DF8, int(round(lat * 1e7)), int(round(lon * 1e7)), 0, 0, 0, 0, 0, 0, 0, 0, 0))
    r.run(40.0)
    assert math.hypot(r.ap.state.north_m - 30.0, r.ap.state.east_m - 40.0) <= 1.0 + 0.05
    assert abs(r.ap.state.speed_m_s) < 1e-6
    assert not [t for t in r.texts() if "target not received" in t]


def test_guided_timeout_fires_after_3_s_and_only_then():
    r = Rig()
    r.guided()
    r.run(2.0, every=lambda: r.velocity(3.0, 0.0))
    r.run(2.9)
    assert not [t for t in r.texts() if "target not received" in t] and r.ap.state.speed_m_s > 2.9
    r.run(0.3)
    assert "target not received last 3secs, stopping" in r.texts()
    r.run(3.0)
    assert r.ap.state.speed_m_s == 0.0 and r.ap.mode == "GUIDED"


def test_px4_offboard_loss_goes_to_posctl_critical_still_armed():
    """DESIGN sec. 7 (real PX4 SITL): stream stops -> after COM_OF_LOSS_T "Failsafe activated", POSCTL
    (0x00030000), system_status CRITICAL, still armed; the boat stops."""
    r = Rig("px4")
    r.run(0.1)
    assert r.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED
    r.velocity(2.0, 0.0)
    assert r.cmd(176, 1, 6, 0) == ml.MAV_RESULT_ACCEPTED
    r.run(3.0, every=lambda: r.velocity(2.0, 0.0))
    assert r.ap.mode == "OFFBOARD" and r.ap.state.speed_m_s == pytest.approx(2.0)
    r.run(0.9)
    assert r.ap.mode == "OFFBOARD"
    r.run(0.2)
    assert r.ap.mode == "POSCTL" and r.ap.armed
    assert "Failsafe activated" in r.texts()
    hb = [m for m in r.run(1.0) if m.get_type() == "HEARTBEAT"][-1]
    assert hb.custom_mode == 0x00030000 and hb.autopilot == ml.MAV_AUTOPILOT_PX4
    assert hb.system_status == ml.MAV_STATE_CRITICAL and hb.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
    r.run(3.0)
    assert abs(r.ap.state.speed_m_s) < 1e-6
    # a mode chosen by a client ends the failsafe
    assert r.cmd(176, 1, 4, 3) == ml.MAV_RESULT_ACCEPTED
    hb = [m for m in r.run(1.0) if m.get_type() == "HEARTBEAT"][-1]
    assert hb.system_status == ml.MAV_STATE_ACTIVE


def test_px4_after_a_disarm_in_offboard_arming_is_refused_until_hold():
    """DESIGN sec. 7: after a disarm the mode reads OFFBOARD; arming is refused ("Resolve system health
    failures first") until HOLD is set; disarmed, the loss of the stream is no failsafe."""
    r = Rig("px4")
    r.run(0.1)
    assert r.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED
    r.velocity(1.0, 0.0)
    assert r.cmd(176, 1, 6, 0) == ml.MAV_RESULT_ACCEPTED
    r.run(1.0, every=lambda: r.velocity(1.0, 0.0))
    assert r.cmd(400, 0) == ml.MAV_RESULT_ACCEPTED
    r.run(3.0)
    assert r.ap.mode == "OFFBOARD" and not r.ap.armed and "Failsafe activated" not in r.texts()
    assert r.cmd(400, 1) == ml.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Arming denied: Resolve system health failures first" in r.ap.statustexts     # 51 chars: 2 chunks
    st = [m for m in r.run(1.0) if m.get_type() == "SYS_STATUS"][-1]
    assert not st.onboard_control_sensors_health & ml.MAV_SYS_STATUS_PREARM_CHECK
    assert r.cmd(176, 1, 4, 3) == ml.MAV_RESULT_ACCEPTED
    st = [m for m in r.run(1.0) if m.get_type() == "SYS_STATUS"][-1]
    assert st.onboard_control_sensors_health & ml.MAV_SYS_STATUS_PREARM_CHECK
    assert r.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED


def test_px4_setpoints_outside_offboard_are_not_obeyed():
    r = Rig("px4")
    r.run(0.1)
    r.cmd(400, 1)
    r.run(2.0, every=lambda: r.velocity(2.0, 0.0))
    assert r.ap.mode == "HOLD" and r.ap.state.speed_m_s == 0.0
    assert r.ap.counters["setpoints_ignored_mode"] == 40


def test_signing_signed_client_works_unsigned_and_wrong_key_refused():
    key = signing_key("boat one secret")
    r = Rig(key=key, client_key=key)
    r.guided()                                              # signed commands accepted
    r.run(1.0, every=lambda: r.velocity(2.0, 0.0))
    assert r.ap.state.speed_m_s > 1.5
    r.run(5.0)                                              # guided timeout: stopped
    assert r.ap.state.speed_m_s == 0.0
    unsigned, wrong = Codec(255, 191), Codec(255, 192, key=signing_key("not the key"))
    n0 = dict(r.ap.counters)
    for _ in range(20):
        for codec in (unsigned, wrong):
            sp = ml.MAVLink_set_position_target_global_int_message(0, 1, 1, 6, VEL_ONLY, 0, 0, 0, 3.0, 0, 0,
                                                                   0, 0, 0, 0, 0)
            assert r.ap.receive(codec.encode(sp)) == []
        r.run(0.1)
    assert r.ap.state.speed_m_s == 0.0
    assert r.ap.counters["refused_unsigned"] - n0["refused_unsigned"] == 20
    assert r.ap.counters["refused_bad_signature"] - n0["refused_bad_signature"] == 20
    assert r.ap.counters["setpoints_received"] == n0["setpoints_received"]
    # an unsigned ARM is refused too, but a GCS heartbeat gets through
    r.ap.receive(unsigned.encode(ml.MAVLink_command_long_message(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)))
    assert r.ap.armed
    before = r.ap.counters["messages_in"]
    r.ap.receive(unsigned.encode(ml.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
    assert r.ap.counters["messages_in"] == before + 1


def test_what_mavsdk_needs_home_version_interval_ping():
    r = Rig("px4", gps_lock_s=1.0)
    r.run(0.2)
    out = r.send(ml.MAVLink_command_long_message(1, 1, 512, 0, 242, *[math.nan] * 6))
    assert [m.result for m in out if m.get_type() == "COMMAND_ACK"] == [ml.MAV_RESULT_FAILED]   # no home yet
    r.run(1.0)
    out = r.send(ml.MAVLink_command_long_message(1, 1, 512, 0, 242, *[math.nan] * 6))
    assert [m.get_type() for m in out] == ["COMMAND_ACK", "HOME_POSITION"]
    assert out[1].latitude == round(LAT0 * 1e7) and out[1].longitude == round(LON0 * 1e7)
    out = r.send(ml.MAVLink_command_long_message(1, 1, 512, 0, 148, *[math.nan] * 6))
    ver = [m for m in out if m.get_type() == "AUTOPILOT_VERSION"][0]
    assert ver.capabilities & ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert r.cmd(511, ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200000) == ml.MAV_RESULT_ACCEPTED   # 5 Hz
    n = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in r.run(10.0))
    assert 49 <= n <= 51
    out = r.send(ml.MAVLink_ping_message(123456, 7, 0, 0))
    pong = [m for m in out if m.get_type() == "PING"][0]
    assert (pong.seq, pong.time_usec, pong.target_system, pong.target_component) == (7, 123456, 255, 190)


def test_params_read_and_set_change_the_speed_cap():
    r = Rig()
    out = r.send(ml.MAVLink_param_request_list_message(1, 1))
    names = {m.param_id for m in out if m.get_type() == "PARAM_VALUE"}
    assert {"SYSID_THISMAV", "WP_SPEED", "GUID_TIMEOUT"} <= names
    out = r.send(ml.MAVLink_param_set_message(1, 1, b"WP_SPEED", 2.0, ml.MAV_PARAM_TYPE_REAL32))
    assert [m.param_value for m in out if m.get_type() == "PARAM_VALUE"] == [2.0]
    r.guided()
    r.run(4.0, every=lambda: r.velocity(5.0, 0.0))
    assert r.ap.state.speed_m_s == pytest.approx(2.0)
    out = r.send(ml.MAVLink_mission_request_list_message(1, 1, 0))
    assert [m.count for m in out if m.get_type() == "MISSION_COUNT"] == [1]     # ArduPilot: item 0 is home


def test_px4_int32_parameters_go_bytewise_ardupilot_values_as_floats():
    """PX4 carries an INT32 parameter's bits in PARAM_VALUE's float (param_type INT32); ArduPilot sends
    every value as a float. A client that sets GF_ACTION 3 bytewise reads 3 back, as on a real PX4."""
    import struct

    def bits(v):
        return struct.unpack("<f", struct.pack("<i", v))[0]

    def unbits(f):
        return struct.unpack("<i", struct.pack("<f", f))[0]

    r = Rig("px4")
    out = r.send(ml.MAVLink_param_set_message(1, 1, b"GF_ACTION", bits(3), ml.MAV_PARAM_TYPE_INT32))
    [echo] = [m for m in out if m.get_type() == "PARAM_VALUE"]
    assert echo.param_type == ml.MAV_PARAM_TYPE_INT32 and unbits(echo.param_value) == 3
    assert r.ap.params["GF_ACTION"] == 3
    out = r.send(ml.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1))
    [val] = [m for m in out if m.get_type() == "PARAM_VALUE"]
    assert val.param_type == ml.MAV_PARAM_TYPE_REAL32 and val.param_value == pytest.approx(1.0)
    a = Rig("ardupilot")
    out = a.send(ml.MAVLink_param_set_message(1, 1, b"FENCE_ACTION", 2.0, ml.MAV_PARAM_TYPE_REAL32))
    assert [(m.param_type, m.param_value) for m in out if m.get_type() == "PARAM_VALUE"] == \
        [(ml.MAV_PARAM_TYPE_REAL32, 2.0)]


def test_telemetry_fields_never_overflow():
    """GPS_RAW_INT vel/eph are uint16: reverse speed or huge noise must not crash pack."""
    r = Rig(gps_noise_m=1e6, boat=BoatParams(max_speed_m_s=5.0, max_reverse_speed_m_s=2.0, max_accel_m_s2=1.0,
                                                   max_turn_rate_deg_s=45.0))
    r.guided()
    out = r.run(3.0, every=lambda: r.velocity(-3.0, 0.0, mask=MAVSDK_MASK))
    gps = [m for m in out if m.get_type() == "GPS_RAW_INT"]
    assert gps and all(0 <= m.vel <= 65534 and m.eph == 65534 for m in gps)
    assert r.ap.state.speed_m_s < 0


def test_heartbeat_identity():
    for flavour, ap_type, mode in (("ardupilot", ml.MAV_AUTOPILOT_ARDUPILOTMEGA, 0),
                                   ("px4", ml.MAV_AUTOPILOT_PX4, px4_custom_mode(4, 3))):
        r = Rig(flavour)
        hb = [m for m in r.run(1.0) if m.get_type() == "HEARTBEAT"][0]
        assert (hb.get_srcSystem(), hb.get_srcComponent(), hb.type, hb.autopilot, hb.custom_mode) == \
            (1, 1, ml.MAV_TYPE_SURFACE_BOAT, ap_type, mode)


def test_command_int_is_handled_like_command_long():
    r = Rig()
    out = r.send(ml.MAVLink_command_int_message(1, 1, 0, 400, 0, 0, 1, 0, 0, 0, 0, 0, 0))
    assert [m.result for m in out if m.get_type() == "COMMAND_ACK"] == [ml.MAV_RESULT_ACCEPTED] and r.ap.armed
    out = r.send(ml.MAVLink_command_int_message(1, 1, 0, 176, 0, 0, 1, 15, 0, 0, 0, 0, 0))
    assert [m.result for m in out if m.get_type() == "COMMAND_ACK"] == [ml.MAV_RESULT_ACCEPTED]
    assert r.ap.mode == "GUIDED"
    out = r.send(ml.MAVLink_command_int_message(5, 1, 0, 400, 0, 0, 0, 0, 0, 0, 0, 0, 0))   # not us
    assert out == [] and r.ap.armed


def test_fuzzed_traffic_never_breaks_the_autopilot():
    """Seeded fuzz: random bytes, truncated packets and valid messages with wild fields (NaN, inf, 1e30,
    unknown ids) never raise, never put NaN into the TRUE state, and every COMMAND_LONG still gets an ACK."""
    import numpy as np
    rng = np.random.default_rng(2024)
    r = Rig()
    r.guided()
    wild = [0.0, -1.0, 1.0, 3.0, 1e30, -1e30, math.inf, -math.inf, math.nan, 1e-30]
    w = lambda: float(wild[rng.integers(len(wild))]) if rng.random() < 0.5 else float(rng.normal(0, 10))
    commands = acks = 0
    for i in range(1500):
        kind = rng.integers(6)
        if kind == 0:
            data = rng.bytes(int(rng.integers(1, 300)))
        else:
            if kind == 1:
                msg = ml.MAVLink_set_position_target_global_int_message(
                    0, 1, 1, int(rng.choice([0, 1, 5, 6, 11, 99])), int(rng.integers(0, 65536)),
                    int(rng.integers(-2**31, 2**31)), int(rng.integers(-2**31, 2**31)), w(), w(), w(), w(),
                    w(), w(), w(), w(), w())
            elif kind == 2:
                msg = ml.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, int(rng.choice([1, 7, 8, 9, 12])), int(rng.integers(0, 65536)), *[w() for _ in range(11)])
            elif kind == 3:
                cmd = int(rng.choice([400, 176, 511, 512, 520, 20, 178, 179, 22, 31000, 0]))
                msg = ml.MAVLink_command_long_message(1, 1, cmd, 0, *[w() for _ in range(7)])
                commands += 1
            elif kind == 4:
                msg = ml.MAVLink_param_set_message(1, 1, bytes(rng.choice([b"WP_SPEED", b"GUID_TIMEOUT", b"ZZZ"])),
                                                   w(), 9)
            else:
                msg = ml.MAVLink_set_mode_message(1, int(rng.integers(0, 256)), int(rng.integers(0, 2**32)))
            data = r.gcs.encode(msg)
            if rng.random() < 0.1:
                data = data[: int(rng.integers(1, len(data)))]       # truncated
                commands -= kind == 3
        out = [m for d in r.ap.receive(data) for m in r.gcs.decode(d)]
        acks += sum(m.get_type() == "COMMAND_ACK" and m.command != ml.MAVLINK_MSG_ID_SET_MODE for m in out)
        if i % 10 == 0:
            r.run(0.1)
        s = r.ap.state
        assert all(math.isfinite(v) for v in (s.north_m, s.east_m, s.heading_rad, s.speed_m_s)), (i, s)
    assert r.ap.counters["handler_errors"] == 0
    assert acks == commands
    assert r.cmd(400, 0) == ml.MAV_RESULT_ACCEPTED         # still answering


def test_the_autopilot_measures_gaps_in_the_setpoint_stream_it_accepted():
    """The soak's truth about missed setpoint periods: the mock records the longest gap between two
    accepted setpoints of one GUIDED session and every gap over LONG_GAP_S; a mode change starts a new
    session (the silence while the operator has the boat is no gap); refused setpoints do not count."""
    from sitl_mock.autopilot import LONG_GAP_S
    r = Rig()
    r.guided()
    r.run(1.0, every=lambda: r.velocity(1.0, 0.0))            # 20 setpoints, 0.05 s apart
    assert r.ap.counters["setpoint_gap_max_ms"] == 50
    assert r.ap.counters["setpoint_gaps_long"] == 0
    r.run(0.6)                                                # a 0.65 s gap in the stream
    r.velocity(1.0, 0.0)
    assert r.ap.counters["setpoint_gaps_long"] == 1
    assert r.ap.setpoint_gaps_long_s == [pytest.approx(0.65)]
    assert r.ap.counters["setpoint_gap_max_ms"] == 650 and 0.65 > LONG_GAP_S
    assert r.cmd(176, 1, 4) == ml.MAV_RESULT_ACCEPTED        # HOLD: setpoints refused, not streamed
    r.run(2.0, every=lambda: r.velocity(1.0, 0.0))
    r.guided()
    r.velocity(1.0, 0.0)                                      # first setpoint of a new session
    r.run(0.1, every=lambda: r.velocity(1.0, 0.0))
    assert r.ap.counters["setpoint_gaps_long"] == 1
    assert r.ap.counters["setpoint_gap_max_ms"] == 650


def _stamped_velocity(r, stamp_ms):
    return r.send(ml.MAVLink_set_position_target_global_int_message(
        stamp_ms, 1, 1, 6, VEL_ONLY, 0, 0, 0, 1.0, 0.0, 0, 0, 0, 0, 0, 0))


def test_setpoint_delay_growth_measures_a_backlog_not_the_clock_offset():
    """Harness self-check (issue 9): the growth of (clock - sender stamp) over a run is the extra
    delay with which setpoints are handled; a fixed offset between the clocks is not counted, a
    backlog is, and a sender that reboots (its stamps restart) starts a new baseline."""
    r = Rig()
    r.guided()
    # a sender whose clock is 123.4 s ahead, handled promptly: no growth
    for _ in range(20):
        r.clock.advance(0.1)
        _stamped_velocity(r, int(round((r.clock.now_s() + 123.4) * 1000)))
    assert r.ap.counters["setpoint_delay_growth_ms"] <= 1
    # then each setpoint handled 0.1 s later than the one before (the socket read late): 2 s of backlog
    sent_s = r.clock.now_s() + 123.4
    for i in range(20):
        r.clock.advance(0.2)
        sent_s += 0.1
        _stamped_velocity(r, int(round(sent_s * 1000)))
    assert 1900 <= r.ap.counters["setpoint_delay_growth_ms"] <= 2100
    # a rebooted sender (stamps restart near 0) is a new baseline, not a jump of the delay
    r2 = Rig()
    r2.guided()
    for stamp in (500_000, 500_100, 500_200, 100, 200, 300):
        r2.clock.advance(0.1)
        _stamped_velocity(r2, stamp)
    assert r2.ap.counters["setpoint_delay_growth_ms"] <= 1


def test_setpoint_delay_counts_the_time_the_clock_lost_to_stalls():
    """A stalled mock clock runs behind the senders' clocks; the stall it refused to follow is added
    back, so a late read during a stall still shows as delay."""
    from sitl_mock.clock import SimClock
    wall = iter([0.0] + [0.1 * i for i in range(1, 100)])
    clk = SimClock(1.0, max_step_s=0.25, wall=lambda: next(wall))
    ap = Autopilot(AutopilotConfig(sysid=1), BoatState.at(LAT0, LON0), clk)
    ap._note_delay(clk.now_s(), 0)
    clk.tick()                       # 0.1 s
    ap._note_delay(clk.now_s(), 100)
    assert ap.counters["setpoint_delay_growth_ms"] == 0
    clk.lag_s += 2.0                 # a 2 s stall the clock did not follow
    ap._note_delay(clk.now_s(), 100)  # the same stamp handled after it
    assert ap.counters["setpoint_delay_growth_ms"] == 2000
