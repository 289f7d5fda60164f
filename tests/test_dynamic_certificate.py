"""The dynamic certificate, the hull's along-S model and the adversaries that hunt for lag (DESIGN sec. 3
"Real hulls").

Invariants checked here:
- with a kinematic hull (and threat) the dynamic certificate is today's eps*, exactly, and the
  simulator with that hull gives the same numbers as without one;
- the dynamic certificate never exceeds the static barrier's L / (2n) (k' = 0 is always available);
- the simulated worst miss of the tuned certified law stays within its dynamic certificate plus
  (V_I + V_R) dt, over random straight scenarios, hulls and threats;
- the bound is tight: the suite reaches 90 % of it on the straight scenario at 0.5 and 1 m/s^2;
- each new adversary beats the untuned law's kinematic promise by a clear margin on a sluggish hull.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from guidance.attackers import make_attacker
from guidance.certified import (certificate, dynamic_certificate, gains_by_team_size,
                                team_size_certified, team_size_certified_dynamic, tracking_lag)
from guidance.errors import GuidanceError
from guidance.geometry import Region
from guidance.hull import Hull, Threat, along_step, limit_intruder_velocity, track_speed, worst_hull
from guidance.sim import simulate, simulate_batch

STRAIGHT = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
TENT = Region([[0, 0], [50, 20], [100, 0], [100, 80], [0, 80]], [[0, 0], [50, 20], [100, 0]])
V_R, V_I = 3.0, 4.2


# -- reduction to the kinematic model ---------------------------------------------------------

@pytest.mark.parametrize("region", [STRAIGHT, TENT], ids=["straight", "tent"])
@pytest.mark.parametrize("v_r,v_i,n", [(3.0, 4.2, 5), (3.0, 4.2, 1), (5.0, 4.2, 3), (1.0, 9.0, 7)])
def test_kinematic_hull_gives_todays_certificate_exactly(region, v_r, v_i, n):
    kin = certificate(region, n, v_r, v_i)
    for hull in (None, Hull(), Hull(turn_rate_deg_s=30.0)):
        d = dynamic_certificate(region, n, v_r, v_i, hull)
        assert d.value_m == d.kinematic_m == kin
        assert d.gain == min(v_r / v_i, 1.0)
        assert d.lag_m == 0.0 and d.latency_m == 0.0
    assert team_size_certified_dynamic(region, 4.0, v_r, v_i, Hull()) == team_size_certified(region, 4.0, v_r, v_i)


def test_simulator_with_a_kinematic_hull_is_the_kinematic_simulator():
    common = dict(seeds=np.arange(12), v_r=V_R, v_i=V_I, attacker="greedy", law="certified", n=5,
                  boats_start="formation", dt_s=0.02, t_max_s=100)
    plain = simulate_batch(STRAIGHT, **common)
    hulled = simulate_batch(STRAIGHT, hull=Hull(), threat=Threat(V_I), **common)
    np.testing.assert_array_equal(plain.miss_m, hulled.miss_m)
    np.testing.assert_array_equal(plain.t_cross_s, hulled.t_cross_s)
    assert hulled.certificate_dynamic_m == plain.certificate_m


# -- never worse than the static barrier --------------------------------------------------------

hulls = st.builds(Hull, accel_m_s2=st.floats(0.2, 5.0), turn_rate_deg_s=st.one_of(st.just(math.inf),
                  st.floats(15.0, 180.0)), latency_s=st.floats(0.0, 1.0))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hull=hulls, n=st.integers(1, 12))
def test_dynamic_certificate_never_exceeds_the_static_barrier(hull, n):
    d = dynamic_certificate(STRAIGHT, n, V_R, V_I, hull)
    assert 0.0 <= d.gain <= V_R / V_I + 1e-12
    assert d.kinematic_m - 1e-9 <= d.value_m <= 100.0 / (2 * n) + 1e-9
    assert math.isclose(d.value_m, d.coverage_m + d.curvature_m + d.lag_m + d.latency_m, rel_tol=1e-12)


def test_gains_by_team_size_agree_with_the_certificate_at_the_team_size():
    hull = Hull(0.5, turn_rate_deg_s=45.0, latency_s=0.3)
    gains = gains_by_team_size(STRAIGHT, 6, V_R, V_I, hull)
    assert gains.shape == (6,)
    assert gains[-1] == dynamic_certificate(STRAIGHT, 6, V_R, V_I, hull).gain
    assert np.all((gains >= 0) & (gains <= V_R / V_I + 1e-12))


# -- the hull's along-S model and the tracking rule ----------------------------------------------

def test_a_turn_at_speed_lags_by_u_pi_over_omega_and_a_start_by_u2_over_2a():
    """The two closed forms the lag term rests on: a reversal by a U-turn at speed u with turn rate
    omega (the along-S velocity swings through u cos(theta) for pi / omega s) and a start from rest
    at acceleration A (u^2 / 2A), both with a speed reserve so the boat then closes the gap."""
    omega_deg = 45.0
    hull = Hull(1.0, turn_rate_deg_s=omega_deg)
    u = 4.0
    lag = tracking_lag([u], hull, 10.0, dt_s=0.005)[0]
    turn = u * math.pi / math.radians(omega_deg)
    start = u * u / (2.0 * 1.0)
    assert lag == pytest.approx(max(turn, start), rel=0.03)
    # no turn limit: the reversal is free, the start still costs u^2 / 2A
    assert tracking_lag([u], Hull(1.0), 10.0, dt_s=0.005)[0] == pytest.approx(start, rel=0.03)
    # a reference that accelerates no faster than the hull is followed with no lag at all
    assert tracking_lag([u], Hull(1.0), 10.0, ref_accel_m_s2=0.5, dt_s=0.005)[0] < 0.05 * start


def test_along_step_obeys_the_hull():
    hull = Hull(1.0, brake_m_s2=2.0, turn_rate_deg_s=30.0)
    v, th = np.array([5.0]), np.array([0.0])
    v1, th1, ds = along_step(v, th, np.array([-5.0]), 0.1, hull, 10.0)
    assert th1[0] == pytest.approx(math.radians(3.0))       # turning toward P1 at 30 deg/s
    assert v1[0] == pytest.approx(5.0)                      # at speed: a U-turn, not a stop
    v2, _, _ = along_step(v, th, np.array([1.0]), 0.1, hull, 10.0)
    assert v2[0] == pytest.approx(4.8)                      # braking at 2 m/s^2
    v3, _, _ = along_step(v, th, np.array([9.0]), 0.1, hull, 10.0)
    assert v3[0] == pytest.approx(5.1)                      # accelerating at 1 m/s^2
    # no room on the water side: brake to rest first, then turn on the spot
    v4, th4, _ = along_step(v, th, np.array([-5.0]), 0.1, hull, 10.0, room_m=0.0)
    assert th4[0] == 0.0 and v4[0] == pytest.approx(4.8)


def test_track_speed_feeds_forward_and_never_overshoots_its_braking_profile():
    assert track_speed(0.0, 2.5, 10.0, 1.0) == 2.5
    assert track_speed(8.0, 0.0, 10.0, 1.0) == pytest.approx(4.0)      # sqrt(2 a e) < e / tau
    assert track_speed(0.5, 0.0, 10.0, 1.0) == pytest.approx(1.0)      # e / tau < sqrt(2 a e)
    assert track_speed(1e4, 0.0, 10.0, 1.0) == 10.0


@settings(max_examples=30, deadline=None)
@given(lat=st.floats(0.5, 10.0), acc=st.floats(0.5, 10.0), heading=st.floats(-3.1, 3.1),
       want=st.floats(-3.1, 3.1), sp=st.floats(0.0, 20.0))
def test_a_limited_intruder_never_turns_or_changes_speed_faster_than_its_limits(lat, acc, heading, want, sp):
    threat = Threat(15.0, lat_accel_m_s2=lat, accel_m_s2=acc)
    dt = 0.1
    v0 = np.array([min(sp, 15.0) * math.cos(heading), min(sp, 15.0) * math.sin(heading)])
    v1 = limit_intruder_velocity(v0, [20.0 * math.cos(want), 20.0 * math.sin(want)], dt, threat)
    s0, s1 = float(np.hypot(*v0)), float(np.hypot(*v1))
    assert s1 <= 15.0 + 1e-9
    assert abs(s1 - s0) <= acc * dt + 1e-9
    if s0 > 1e-6 and s1 > 1e-6:
        turn = abs(math.atan2(v0[0] * v1[1] - v0[1] * v1[0], float(v0 @ v1)))
        assert turn <= lat * dt / (0.5 * (s0 + s1)) + 1e-9


def test_bad_hull_and_threat_values_are_named():
    with pytest.raises(GuidanceError, match=r"hull.accel_m_s2: must be > 0 \(got -1\)"):
        Hull(-1)
    with pytest.raises(GuidanceError, match="threat.lat_accel_m_s2"):
        Threat(15.0, lat_accel_m_s2=float("nan"))
    with pytest.raises(GuidanceError, match="gain: must lie in"):
        dynamic_certificate(STRAIGHT, 5, V_R, V_I, Hull(1.0), gain=0.9)
    assert worst_hull([Hull(1.0, latency_s=0.1), Hull(2.0, turn_rate_deg_s=30.0, latency_s=0.4)]) == \
        Hull(1.0, turn_rate_deg_s=30.0, latency_s=0.4)


# -- the bound holds in the simulator, and is tight ----------------------------------------------

SUITE = ("greedy", "slide", "reverse", "jink", "turn-slide")


def _worst(hull, *, attackers=SUITE, gain=None, threat=None, seeds=8, dt_s=0.05, heading=0.0):
    worst, cert = 0.0, None
    for att in attackers:
        b = simulate_batch(STRAIGHT, seeds=np.arange(seeds), v_r=V_R, v_i=V_I, attacker=att, law="certified",
                           n=5, boats_start="formation", dt_s=dt_s, t_max_s=150, hull=hull, gain=gain,
                           threat=threat, boats_heading_rad=heading)
        assert not np.any(b.outcome == "timeout"), att
        worst = max(worst, float(np.nanmax(b.miss_m)))
        cert = b.certificate_dynamic_m
    return worst, cert


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(accel=st.floats(0.5, 3.0), turn=st.one_of(st.just(math.inf), st.floats(30.0, 120.0)),
       latency=st.floats(0.0, 0.5), heading=st.sampled_from([0.0, math.pi / 2, math.pi]),
       limited=st.booleans())
def test_simulated_worst_miss_stays_within_the_dynamic_certificate(accel, turn, latency, heading, limited):
    hull = Hull(accel, turn_rate_deg_s=turn, latency_s=latency)
    threat = Threat(V_I, lat_accel_m_s2=2.0, accel_m_s2=1.0) if limited else None
    dt = 0.05
    worst, cert = _worst(hull, attackers=("slide", "reverse"), threat=threat, seeds=3, dt_s=dt,
                         heading=heading)
    assert worst <= cert + (V_I + V_R) * dt


@pytest.mark.parametrize("accel", [0.5, 1.0])
def test_the_suite_reaches_90_percent_of_the_certificate_on_the_straight_scenario(accel):
    worst, cert = _worst(Hull(accel), attackers=("slide", "turn-slide"), dt_s=0.02)
    assert cert > certificate(STRAIGHT, 5, V_R, V_I)            # the hull costs something
    assert 0.9 * cert <= worst <= cert + (V_I + V_R) * 0.02


@pytest.mark.parametrize("attacker", ["reverse", "jink", "turn-slide"])
def test_each_new_adversary_beats_the_untuned_law_on_a_sluggish_hull(attacker):
    """Against the untuned law (k' = k) on a 0.5 m/s^2, 45 deg/s hull each new adversary misses by
    half as much again as the kinematic certificate that law would print (or more)."""
    hull = Hull(0.5, turn_rate_deg_s=45.0)
    worst, _ = _worst(hull, attackers=(attacker,), gain=V_R / V_I, seeds=16)
    assert worst >= 1.5 * certificate(STRAIGHT, 5, V_R, V_I)


def test_the_tuned_gain_beats_the_untuned_law_where_the_hull_is_sluggish():
    hull = Hull(0.5)
    tuned = dynamic_certificate(STRAIGHT, 5, V_R, V_I, hull)
    untuned = dynamic_certificate(STRAIGHT, 5, V_R, V_I, hull, gain=V_R / V_I)
    assert tuned.gain < V_R / V_I and tuned.value_m < 0.8 * untuned.value_m
    worst_untuned, _ = _worst(hull, attackers=("slide",), gain=V_R / V_I, seeds=4)
    assert worst_untuned > tuned.value_m + (V_I + V_R) * 0.05


def test_single_and_batch_agree_with_a_hull():
    hull = Hull(0.7, turn_rate_deg_s=60.0, latency_s=0.2)
    b = simulate_batch(STRAIGHT, seeds=[3], v_r=V_R, v_i=V_I, attacker="reverse", law="certified", n=5,
                       boats_start="formation", dt_s=0.05, t_max_s=150, hull=hull)
    one = simulate(STRAIGHT, seed=3, v_r=V_R, v_i=V_I, attacker="reverse", law="certified", n=5,
                   boats_start="formation", dt_s=0.05, t_max_s=150, hull=hull)
    assert one.outcomes[0].miss_m == pytest.approx(float(b.miss_m[0]), abs=1e-9)
    assert one.outcomes[0].certificate_dynamic_m == b.certificate_dynamic_m


def test_new_adversaries_reject_bad_parameters():
    with pytest.raises(GuidanceError, match="reversals must be an integer"):
        make_attacker("reverse", STRAIGHT, V_I, v_r=V_R, reversals=0)
    with pytest.raises(GuidanceError, match="end must be"):
        make_attacker("jink", STRAIGHT, V_I, v_r=V_R, end="middle")
    with pytest.raises(GuidanceError, match="dive_deg"):
        make_attacker("turn-slide", STRAIGHT, V_I, v_r=V_R, dive_deg=0)
