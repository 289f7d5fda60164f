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


# ---------------------------------------------------------------------------- the loop behind a fast boat
#: Measured on the real SITL motor boat (Rover 4.7-dev build at /root/ardupilot, sydney-heads-sitl's
#: [autopilot_params], calm sea, WP_RADIUS 3 from rover.parm) on 2026-12-18 with
#:     python benchmarks/bench_sitl.py loop --speedup 4 --out loop-sitl.json
#: (a second run gave every number within 1-3 %). Straight at v (velocity setpoints), then a position
#: target d m behind ("behind") or d m behind and 10 m to starboard ("abeam"), streamed at 10 Hz, fixed or
#: jittered +-0.3 m per message. (geometry, v, d, jitter): (run-on past the point of the target, largest
#: lateral excursion from the track, lateral offset at 180 deg of heading change (None: the heading never
#: turned 180 deg before arriving), s to within WP_RADIUS, peak speed), metres, seconds, m/s.
SITL_LOOP = {
    ("behind", 4, 5, False): (12.03, 2.63, 2.62, 12.86, 4.03),
    ("behind", 4, 20, False): (12.25, 2.51, 2.51, 16.1, 5.23),
    ("behind", 8, 5, False): (40.87, 2.52, 2.52, 22.6, 8.03),
    ("behind", 8, 20, False): (40.67, 2.4, 2.4, 24.5, 8.03),
    ("abeam", 4, 5, False): (10.96, 9.23, None, 11.7, 4.03),
    ("abeam", 4, 20, False): (11.24, 9.24, None, 15.1, 5.01),
    ("abeam", 8, 5, False): (40.13, 8.86, None, 22.34, 8.03),
    ("abeam", 8, 20, False): (41.33, 9.16, 1.8, 25.5, 7.99),
    ("behind", 4, 5, True): (12.6, 2.45, 2.45, 14.2, 4.0),
    ("behind", 4, 20, True): (12.56, 2.39, 2.39, 16.7, 5.29),
    ("behind", 8, 5, True): (40.39, 2.42, 2.42, 22.5, 7.99),
    ("behind", 8, 20, True): (41.03, 2.39, 2.39, 24.9, 7.99),
    ("abeam", 4, 5, True): (11.14, 9.11, None, 11.84, 3.99),
    ("abeam", 4, 20, True): (11.28, 9.16, None, 15.24, 5.01),
    ("abeam", 8, 5, True): (39.81, 9.08, None, 22.06, 8.01),
    ("abeam", 8, 20, True): (40.43, 9.22, None, 24.3, 8.02),
}
RUN_ON_TOL = 0.08          # of SITL's run-on
EXCURSION_TOL = 0.10       # of SITL's excursion, abeam


def _bench_sitl():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_sitl.py"
    spec = importlib.util.spec_from_file_location("bench_sitl_for_tests", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def mock_loop():
    """The same 16 cases on the mock (bench_sitl.loop_case_mock: sydney-heads-sitl's [mock.hull] and
    [autopilot_params], WP_RADIUS 3 as SITL's rover.parm, the same jitter seeds), on its own clock."""
    b = _bench_sitl()
    out = {}
    for i, case in enumerate(b.LOOP_CASES):
        g, v, d, j = case
        out[(g, int(v), int(d), j)] = b.loop_case_mock(*case, seed=i, params={"WP_RADIUS": 3.0})
    for k, m in out.items():
        s = SITL_LOOP[k]
        print(f"{k}: run-on {m['run_on_m']:6.2f} (SITL {s[0]:6.2f})  excursion {m['excursion_m']:5.2f} "
              f"(SITL {s[1]:5.2f})  arrive {m['arrive_s']} s (SITL {s[3]})  peak {m['peak_speed_m_s']} ({s[4]})")
    return out


def test_the_run_on_past_a_target_behind_is_sitl_s(mock_loop):
    """The carrot's deceleration is jerk-limited (WP_JERK 0: jerk = min(ATC_ACCEL_MAX, ATC_DECEL_MAX)), so a
    boat given a target behind runs on as far as SITL's before it turns: within 8 % wherever the turn
    starts by itself (abeam; behind at 8 m/s). Without the jerk limit the mock ran 18-22 % short abeam."""
    for k, m in mock_loop.items():
        g, v, _, _ = k
        if g == "abeam" or v == 8:
            assert m["run_on_m"] == pytest.approx(SITL_LOOP[k][0], rel=RUN_ON_TOL), k
        else:
            # dead astern at 4 m/s the boat stops on the track line, a balance it leaves only as fast as
            # the asymmetry grows: SITL's own (its heading drifts 2-5 deg in the stop) tips it at once;
            # the mock's (centimetres of lat/lon rounding, the jitter) some seconds later: it runs on further
            assert SITL_LOOP[k][0] <= m["run_on_m"] <= 1.5 * SITL_LOOP[k][0], k
        assert m["peak_speed_m_s"] <= SITL_LOOP[k][4] + 1.0, k


def test_the_loop_s_lateral_excursion(mock_loop):
    """Abeam (a target 10 m to starboard behind) the loop's width is SITL's within 10 %. Dead astern the
    mock turns round wider than SITL (4.1 against 2.4-2.6 m): its [mock.hull] caps the turn at 53 deg/s at
    low speed (a velocity-mode mean) where SITL's boat turns at about 100 deg/s at 1.7-2 m/s in this
    loop; with a 90 deg/s hull the same approach gives SITL's excursion (next test). The mock errs wide,
    i.e. toward the hazard."""
    for k, m in mock_loop.items():
        if k[0] == "abeam":
            assert m["excursion_m"] == pytest.approx(SITL_LOOP[k][1], rel=EXCURSION_TOL), k
        else:
            assert SITL_LOOP[k][1] <= m["excursion_m"] <= 2.0 * SITL_LOOP[k][1], k


def test_dead_astern_the_loop_is_sitl_s_with_a_hull_that_turns_as_sitl_s(monkeypatch):
    """The remaining difference dead astern is the hull's turn rate, not the navigation: the mock with its
    low-speed turn cap at 90 deg/s (what SITL's boat turns at in the loop) loops within 15 % of SITL."""
    import dataclasses

    from sitl_mock import teamfile

    orig = teamfile.boat_params

    def faster(*a, **kw):
        hull, fault = orig(*a, **kw)
        return dataclasses.replace(hull, max_turn_rate_deg_s=90.0), fault

    monkeypatch.setattr(teamfile, "boat_params", faster)
    b = _bench_sitl()
    for i, case in enumerate(b.LOOP_CASES):
        g, v, d, j = case
        if g != "behind":
            continue
        m = b.loop_case_mock(*case, seed=i, params={"WP_RADIUS": 3.0})
        k = (g, int(v), int(d), j)
        print(k, m["excursion_m"], SITL_LOOP[k][1])
        assert m["excursion_m"] == pytest.approx(SITL_LOOP[k][1], rel=0.15), k
