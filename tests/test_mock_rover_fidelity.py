"""The mock's ArduPilot boat copies Rover 4.7's GUIDED where the real SITL motor boat differed (issue 18):
the position-target approach and the boat loiter (sitl_mock.rover_nav), the loiter after the 3 s guided
timeout, GLOBAL_POSITION_INT before the fix, and the navigation parameters. Outcomes are asserted on the
mock's own clock (ManualClock), against its true state."""

from __future__ import annotations

import math

import pytest

from sitl_mock import rover_nav
from sitl_mock.autopilot import Autopilot, AutopilotConfig
from sitl_mock.dynamics import BoatParams, BoatState
from sitl_mock.mav import mavlink2 as ml

from test_mock_autopilot import LAT0, LON0, Rig

#: the SITL motor boat (configs/sydney-heads-sitl [mock.hull])
SITL_HULL = BoatParams(max_speed_m_s=10.0, max_accel_m_s2=1.27, max_turn_rate_deg_s=53.0, max_brake_m_s2=1.26,
                       accel_at_top_speed_m_s2=0.96, brake_at_top_speed_m_s2=1.07, lat_accel_max_m_s2=5.1)
POS_ONLY = 0x0DF8


def test_docstring_examples():
    import doctest

    res = doctest.testmod(rover_nav)
    assert res.attempted > 0 and res.failed == 0, res


def _rig(boat=SITL_HULL, **cfg):
    cfg.setdefault("cruise_speed_m_s", 8.0)
    return Rig(boat=boat, **cfg)


def _target(r, north_m, east_m):
    lat, lon = r.ap.state.frame.to_latlon(north_m, east_m)
    r.send(ml.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 6, POS_ONLY, int(round(lat * 1e7)), int(round(lon * 1e7)), 0, 0, 0, 0, 0, 0, 0, 0, 0))


def _track(r, sim_s, every=None, dt=0.05):
    """(t, north, east, speed, heading) after each step of ``sim_s`` simulated seconds."""
    out = []
    for _ in range(int(round(sim_s / dt))):
        if every is not None:
            every()
        r.run(dt, dt=dt)
        s = r.ap.state
        out.append((s.t_s, s.north_m, s.east_m, s.speed_m_s, s.heading_rad))
    return out


def _at_speed(r, speed_m_s=8.0, sim_s=20.0):
    """GUIDED, armed, driving north at ``speed_m_s`` (velocity setpoints at 10 Hz)."""
    r.guided()
    r.run(sim_s, dt=0.1, every=lambda: r.velocity(speed_m_s, 0.0))
    assert r.ap.state.speed_m_s == pytest.approx(speed_m_s, abs=1e-6)


def test_position_target_is_approached_at_wp_speed_then_the_boat_loiters():
    r = _rig()
    r.guided()
    _target(r, 160.0, 120.0)                                # 200 m away, sent once (no timeout)
    tr = _track(r, 90.0)
    top = max(x[3] for x in tr)
    s = r.ap.state
    d = math.hypot(s.north_m - 160.0, s.east_m - 120.0)
    print(f"top speed {top:.3f} m/s (WP_SPEED 8), final {d:.2f} m from the target, speed {s.speed_m_s:.4f} m/s, "
          f"nav {r.ap._nav}")
    assert 7.5 < top <= 8.0 + 1e-9
    assert r.ap._nav == "loiter" and r.ap.mode == "GUIDED"
    assert d <= 2.0 + 2.0                                  # reached within WP_RADIUS, loiters at its stopping point
    assert abs(s.speed_m_s) < 1e-6
    assert not [t for t in r.texts() if "target not received" in t]
    # the position target is what POSITION_TARGET_GLOBAL_INT reports while loitering on it
    pt = [m for m in r.run(1.0) if m.get_type() == "POSITION_TARGET_GLOBAL_INT"]
    lat, lon = s.frame.to_latlon(160.0, 120.0)
    assert pt and pt[-1].lat_int == round(lat * 1e7) and pt[-1].lon_int == round(lon * 1e7)


def test_a_fast_boat_given_a_point_behind_loops_round_instead_of_turning_on_the_spot():
    """8 m/s north, then a target 30 m behind and 6 m to starboard, streamed at 10 Hz as the daemon does:
    Rover keeps a forward turn speed (sqrt(ATC_TURN_MAX_G g 0.5 TURN_RADIUS) = 1.63 m/s) while the
    target is behind, so the boat runs on, loops round at speed and comes back; it never stops or
    reverses on the way."""
    r = _rig()
    _at_speed(r)
    n0, e0 = r.ap.state.north_m, r.ap.state.east_m
    goal = (n0 - 30.0, e0 + 6.0)
    tr = _track(r, 60.0, every=lambda: _target(r, *goal))

    def behind(x):
        bearing = math.atan2(goal[1] - x[2], goal[0] - x[1])
        return abs(math.remainder(bearing - x[4], 2 * math.pi)) > math.pi / 2

    first_ahead = next(i for i, x in enumerate(tr) if not behind(x))      # the first time it points at it
    turning = tr[:first_ahead]
    ahead_m = max(x[1] for x in tr) - n0
    slowest = min(x[3] for x in turning)
    final = tr[-1]
    d = math.hypot(final[1] - goal[0], final[2] - goal[1])
    print(f"ran on {ahead_m:.1f} m, slowest {slowest:.2f} m/s while the target was behind "
          f"({len(turning) * 0.05:.1f} s), final {d:.2f} m from it")
    assert len(turning) > 20 and slowest >= 0.5            # no stop, no reverse while turning round
    assert ahead_m > 25.0                                  # it ran on (the carrot's 1 m/s^2 stop), then turned
    assert d < 4.0 and abs(final[3]) < 1.0                 # it keeps creeping about the target (streamed)


def test_a_new_position_target_restarts_the_approach():
    r = _rig()
    r.guided()
    _target(r, 40.0, 0.0)
    r.run(40.0)
    assert r.ap._nav == "loiter"
    a = (r.ap.state.north_m, r.ap.state.east_m)
    assert math.hypot(a[0] - 40.0, a[1]) < 4.0
    _target(r, 40.0, -60.0)
    assert r.ap._nav == "wp"
    r.run(60.0)
    s = r.ap.state
    print(f"second target: {math.hypot(s.north_m - 40.0, s.east_m + 60.0):.2f} m from it")
    assert r.ap._nav == "loiter" and math.hypot(s.north_m - 40.0, s.east_m + 60.0) < 4.0


def test_guided_entry_loiters_within_loit_radius_against_a_current():
    """Rover's boat GUIDED starts in loiter: in a 0.3 m/s current the boat drifts inside LOIT_RADIUS
    (2 m) and drives back when outside, so over two minutes it stays near its point (HOLD drifts 36 m)."""
    drift = BoatParams(max_speed_m_s=8.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0, current_east_m_s=0.3)
    r = _rig(boat=drift)
    r.guided()
    tr = _track(r, 120.0)
    far = max(math.hypot(x[1], x[2]) for x in tr)
    print(f"GUIDED loiter in 0.3 m/s current: farthest {far:.2f} m from the entry point")
    assert 1.5 < far < 4.0
    h = _rig(boat=drift)
    assert h.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED and h.cmd(176, 1, 4) == ml.MAV_RESULT_ACCEPTED   # HOLD
    h.run(120.0)
    assert h.ap.state.east_m == pytest.approx(36.0, abs=0.1)


def test_after_the_guided_timeout_a_boat_loiters_at_its_stopping_point():
    """Velocity setpoints stop: after 3 s "target not received last 3secs, stopping", then Rover's boat
    start_loiter()s (ModeGuided::update), not stop_vehicle(): it stops v^2 / (2 ATC_ACCEL_MAX) ahead and
    keeps there against a 0.2 m/s current, still in GUIDED."""
    hull = BoatParams(max_speed_m_s=8.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0, current_east_m_s=0.2)
    r = _rig(boat=hull)
    r.guided()
    r.run(8.0, dt=0.1, every=lambda: r.velocity(4.0, 0.0))
    fired = []
    tr = _track(r, 3.5, every=lambda: fired or not [t for t in r.texts() if "target not received" in t]
                or fired.append((r.ap.state.north_m, r.ap.state.east_m, r.ap.state.velocity_ne(hull))))
    assert "target not received last 3secs, stopping" in r.texts() and fired
    n, e, (vn, ve) = fired[0]
    stop_n, stop_e = rover_nav.stopping_point(n, e, vn, ve, 1.0)
    tr += _track(r, 90.0)
    late = tr[len(tr) // 3:]
    far = max(math.hypot(x[1] - stop_n, x[2] - stop_e) for x in late)
    print(f"timeout at {n:.1f} m north, stopping point {stop_n:.1f}; afterwards within {far:.2f} m of it")
    assert r.ap.mode == "GUIDED" and r.ap.armed and r.ap._nav == "loiter"
    assert far < 3.5                                       # held: the current alone would carry it 18 m


def test_loiter_speed_law_and_reverse_toward_a_point_behind():
    """ModeLoiter::update for a boat: speed min((d - LOIT_RADIUS) LOIT_SPEED_GAIN, WP_SPEED), reversed
    when the point is more than 90 deg off the bow (LOIT_TYPE 0), 75 % at 45 deg of heading error."""
    p = rover_nav.NavParams(wp_speed_m_s=3.0, accel_m_s2=1.0)
    lo = rover_nav.Loiter(0.0, 0.0, 0.0)
    assert rover_nav.loiter_command(lo, -6.0, 0.0, 0.0, p)[1].speed_m_s == pytest.approx(2.0)     # ahead
    assert rover_nav.loiter_command(lo, 6.0, 0.0, 0.0, p)[1].speed_m_s == pytest.approx(-2.0)     # astern
    assert rover_nav.loiter_command(lo, -30.0, 0.0, 0.0, p)[1].speed_m_s == pytest.approx(3.0)    # WP_SPEED
    c = rover_nav.loiter_command(lo, -6.0 / math.sqrt(2), -6.0 / math.sqrt(2), 0.0, p)[1]
    assert c.speed_m_s == pytest.approx(0.75 * 2.0) and c.heading_rad == pytest.approx(math.pi / 4)
    bow = rover_nav.NavParams(wp_speed_m_s=3.0, accel_m_s2=1.0, loit_type=1)
    c = rover_nav.loiter_command(lo, 6.0, 0.0, 0.0, bow)[1]
    assert c.speed_m_s == pytest.approx(1.0) and abs(c.heading_rad) == pytest.approx(math.pi)
    # in the autopilot: a loitering boat pushed 6 m past its point backs onto it
    r = _rig(boat=BoatParams(max_speed_m_s=8.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0,
                             max_reverse_speed_m_s=2.0))
    r.guided()
    r.ap._loiter = rover_nav.Loiter(-6.0, 0.0, 0.0)
    tr = _track(r, 20.0)
    assert min(x[3] for x in tr) < -0.5 and abs(r.ap.state.heading_rad) < 1e-9
    assert math.hypot(r.ap.state.north_m + 6.0, r.ap.state.east_m) <= 2.0 + 0.1


def test_zero_velocity_still_means_stop_and_face_north():
    r = _rig()
    _at_speed(r, 4.0, 5.0)
    r.run(2.0, dt=0.1, every=lambda: r.velocity(0.0, 3.0))
    r.run(15.0, dt=0.1, every=lambda: r.velocity(0.0, 0.0))
    assert r.ap.state.speed_m_s == 0.0 and r.ap.state.heading_rad == 0.0 and r.ap._nav is None


def test_global_position_int_before_the_fix_is_zeros_with_the_compass_heading():
    r = Rig(gps_lock_s=3.0)
    r.ap.state = BoatState.at(LAT0, LON0, 90.0)
    gpi = [m for m in r.run(2.0) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(gpi) >= 15
    assert all((m.lat, m.lon, m.alt, m.relative_alt, m.vx, m.vy, m.vz, m.hdg) == (0, 0, 0, 0, 0, 0, 0, 9000)
               for m in gpi)
    gpi = [m for m in r.run(2.0) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert gpi[-1].lat == round(LAT0 * 1e7) and gpi[-1].lon == round(LON0 * 1e7)
    px4 = Rig("px4", gps_lock_s=3.0)
    assert not [m for m in px4.run(2.0) if m.get_type() == "GLOBAL_POSITION_INT"]


def test_navigation_parameters_have_rover_defaults_and_take_the_team_file_s_values():
    r = _rig()
    want = {"WP_RADIUS": 2.0, "LOIT_RADIUS": 2.0, "LOIT_SPEED_GAIN": 0.5, "LOIT_TYPE": 0.0,
            "ATC_TURN_MAX_G": 0.6, "ATC_DECEL_MAX": 0.0, "TURN_RADIUS": 0.9}
    assert {k: r.ap.params[k] for k in want} == want
    clock = r.clock
    ap = Autopilot(AutopilotConfig(boat=SITL_HULL, gps_lock_s=0.0,
                                   params={"WP_SPEED": 6.0, "ATC_TURN_MAX_G": 0.3, "ATC_STR_RAT_MAX": 120.0}),
                   BoatState.at(LAT0, LON0), clock)
    assert ap.params["WP_SPEED"] == 6.0 and ap.cruise_speed_m_s == 6.0 and ap.params["ATC_TURN_MAX_G"] == 0.3
    assert "ATC_STR_RAT_MAX" not in ap.params                      # one the mock does not have: ignored
    assert ap._nav_params().lat_accel_max_m_s2 == pytest.approx(0.3 * 9.80665)
    px4 = Autopilot(AutopilotConfig(flavour="px4", gps_lock_s=0.0, params={"WP_SPEED": 6.0}),
                    BoatState.at(LAT0, LON0), clock)
    assert "WP_SPEED" not in px4.params


def test_a_larger_loit_radius_set_by_param_set_lets_the_boat_drift_further():
    drift = BoatParams(max_speed_m_s=8.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0, current_east_m_s=0.3)
    r = _rig(boat=drift)
    r.send(ml.MAVLink_param_set_message(1, 1, b"LOIT_RADIUS", 8.0, ml.MAV_PARAM_TYPE_REAL32))
    r.guided()
    tr = _track(r, 120.0)
    far = max(math.hypot(x[1], x[2]) for x in tr)
    print(f"LOIT_RADIUS 8: farthest {far:.2f} m")
    assert 7.5 < far < 10.0


def test_the_sitl_site_s_mock_boats_start_with_its_autopilot_params(tmp_path):
    from mav_bridge.config import load_team
    from test_hull_config import _world
    from test_mock_hull_profile import SITL_SITE

    # the mock world speaks UDP: the same team file with the boats' autopilot links on UDP
    d = tmp_path / "sitl"
    d.mkdir()
    (d / "site.geojson").write_text((SITL_SITE / "site.geojson").read_text())
    text = (SITL_SITE / "team.toml").read_text()
    for i in range(5):
        text = text.replace(f'autopilot = "tcp:127.0.0.1:{5760 + 10 * i}"', f'autopilot = "udpout:127.0.0.1:{14561 + i}"')
    (d / "team.toml").write_text(text)
    team = load_team(d / "team.toml")
    for b in _world(d / "team.toml").boats:
        assert b.autopilot_params == team.autopilot_params and b.autopilot_params["WP_SPEED"] == 8.0
        assert b.boat == SITL_HULL and b.hull_fault == {}


def test_px4_position_target_is_unchanged():
    """PX4 keeps the mock's own position hold (no Rover navigation)."""
    r = Rig("px4", boat=SITL_HULL)
    r.run(0.1)
    assert r.cmd(400, 1) == ml.MAV_RESULT_ACCEPTED
    lat, lon = r.ap.state.frame.to_latlon(30.0, 0.0)
    msg = ml.MAVLink_set_position_target_global_int_message(0, 1, 1, 6, POS_ONLY, int(round(lat * 1e7)),
                                                            int(round(lon * 1e7)), 0, 0, 0, 0, 0, 0, 0, 0, 0)
    r.send(msg)
    assert r.cmd(176, 1, 6, 0) == ml.MAV_RESULT_ACCEPTED
    r.run(40.0, every=lambda: r.send(msg))
    assert r.ap._nav is None and abs(r.ap.state.north_m - 30.0) <= 1.0 + 0.05


def test_the_mock_starts_with_the_team_file_s_params_less_the_fence_s():
    """As the SITL backend (lab.sitl.autopilot_params): FENCE_* go with the fence upload, not at start."""
    from types import SimpleNamespace

    from sitl_mock.cli import _startup_params

    team = SimpleNamespace(autopilot_params={"WP_SPEED": 5.0, "FENCE_ENABLE": 1.0, "FENCE_ACTION": 2.0})
    assert _startup_params(team) == {"WP_SPEED": 5.0}
    assert _startup_params(SimpleNamespace()) == {}
