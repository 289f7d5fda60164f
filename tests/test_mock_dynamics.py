"""Boat dynamics: limits respected, pure, reproducible, lat/lon through the local tangent frame."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sitl_mock.clock import ManualClock, SimClock
from sitl_mock.dynamics import BoatParams, BoatState, Command, GpsNoise, LocalTangentFrame, step, wrap_pi

PARAMS = BoatParams(max_speed_m_s=6.0, max_reverse_speed_m_s=1.5, max_accel_m_s2=0.8, max_turn_rate_deg_s=30.0)

commands = st.builds(
    Command,
    speed_m_s=st.floats(-10, 10),
    heading_rad=st.one_of(st.none(), st.floats(-10, 10)),
    turn_rate_rad_s=st.one_of(st.none(), st.floats(-5, 5)),
)
targets = st.tuples(st.floats(-500, 500), st.floats(-500, 500))


@settings(max_examples=100, deadline=None)
@given(cmds=st.lists(st.tuples(commands, st.one_of(st.none(), targets), st.floats(0.001, 0.2)),
                     min_size=1, max_size=60),
       heading0=st.floats(-math.pi, math.pi), speed0=st.floats(-1.5, 6.0))
def test_acceleration_turn_rate_and_speed_limits_hold(cmds, heading0, speed0):
    """DESIGN/issue 5 invariant: per step |dv| <= a_max dt, |dpsi| <= r_max dt, speed in
    [-v_rev, v_max], and the position moves by the mean velocity (no teleporting)."""
    s = BoatState(frame=LocalTangentFrame(-33.8, 151.3), heading_rad=heading0, speed_m_s=speed0)
    for cmd, target, dt in cmds:
        if target is not None:
            cmd = Command(speed_m_s=abs(cmd.speed_m_s), target_north_m=target[0], target_east_m=target[1])
        s2 = step(s, cmd, dt, PARAMS)
        assert abs(s2.speed_m_s - s.speed_m_s) <= PARAMS.max_accel_m_s2 * dt + 1e-9
        assert abs(wrap_pi(s2.heading_rad - s.heading_rad)) <= math.radians(PARAMS.max_turn_rate_deg_s) * dt + 1e-9
        assert -PARAMS.max_reverse_speed_m_s - 1e-9 <= s2.speed_m_s <= PARAMS.max_speed_m_s + 1e-9
        moved = math.hypot(s2.north_m - s.north_m, s2.east_m - s.east_m)
        assert moved <= max(abs(s.speed_m_s), abs(s2.speed_m_s)) * dt + 1e-9
        assert s2.t_s == pytest.approx(s.t_s + dt)
        s = s2


def test_step_is_pure():
    s = BoatState(frame=LocalTangentFrame(0.0, 0.0), speed_m_s=2.0)
    c = Command(speed_m_s=4.0, heading_rad=1.0)
    a, b = step(s, c, 0.1, PARAMS), step(s, c, 0.1, PARAMS)
    assert a == b and s.speed_m_s == 2.0 and step(s, c, 0.0, PARAMS) is s


def _trajectory(seed, n=400):
    """A scripted run with a water current and GPS noise; returns true and reported tracks."""
    p = BoatParams(max_speed_m_s=5.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0, current_north_m_s=0.2,
                   current_east_m_s=-0.1)
    s = BoatState.at(-33.83, 151.30, 30.0)
    rng = np.random.default_rng(seed)              # the script of commands is seeded too
    gps = GpsNoise(2.0, seed=seed)
    true, reported = [], []
    for i in range(n):
        if i % 50 == 0:
            cmd = Command(speed_m_s=float(rng.uniform(0, 5)), heading_rad=float(rng.uniform(-math.pi, math.pi)))
        s = step(s, cmd, 0.05, p)
        en, ee = gps.sample(0.05)
        true.append((s.lat_deg, s.lon_deg, s.heading_rad, s.speed_m_s))
        reported.append(s.frame.to_latlon(s.north_m + en, s.east_m + ee))
    return np.array(true), np.array(reported)


def test_same_seed_same_trajectory_other_seed_differs():
    t1, r1 = _trajectory(11)
    t2, r2 = _trajectory(11)
    t3, r3 = _trajectory(12)
    assert np.array_equal(t1, t2) and np.array_equal(r1, r2)
    assert not np.array_equal(t1, t3) and not np.array_equal(r1, r3)


def test_gps_noise_statistics_and_truth_untouched():
    g = GpsNoise(3.0, seed=5, tau_s=1.0)
    errs = np.array([g.sample(0.5) for _ in range(4000)])
    assert errs.std(axis=0) == pytest.approx([3.0, 3.0], rel=0.1)
    assert abs(errs.mean()) < 0.5
    assert GpsNoise(0.0).sample(1.0) == (0.0, 0.0)


def test_current_drifts_a_stopped_boat():
    p = BoatParams(max_speed_m_s=5.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0, current_north_m_s=0.5)
    s = BoatState.at(10.0, 20.0)
    for _ in range(100):
        s = step(s, Command(), 0.1, p)
    assert s.north_m == pytest.approx(5.0) and s.speed_m_s == 0.0
    assert s.velocity_ne(p) == pytest.approx((0.5, 0.0))


def test_straight_run_measured_speed():
    """(3, 0) m/s for 20 s: the distance the ArduPilot SITL measured (DESIGN sec. 7: 50.5 m) is of the
    same kind: acceleration from rest, then the commanded speed."""
    s = BoatState.at(-33.83, 151.30)
    p = BoatParams(max_speed_m_s=5.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0)
    for _ in range(400):
        s = step(s, Command(speed_m_s=3.0, heading_rad=0.0), 0.05, p)
    # 1.5 s... 3 s to reach 3 m/s at 1 m/s^2: 4.5 m, then 17 s at 3 m/s: 51 m
    assert s.north_m == pytest.approx(55.5, abs=1e-6)
    assert abs(s.east_m) < 1e-9


@pytest.mark.parametrize("lat0", [-33.8, 0.0, 60.0, 78.0])
def test_local_tangent_frame_matches_the_geodesic(lat0):
    from pyproj import Geod
    g = Geod(ellps="WGS84")
    f = LocalTangentFrame(lat0, 151.3)
    for n, e in ((2000.0, 0.0), (0.0, 2000.0), (-1500.0, 1500.0)):
        lat, lon = f.to_latlon(n, e)
        az, _, dist = g.inv(151.3, lat0, lon, lat)
        assert dist == pytest.approx(math.hypot(n, e), rel=1e-6)
        assert f.to_ne(lat, lon) == pytest.approx((n, e), abs=1e-6)


def test_sim_clock_speedup_and_stall_clamp():
    walls = iter([0.0, 1.0, 1.5, 100.0])
    c = SimClock(10.0, max_step_s=6.0, wall=lambda: next(walls))
    assert c.tick() == 6.0          # 1 s wall = 10 s sim, clamped
    assert c.tick() == 5.0
    assert c.tick() == 6.0 and c.now_s() == 17.0 and c.lag_s == pytest.approx(4.0 + 979.0)
    m = ManualClock()
    m.advance(0.25)
    assert m.tick() == 0.25 and m.tick() == 0.0
    with pytest.raises(ValueError, match="speedup"):
        SimClock(0.0)


@pytest.mark.parametrize("field,value", [("max_speed_m_s", 0.0), ("max_accel_m_s2", -1.0),
                                         ("max_turn_rate_deg_s", math.nan)])
def test_bad_params_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        BoatParams(**{"max_speed_m_s": 5.0, "max_accel_m_s2": 1.0, "max_turn_rate_deg_s": 45.0, field: value})
