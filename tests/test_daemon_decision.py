"""The daemon's pure decision step (mav_bridge/daemon/decision.py), no sockets.

Sites are built in real projected frames (mav_bridge.geo.LocalFrame) so the
grid -> TRUE north conversion is exercised where it matters: a UTM zone far
from its central meridian at high latitude (meridian convergence ~4.7 deg).
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance import Region
from mav_bridge.daemon.decision import (Command, DecisionConfig, DecisionState, Fix, Inputs, Track, decide,
                                        law_functions, make_setpoint, rank_boats, track_fresh_s, track_target)
from mav_bridge.daemon.model import HullConfig, LawConfig, MarginsConfig, TimingConfig
from mav_bridge.geo import GEOD, LocalFrame

V_R = 10.0
V_I = 15.0


def _site(frame: LocalFrame, lon0, lat0, length_m=1000.0, depth_m=800.0, bearing_deg=60.0):
    """S: a geodesic-ish straight line from (lon0, lat0) on bearing ``bearing_deg``; R: the
    rectangle on its left (water side), built in the frame's metres."""
    x0, y0 = (float(v) for v in frame.to_local(lon0, lat0))
    lon1, lat1, _ = GEOD.fwd(lon0, lat0, bearing_deg, length_m)
    x1, y1 = (float(v) for v in frame.to_local(lon1, lat1))
    p1, p2 = np.array([x0, y0]), np.array([x1, y1])
    t = (p2 - p1) / np.hypot(*(p2 - p1))
    nrm = np.array([-t[1], t[0]])
    ring = [p1, p2, p2 + depth_m * nrm, p1 + depth_m * nrm]
    return Region(ring, [p1, p2]), (lon1, lat1)


@pytest.fixture(scope="module")
def polar():
    """UTM 33N (central meridian 15 E) at 70 N, 20 E: convergence about 4.7 degrees."""
    frame = LocalFrame("EPSG:32633")
    region, end = _site(frame, 20.0, 70.0)
    return frame, region, end


def _cfg(frame, region, *, u=0.0, sysid=1, law=None, law_params=None, **groups):
    """A DecisionConfig on (frame, region): ``law`` a LawFunctions, a (speeds, patrol, margin) tuple, or
    None (every boat asked for ``u``, patrol at the static barrier); ``law_params`` the rest of its
    LawConfig; ``groups`` the other groups (hull=, margins=, timing=, gate=)."""
    if law is None:
        law = dict(speeds_fn=lambda c, x: np.full(len(c), u),
                   patrol_fn=lambda n: (2 * np.arange(1, n + 1) - 1) * region.boundary.length_m / (2 * n))
    elif isinstance(law, tuple) and not hasattr(law, "_asdict"):
        law = dict(speeds_fn=law[0], patrol_fn=law[1], margin_fn=law[2])
    else:
        law = law._asdict()
    return DecisionConfig(region=region, frame=frame, own_sysid=sysid, v_r_m_s=V_R, v_i_m_s=V_I,
                          law=LawConfig(**law, **(law_params or {})), **groups)


def _fix(frame, xy, t, vn=0.0, ve=0.0):
    lon, lat = frame.to_lonlat(xy[0], xy[1])
    return Fix(float(lon), float(lat), vn, ve, t)


def _water_point(region, s_m, off_m):
    b = region.boundary
    t = b.tangent_at(s_m)
    return b.point_at(s_m) + off_m * np.array([-t[1], t[0]])


def _true_bearing_deg(vn, ve):
    return math.degrees(math.atan2(ve, vn)) % 360.0


# -- setpoint conversion ---------------------------------------------------------------

def test_along_track_command_points_along_S_in_true_north(polar):
    """DESIGN sec. 4: grid directions are converted to TRUE north. A boat on S asked for +v_r
    must head along S's true (geodesic) bearing, not its grid bearing (they differ ~4.7 deg)."""
    frame, region, (lon1, lat1) = polar
    cfg = _cfg(frame, region, u=V_R)
    p = region.boundary.point_at(200.0)
    d = decide(cfg, Inputs(10.0, _fix(frame, p, 10.0), {}, {1: _track(frame, region, 500.0, 300.0, 10.0)}))
    cmd = d.command
    assert cmd.kind == "velocity" and cmd.posture == "intercept"
    assert 0.999 * V_R <= math.hypot(cmd.vn_m_s, cmd.ve_m_s) <= V_R    # UTM scale factor ~0.9996
    lon, lat = frame.to_lonlat(p[0], p[1])
    fwd, _, _ = GEOD.inv(float(lon), float(lat), lon1, lat1)
    got = _true_bearing_deg(cmd.vn_m_s, cmd.ve_m_s)
    assert abs((got - fwd % 360.0 + 180) % 360 - 180) < 0.05
    grid_bearing = math.degrees(math.atan2(*region.boundary.tangent_at(200.0))) % 360
    assert abs(grid_bearing - got) > 3.0       # the conversion matters here


def _track(frame, region, s_m, off_m, t, mmsi=503000001):
    xy = _water_point(region, s_m, off_m)
    lon, lat = frame.to_lonlat(xy[0], xy[1])
    return Track(mmsi, float(lon), float(lat), 0.0, 0.0, t)


def test_cross_track_pulls_boat_back_onto_S(polar):
    frame, region, _ = polar
    cfg = _cfg(frame, region, law_params=dict(cross_track_gain_per_s=0.5), hull=HullConfig(deadman_s=None))
    p = _water_point(region, 400.0, 6.0)              # 6 m off S, no along-track demand
    kind, v, hold, u = make_setpoint(cfg, p, 400.0, 0.0)
    foot = region.boundary.point_at(400.0)
    assert kind == "velocity" and u == 0.0
    np.testing.assert_allclose(v, 0.5 * (foot - p), atol=1e-9)


def test_speed_capped_at_v_r(polar):
    frame, region, _ = polar
    cfg = _cfg(frame, region, law_params=dict(cross_track_gain_per_s=2.0), hull=HullConfig(deadman_s=None))
    p = _water_point(region, 500.0, 50.0)             # far off S and full along-track demand
    kind, v, _, _ = make_setpoint(cfg, p, 500.0, V_R)
    assert kind == "velocity"
    assert np.hypot(*v) == pytest.approx(V_R)


@pytest.mark.parametrize("off_m,u", [(6.0, 0.0), (2.0, V_R), (30.0, V_R), (0.0, 0.5 * V_R)])
def test_a_dead_daemons_last_setpoint_cannot_carry_the_boat_across_S(polar, off_m, u):
    """If the daemon died now, the autopilot would hold the last velocity for deadman_s (ArduPilot's
    guided timeout) and then brake along it: the landward travel of that run stays within the boat's
    distance from S, and the component along S is untouched."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, law_params=dict(cross_track_gain_per_s=2.0), hull=HullConfig(deadman_s=3.0, brake_accel_m_s2=1.0))
    p = _water_point(region, 400.0, off_m)
    free = make_setpoint(_cfg(frame, region, law_params=dict(cross_track_gain_per_s=2.0), hull=HullConfig(deadman_s=None)), p, 400.0, u)[1]
    kind, v, _, _ = make_setpoint(cfg, p, 400.0, u)
    b = region.boundary
    t = b.tangent_at(400.0)
    n = np.array([-t[1], t[0]])                         # into the water (_water_point's side)
    landward = -float(np.dot(v, n))
    speed = float(np.hypot(*v))
    run_m = landward * (3.0 + speed / 2.0)
    assert run_m <= off_m + 1e-9, (off_m, v, run_m)
    assert float(np.dot(v, t)) == pytest.approx(float(np.dot(free, t)), abs=1e-9)
    if off_m > 0 and u == 0.0:
        assert landward > 0                             # it still closes on S, more slowly


def test_never_past_the_ends_of_S(polar):
    frame, region, _ = polar
    cfg = _cfg(frame, region, timing=TimingConfig(period_s=0.1))
    L = region.boundary.length_m
    _, v, _, u = make_setpoint(cfg, region.boundary.point_at(L - 0.3), L - 0.3, V_R)
    assert u == pytest.approx(3.0)                    # 0.3 m left in one 0.1 s period
    kind, v, hold, u = make_setpoint(cfg, region.boundary.point_at(0.0), 0.0, -V_R)
    assert kind == "position" and u == 0.0            # at P1 asked to go further: hold at P1
    np.testing.assert_allclose(hold, region.boundary.point_at(0.0))


@settings(max_examples=150, deadline=None)
@given(s=st.floats(0.0, 1000.0), off=st.floats(-3.0, 60.0), u=st.floats(-V_R, V_R),
       gain=st.floats(0.0, 3.0))
def test_command_never_leaves_R_within_a_period(s, off, u, gain):
    """DESIGN sec. 4: the command never points out of the water polygon. From a boat in R the
    segment it would travel in one period stays in R; from a boat just outside R (GPS noise on
    the land side of S) the command brings it closer to S. Speed never exceeds v_r."""
    frame, region = _TENT
    cfg = _cfg(frame, region, law_params=dict(cross_track_gain_per_s=gain), timing=TimingConfig(period_s=0.5))
    s = min(s, region.boundary.length_m)
    p = _water_point(region, s, off)
    kind, v, hold, _ = make_setpoint(cfg, p, s, u)
    assert np.hypot(*v) <= V_R + 1e-9
    if kind == "position":
        assert region.contains(hold)
        return
    q = p + v * cfg.timing.period_s
    if region.contains(p):
        assert region.segments_inside(p, q)[0]
    else:
        dist = lambda z: region.polygon.distance(shapely.geometry.Point(z))  # noqa: E731
        assert region.contains(q) or dist(q) <= dist(p) + 1e-9


def test_a_boat_just_outside_R_still_moves_along_S(polar):
    """Seen in the mock: a boat that stopped 0.4 m on the land side of S must not be frozen by the
    "never out of R" rule; it may run along S (getting no further from the water) and is pulled in."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, law_params=dict(cross_track_gain_per_s=0.5))
    p = _water_point(region, 400.0, -0.4)
    assert not region.contains(p)
    kind, v, _, u = make_setpoint(cfg, p, 400.0, -V_R)
    assert kind == "velocity" and u == pytest.approx(-V_R)
    assert np.dot(v, region.boundary.tangent_at(400.0)) < -0.9 * V_R


def _tent_site():
    """A V-shaped S (its corner a convex corner of R) in a local aeqd frame: past the corner
    the tangent of the first edge points out of R, so the chord fallback is exercised."""
    frame = LocalFrame.centred(10.0, 60.0)
    s_xy = np.array([[0.0, 0.0], [500.0, -150.0], [1000.0, 0.0]])
    ring = np.array([[0.0, 0.0], [500.0, -150.0], [1000.0, 0.0], [1000.0, 800.0], [0.0, 800.0]])
    return frame, Region(ring, s_xy)


_TENT = _tent_site()


def test_corner_of_tent_uses_the_chord():
    frame, region = _TENT
    cfg = _cfg(frame, region, timing=TimingConfig(period_s=1.0), law_params=dict(cross_track_gain_per_s=0.0))
    s = region.boundary.vertex_s_m[1] - 2.0           # 2 m before the corner, heading past it
    p = region.boundary.point_at(s) + np.array([0.0, 0.01])
    kind, v, _, _ = make_setpoint(cfg, p, s, V_R)
    t_in = region.boundary.tangent_at(s)
    assert kind == "velocity"
    assert region.segments_inside(p, p + v * cfg.timing.period_s)[0]
    assert not region.segments_inside(p, p + V_R * t_in * cfg.timing.period_s)[0]   # the plain tangent would leave R


def test_hold_still_is_a_position_target_on_ardupilot_and_zero_on_px4(polar):
    """ArduPilot turns (0, 0) into "stop and face north" (DESIGN sec. 7): hold with a position."""
    frame, region, _ = polar
    p = region.boundary.point_at(300.0)
    ap = _cfg(frame, region, u=0.0)
    d = decide(ap, Inputs(5.0, _fix(frame, p, 5.0), {}, {7: _track(frame, region, 500, 300, 5.0, 7)}))
    assert d.command.kind == "position"
    lon, lat = frame.to_lonlat(p[0], p[1])
    assert d.command.lat_deg == pytest.approx(float(lat), abs=1e-7)
    assert d.command.lon_deg == pytest.approx(float(lon), abs=1e-7)
    px4 = _cfg(frame, region, u=0.0, hull=HullConfig(hold_with_position=False))
    d = decide(px4, Inputs(5.0, _fix(frame, p, 5.0), {}, {7: _track(frame, region, 500, 300, 5.0, 7)}))
    assert d.command.kind == "velocity"
    assert math.hypot(d.command.vn_m_s, d.command.ve_m_s) < 1e-6


# -- ranking, team-mates, stale inputs -----------------------------------------------------

def test_rank_boats_orders_by_arc_length_then_sysid():
    frame, region = _TENT
    b = region.boundary
    pos = {5: b.point_at(800.0), 1: b.point_at(100.0), 3: b.point_at(100.0), 2: b.point_at(450.0)}
    order, c, rank = rank_boats(b, 3, pos)
    assert order == (1, 3, 2, 5)
    assert rank == 1
    np.testing.assert_allclose(c, [100, 100, 450, 800], atol=1e-6)


def test_lost_and_new_team_mates_change_the_rank(polar):
    frame, region, _ = polar
    cfg = _cfg(frame, region, sysid=2, timing=TimingConfig(mate_timeout_s=3.0))
    b = region.boundary
    own = _fix(frame, b.point_at(500.0), 10.0)
    mates = {1: _fix(frame, b.point_at(100.0), 9.0), 3: _fix(frame, b.point_at(900.0), 9.5)}
    d1 = decide(cfg, Inputs(10.0, own, mates, {}))
    assert (d1.command.rank, d1.command.n_boats, d1.command.neighbours) == (2, 3, (1, 3))
    assert [e.kind for e in d1.events] == ["position", "rank"]
    # boat 1 falls silent for more than mate_timeout: out of the ranking, we become rank 1
    own2 = _fix(frame, b.point_at(500.0), 12.4)
    mates2 = {1: mates[1], 3: _fix(frame, b.point_at(900.0), 12.3)}
    d2 = decide(cfg, Inputs(12.5, own2, mates2, {}), d1.state)
    assert (d2.command.rank, d2.command.n_boats, d2.command.neighbours) == (1, 2, (None, 3))
    assert any(e.kind == "rank" and "lost 1" in e.text for e in d2.events)
    # a new boat 4 appears below us
    mates3 = {**mates2, 4: _fix(frame, b.point_at(50.0), 12.5)}
    d3 = decide(cfg, Inputs(12.6, own2, mates3, {}), d2.state)
    assert (d3.command.rank, d3.command.n_boats) == (2, 3)
    assert any("joined 4" in e.text for e in d3.events)
    # no change: no event
    d4 = decide(cfg, Inputs(12.7, own2, mates3, {}), d3.state)
    assert d4.events == ()


def test_patrol_holds_the_barrier_point_of_its_rank(polar):
    frame, region, _ = polar
    cfg = _cfg(frame, region, sysid=2)
    b = region.boundary
    L = b.length_m
    mates = {1: _fix(frame, b.point_at(10.0), 0.0), 3: _fix(frame, b.point_at(990.0), 0.0)}
    d = decide(cfg, Inputs(0.0, _fix(frame, b.point_at(L / 2), 0.0), mates, {}))
    assert d.command.posture == "patrol" and d.command.kind == "position"
    # away from its point the boat is sent toward it along S at up to v_r
    d = decide(cfg, Inputs(0.0, _fix(frame, b.point_at(L / 2 - 100.0), 0.0), mates, {}))
    assert d.command.kind == "velocity" and d.command.u_m_s == pytest.approx(V_R)


def test_own_position_stale_sends_nothing_and_reports_failsafe(polar):
    frame, region, _ = polar
    cfg = _cfg(frame, region, timing=TimingConfig(own_timeout_s=1.0))
    own = _fix(frame, region.boundary.point_at(100.0), 0.0)
    d1 = decide(cfg, Inputs(0.9, own, {}, {}))
    assert d1.command.kind != "none"
    d2 = decide(cfg, Inputs(1.2, own, {}, {}), d1.state)
    assert d2.command == Command("none")
    assert [e.kind for e in d2.events] == ["failsafe"]
    d3 = decide(cfg, Inputs(1.3, own, {}, {}), d2.state)
    assert d3.command.kind == "none" and d3.events == ()
    d4 = decide(cfg, Inputs(None or 0.0, None, {}, {}))
    assert d4.command.kind == "none"


def test_own_fix_that_arrived_late_is_as_old_as_its_measured_delay(polar):
    """The own fix's transit is the autopilot link's measured delay (stamps.BacklogMeter): it counts
    against own_timeout_s from the sample, not the arrival (an own fix 1.2 s old that just arrived
    is stale), and a smaller delay is not (the fix is used)."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, timing=TimingConfig(own_timeout_s=1.0))
    own = dataclasses.replace(_fix(frame, region.boundary.point_at(100.0), 0.0), t_s=5.0, transit_s=1.2)
    d = decide(cfg, Inputs(5.0, own, {}, {}))
    assert d.command == Command("none")
    d = decide(cfg, Inputs(5.0, dataclasses.replace(own, transit_s=0.3), {}, {}))
    assert d.command.kind != "none"
    d = decide(cfg, Inputs(5.8, dataclasses.replace(own, transit_s=0.3), {}, {}))
    assert d.command == Command("none")           # 0.8 s since arrival + 0.3 s of delay


def test_stale_track_returns_to_patrol_with_an_event(polar):
    frame, region, _ = polar
    cfg = _cfg(frame, region, u=V_R, timing=TimingConfig(track_timeout_s=5.0, track_predict_s=10.0))
    own = lambda t: _fix(frame, region.boundary.point_at(100.0), t)  # noqa: E731
    tr = {42: _track(frame, region, 600.0, 200.0, 0.0, 42)}
    d1 = decide(cfg, Inputs(4.9, own(4.9), {}, tr))
    assert d1.command.posture == "intercept" and d1.command.target_mmsi == 42
    assert any(e.kind == "assigned" for e in d1.events)
    d2 = decide(cfg, Inputs(5.1, own(5.1), {}, tr), d1.state)
    assert d2.command.posture == "patrol" and d2.command.target_mmsi is None
    assert [e.kind for e in d2.events] == ["track_lost"]


def test_several_intruders_paper_rule_eq22_keyed_by_mmsi(polar):
    """Several intruders, paper law: boat 1 answers the intruder nearest P1, boat n the one farthest
    (eq. 22, guidance.assign); tracks are keyed by MMSI, so the dict order does not matter."""
    frame, region, _ = polar
    b = region.boundary
    law = law_functions("paper", region, V_R, V_I, delta_m=1.0, dt_s=0.1)
    pos = {1: b.point_at(100.0), 2: b.point_at(500.0), 3: b.point_at(900.0)}
    near = _track(frame, region, 50.0, 300.0, 0.0, 900)
    far = _track(frame, region, 950.0, 300.0, 0.0, 100)
    got = {}
    for sysid in (1, 3):
        cfg = _cfg(frame, region, sysid=sysid, law=law)
        own = _fix(frame, pos[sysid], 0.0)
        mates = {k: _fix(frame, v, 0.0) for k, v in pos.items() if k != sysid}
        for tracks in ({900: near, 100: far}, {100: far, 900: near}):
            d = decide(cfg, Inputs(0.1, own, mates, tracks))
            got.setdefault(sysid, set()).add(d.command.target_mmsi)
            assert d.state.plan is not None and d.state.plan.rule == "paper22"
    assert got == {1: {900}, 3: {100}}


def test_several_intruders_certified_plan_is_kept_between_steps(polar):
    """Certified law with two intruders: our contiguous-group plan (guidance.assign_ours); the
    previous plan is carried in the decision state for its hysteresis."""
    frame, region, _ = polar
    b = region.boundary
    law = law_functions("certified", region, V_R, V_I, dt_s=0.1)
    cfg = _cfg(frame, region, sysid=1, law=law)
    mates = {2: _fix(frame, b.point_at(500.0), 0.0), 3: _fix(frame, b.point_at(900.0), 0.0)}
    tracks = {7: _track(frame, region, 100.0, 300.0, 0.0, 7), 8: _track(frame, region, 900.0, 300.0, 0.0, 8)}
    d1 = decide(cfg, Inputs(0.1, _fix(frame, b.point_at(100.0), 0.1), mates, tracks))
    assert d1.command.target_mmsi == 7 and d1.state.plan.rule == "ours"
    d2 = decide(cfg, Inputs(0.2, _fix(frame, b.point_at(100.0), 0.2), mates, tracks), d1.state)
    assert d2.command.target_mmsi == 7
    np.testing.assert_allclose(d2.state.plan.target_s_m, d1.state.plan.target_s_m)


def test_dead_reckoning_moves_a_track_by_its_velocity(polar):
    """A 0.5 s old track moving north-east at 10 m/s is used 5 m further on (bounded by
    max_extrapolation_s)."""
    frame, region, _ = polar
    got = {}

    def law(c, x):
        got["x"] = np.array(x)
        return np.zeros(len(c))

    cfg = _cfg(frame, region, law=(law, lambda n: np.zeros(n), None))
    xy = _water_point(region, 500.0, 300.0)
    lon, lat = (float(v) for v in frame.to_lonlat(*xy))
    tr = Track(1, lon, lat, 10.0 / math.sqrt(2), 10.0 / math.sqrt(2), 0.0)
    decide(cfg, Inputs(0.5, _fix(frame, region.boundary.point_at(100.0), 0.5), {}, {1: tr}))
    moved = got["x"] - xy
    assert np.hypot(*moved) == pytest.approx(5.0, rel=1e-3)


def test_a_track_s_transit_adds_to_its_prediction_but_not_to_its_staleness(polar):
    """A track that arrived 0.5 s ago after 0.3 s in transit is used 0.8 s of motion further on;
    one that arrived just inside the freshness window is still used (its transit does not shorten
    the hold-over), just past it, it is dropped. Without input-age compensation the transit is ignored."""
    frame, region, _ = polar
    got = {}

    def law(c, x):
        got["x"] = np.array(x)
        return np.zeros(len(c))

    xy = _water_point(region, 500.0, 300.0)
    lon, lat = (float(v) for v in frame.to_lonlat(*xy))
    tr = Track(1, lon, lat, 10.0 / math.sqrt(2), 10.0 / math.sqrt(2), 0.0, transit_s=0.3)
    own = region.boundary.point_at(100.0)
    cfg = _cfg(frame, region, law=(law, lambda n: np.zeros(n), None))
    decide(cfg, Inputs(0.5, _fix(frame, own, 0.5), {}, {1: tr}))
    assert np.hypot(*(got["x"] - xy)) == pytest.approx(8.0, rel=1e-3)
    fresh_s = track_fresh_s(cfg)
    got.clear()
    decide(cfg, Inputs(fresh_s - 0.01, _fix(frame, own, fresh_s - 0.01), {}, {1: tr}))
    assert "x" in got and np.hypot(*(got["x"] - xy)) == pytest.approx(10.0 * (fresh_s + 0.29), rel=1e-3)
    got.clear()
    d = decide(cfg, Inputs(fresh_s + 0.01, _fix(frame, own, fresh_s + 0.01), {}, {1: tr}))
    assert "x" not in got and d.command.posture != "intercept"
    off = _cfg(frame, region, law=(law, lambda n: np.zeros(n), None), timing=TimingConfig(predict_input_age=False))
    decide(off, Inputs(0.5, _fix(frame, own, 0.5), {}, {1: tr}))
    assert np.hypot(*(got["x"] - xy)) == pytest.approx(5.0, rel=1e-3)


def test_certified_law_through_decide_moves_toward_its_formation_target(polar):
    """With the real certified law: a lone boat at P1 and an intruder over the middle of S is
    sent along S toward k a + (1 - k) L/2 at full speed."""
    frame, region, _ = polar
    law = law_functions("certified", region, V_R, V_I, dt_s=0.1)
    cfg = _cfg(frame, region, law=law)
    d = decide(cfg, Inputs(1.0, _fix(frame, region.boundary.point_at(0.0), 1.0), {},
                           {5: _track(frame, region, 500.0, 400.0, 1.0, 5)}))
    assert d.command.posture == "intercept"
    assert d.command.u_m_s == pytest.approx(V_R)
    assert math.isfinite(d.command.margin_m)
    assert d.state == DecisionState(own_fresh=True, posture="intercept", target_mmsi=5, ranked=(1,), rank=1)


@settings(max_examples=60, deadline=None)
@given(d=st.floats(-400.0, 400.0), v0=st.floats(0.0, V_R))
def test_braking_profile_stops_a_slew_limited_hull_at_its_target(d, v0):
    """track_target: a hull whose speed slews at brake_accel_m_s2 toward the commanded along-track
    speed (10 Hz, as the streamer) reaches a fixed target at distance d and stops there. Starting
    toward the target at a speed it can still stop from, it never overshoots by more than the hold
    band plus 1 m (a plain |e|/tau law overshoots by about v^2/2a and has to turn round)."""
    frame, region = _TENT
    cfg = _cfg(frame, region, hull=HullConfig(brake_accel_m_s2=1.0), law_params=dict(tau_s=0.5, hold_band_m=1.0))
    dt, a = 0.1, 1.0
    s, v = 500.0, math.copysign(min(v0, math.sqrt(2 * a * abs(d))), d)
    goal = 500.0 + d
    worst = 0.0
    for _ in range(int((abs(d) / 1.0 + 20) / dt)):
        u, hold = track_target(cfg, s, goal)
        cmd = 0.0 if hold is not None else u
        v += float(np.clip(cmd - v, -a * dt, a * dt))
        s += v * dt
        worst = max(worst, (s - goal) * math.copysign(1.0, d))
    assert worst <= cfg.law.hold_band_m + 1.0
    assert abs(s - goal) < 2.0


def test_track_target_feeds_forward_the_target_speed(polar):
    frame, region, _ = polar
    cfg = _cfg(frame, region)
    u, hold = track_target(cfg, 300.0, 300.0, 2.5)
    assert u == pytest.approx(2.5) and hold is None
    u, hold = track_target(cfg, 300.0, 300.4, 0.0)
    assert hold == pytest.approx(300.4)


def test_paper_law_through_decide_runs_toward_the_dangerous_side(polar):
    """law = "paper" (eq. 7/17, boundary layer 1 m): a lone boat at the middle of S and an intruder
    off towards P2 is sent along S toward P2 at v_r; mirrored, toward P1."""
    frame, region, _ = polar
    law = law_functions("paper", region, V_R, V_I, delta_m=1.0, dt_s=0.1)
    cfg = _cfg(frame, region, law=law)
    own = _fix(frame, region.boundary.point_at(500.0), 1.0)
    d = decide(cfg, Inputs(1.0, own, {}, {5: _track(frame, region, 800.0, 200.0, 1.0, 5)}))
    assert d.command.kind == "velocity" and d.command.u_m_s == pytest.approx(V_R)
    d = decide(cfg, Inputs(1.0, own, {}, {5: _track(frame, region, 200.0, 200.0, 1.0, 5)}))
    assert d.command.u_m_s == pytest.approx(-V_R)
    assert math.isfinite(d.command.margin_m)


def test_a_track_or_mate_that_cannot_be_placed_is_ignored_not_fatal(polar):
    """A track with |lat| > 90 (AIS "not available" is 91 deg) or a mate at an impossible place must
    not make the decision step raise: that input is skipped, the rest is used."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, u=V_R)
    b = region.boundary
    own = _fix(frame, b.point_at(100.0), 1.0)
    good = _track(frame, region, 600.0, 200.0, 1.0, 7)
    bad = Track(8, 15.0, 91.0, 0.0, 0.0, 1.0)
    mates = {2: Fix(15.0, 95.0, 0.0, 0.0, 1.0), 3: _fix(frame, b.point_at(900.0), 1.0)}
    d = decide(cfg, Inputs(1.0, own, mates, {8: bad, 7: good}))
    assert d.command.target_mmsi == 7 and d.command.n_boats == 2 and d.command.kind == "velocity"
    d = decide(cfg, Inputs(1.0, own, mates, {8: bad}))
    assert d.command.posture == "patrol"
    d = decide(cfg, Inputs(1.0, Fix(15.0, 91.0, 0.0, 0.0, 1.0), {}, {}))
    assert d.command.kind == "none"


# -- decide's steps, one by one ------------------------------------------------------------------

from mav_bridge.daemon import decision as D  # noqa: E402  (the steps by name)


def test_step_own_position_freshness_placement_and_events(polar):
    """own_position: None with a failsafe WARNING when the own fix goes stale or cannot be placed (only on
    the change: a boat already stale says nothing again); the dead-reckoned position, and 'position OK'
    when it was not fresh before; with predict_input_age off, the reported position as it is."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, timing=TimingConfig(own_timeout_s=1.0))
    xy = _water_point(region, 300.0, 20.0)
    fresh, stale = DecisionState(own_fresh=True), DecisionState()
    moving = _fix(frame, xy, 9.5, vn=2.0, ve=0.0)
    p, ev = D.own_position(cfg, Inputs(10.0, moving), stale)
    ve_g, vn_g = frame.true_to_grid_cell(moving.lon_deg, moving.lat_deg, 2.0, 0.0)
    assert p == pytest.approx(np.asarray(xy) + 0.5 * np.array([ve_g, vn_g]), abs=1e-6)
    assert [e.kind for e in ev] == ["position"]
    assert D.own_position(cfg, Inputs(10.0, moving), fresh)[1] == []
    off = _cfg(frame, region, timing=TimingConfig(own_timeout_s=1.0, predict_input_age=False))
    assert D.own_position(off, Inputs(10.0, moving), fresh)[0] == pytest.approx(xy, abs=1e-6)
    p, ev = D.own_position(cfg, Inputs(11.6, moving), fresh)
    assert p is None and [(e.kind, e.severity) for e in ev] == [("failsafe", 4)] and "2.1 s old" in ev[0].text
    assert D.own_position(cfg, Inputs(11.6, moving), stale) == (None, [])
    assert D.own_position(cfg, Inputs(11.6, None), fresh)[1][0].text.startswith("own position stale (never)")
    p, ev = D.own_position(cfg, Inputs(10.0, Fix(15.0, 91.0, 0.0, 0.0, 10.0)), fresh)
    assert p is None and "unusable" in ev[0].text


def test_step_mate_positions_drops_self_silent_and_unplaceable_mates(polar):
    """mate_positions: every team-mate heard within mate_timeout_s (from arrival), dead-reckoned over its
    arrival age plus transit; not the own sysid, not the silent, not one outside the frame."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, sysid=1, timing=TimingConfig(mate_timeout_s=3.0))
    a, b = _water_point(region, 200.0, 10.0), _water_point(region, 700.0, 10.0)
    heard = _fix(frame, a, 9.0, vn=1.0)
    mates = {1: _fix(frame, a, 10.0), 2: Fix(heard.lon_deg, heard.lat_deg, 1.0, 0.0, 9.0, transit_s=0.25),
             3: _fix(frame, b, 6.5), 4: Fix(15.0, 95.0, 0.0, 0.0, 10.0)}     # 3 silent for 3.5 s
    got = D.mate_positions(cfg, Inputs(10.0, None, mates))
    assert sorted(got) == [2]
    ve_g, vn_g = frame.true_to_grid_cell(mates[2].lon_deg, mates[2].lat_deg, 1.0, 0.0)
    assert got[2] == pytest.approx(np.asarray(a) + 1.0 * np.array([ve_g, vn_g]), abs=1e-6)   # 1.25 s capped at 1


def test_step_rank_events_say_who_joined_and_who_was_lost():
    """rank_events: nothing when the ranked boats are the same; own rank / count, joined (not on the
    first ranking) and lost boats otherwise."""
    assert D.rank_events((1, 2), (1, 2), 0) == []
    assert [e.text for e in D.rank_events((), (1, 2), 1)] == ["rank 2/2"]
    assert [e.text for e in D.rank_events((1, 3), (1, 2, 4), 0)] == ["rank 1/3 joined 2,4 lost 3"]


def test_step_fresh_tracks_by_mmsi_predicted_and_fresh_only(polar):
    """fresh_tracks: sorted by MMSI, only those reported within track_fresh_s, each predicted over its
    age plus transit (transit only with predict_input_age), the unplaceable left out."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, timing=TimingConfig(track_timeout_s=5.0, track_predict_s=3.0))
    xy = _water_point(region, 500.0, 300.0)
    lon, lat = (float(v) for v in frame.to_lonlat(*xy))
    tracks = {9: Track(9, lon, lat, 0.0, 5.0, 8.0, transit_s=0.5), 7: Track(7, lon, lat, 0.0, 0.0, 9.0),
              8: Track(8, lon, lat, 0.0, 0.0, 6.9), 6: Track(6, 15.0, 91.0, 0.0, 0.0, 9.5)}
    got = D.fresh_tracks(cfg, Inputs(10.0, None, {}, tracks))
    assert [t.mmsi for t in got] == [7, 9] and got[1].track is tracks[9]
    ve_g, vn_g = frame.true_to_grid_cell(lon, lat, 0.0, 5.0)
    assert got[1].xy == pytest.approx(np.asarray(xy) + 2.5 * np.array([ve_g, vn_g]), abs=1e-6)
    off = _cfg(frame, region, timing=TimingConfig(track_timeout_s=5.0, track_predict_s=3.0, predict_input_age=False))
    assert D.fresh_tracks(off, Inputs(10.0, None, {}, tracks))[1].xy == pytest.approx(
        np.asarray(xy) + 2.0 * np.array([ve_g, vn_g]), abs=1e-6)


def test_step_intercept_speed_one_track_several_tracks_and_targets(polar):
    """intercept_speed: one track, the law's speed for the own rank (answered 0, no plan); a law with
    targets, track_target toward c_i* with the feed-forward of c_i* at the track lookahead_s ahead;
    several tracks with a team_fn, the plan's intruder for the own rank and its speed or target."""
    frame, region, _ = polar
    c = np.array([100.0, 400.0, 800.0])
    xy = _water_point(region, 500.0, 300.0)
    lon, lat = (float(v) for v in frame.to_lonlat(*xy))
    one = [D.PlacedTrack(7, Track(7, lon, lat, 0.0, 3.0, 10.0), np.asarray(xy, dtype=float))]
    law = (lambda c_, x: np.array([1.0, 2.0, 3.0]), lambda n: np.zeros(n), None)
    assert D.intercept_speed(_cfg(frame, region, law=law), c, 1, one) == (2.0, None, 0, None)

    def targets(c_, x):
        return np.full(len(c_), float(x[0]) - 100.0)
    cfg = _cfg(frame, region, law_params=dict(targets_fn=targets, lookahead_s=0.5))
    ve_g, _ = frame.true_to_grid_cell(lon, lat, 0.0, 3.0)
    want = D.track_target(cfg, 400.0, float(xy[0]) - 100.0, ve_g)
    got = D.intercept_speed(cfg, c, 1, one)
    assert got.u_m_s == pytest.approx(want[0], rel=1e-9) and got.answered == 0 and got.hold_s_m == want[1]

    class Plan:
        target_s_m = np.array([np.nan, 450.0, np.nan])
    calls = []

    def team_fn(c_, xs, ids, prev):
        calls.append((xs.shape, tuple(ids), prev))
        return np.array([0.5, 0.6, 0.7]), np.array([0, 1, -1]), Plan()
    two = one + [D.PlacedTrack(8, one[0].track, one[0].xy + 50.0)]
    cfg = _cfg(frame, region, law_params=dict(team_fn=team_fn))
    got = D.intercept_speed(cfg, c, 1, two, prev_plan="before")
    assert calls == [((2, 2), (7, 8), "before")] and got.answered == 1 and isinstance(got.plan, Plan)
    assert got.u_m_s == D.track_target(cfg, 400.0, 450.0)[0]
    assert D.intercept_speed(cfg, c, 0, two).u_m_s == 0.5            # no target point: the plan's speed
    assert D.intercept_speed(cfg, c, 2, two).answered == -1           # this boat answers nobody


def test_step_patrol_speed_tracks_the_patrol_target_of_the_own_rank(polar):
    """patrol_speed: track_target toward patrol_fn(n)[rank]."""
    frame, region, _ = polar
    cfg = _cfg(frame, region)
    c = np.array([100.0, 400.0, 820.0])
    L = region.boundary.length_m
    for rank in range(3):
        assert D.patrol_speed(cfg, c, rank) == D.track_target(cfg, c[rank], (2 * rank + 1) * L / 6)


def test_step_grid_setpoint_holds_within_the_band_and_shapes_turns(polar):
    """grid_setpoint: a hold at the hold point it is given, or at s + u tau when that is within
    hold_band_m of s; make_setpoint's velocity otherwise, shaped by shape_turn with the own fix."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, margins=MarginsConfig(standoff_m=12.0))
    p = _water_point(region, 500.0, 2.0)
    kind, v, hold, u = D.grid_setpoint(cfg, p, 500.0, 1.5)                # 0.75 m within tau: hold
    assert kind == "position" and u == 0.0 and hold is not None
    kind, _, hold2, _ = D.grid_setpoint(cfg, p, 500.0, 5.0, hold_s_m=520.0)
    assert kind == "position" and np.hypot(*(hold2 - D.aim_point(cfg, 520.0))) < 1e-9
    assert D.grid_setpoint(cfg, p, 500.0, 5.0)[:2][1] == pytest.approx(make_setpoint(cfg, p, 500.0, 5.0)[1])
    lon, lat = (float(x) for x in frame.to_lonlat(*p))
    landward = np.degrees(np.arctan2(*(-D.inward_normal(cfg, 500.0)))) % 360   # grid bearing to the land
    own = Fix(lon, lat, 0.0, 0.0, 0.0, hdg_deg=float(landward))
    shaped = D.grid_setpoint(cfg, p, 500.0, -5.0, own=own)[1]
    assert np.hypot(*shaped) < np.hypot(*make_setpoint(cfg, p, 500.0, -5.0)[1]) - 1.0   # slowed to turn
    assert shaped == pytest.approx(D.shape_turn(cfg, p, 500.0, make_setpoint(cfg, p, 500.0, -5.0)[1],
                                                D.own_heading_grid(cfg, own), 0.0))


def test_step_target_events_on_change_only():
    """target_events: assigned (WARNING) on a new intruder, track_lost when none is answered any more."""
    assert D.target_events(7, 7) == [] and D.target_events(None, None) == []
    assert [(e.kind, e.severity) for e in D.target_events(7, 8)] == [("assigned", 4)]
    assert D.target_events(7, None)[0].text == "track 7 lost: patrol"


def test_step_true_command_converts_to_true_north_and_caps_true_speed(polar):
    """true_command: a hold in lat/lon of the hold point; a velocity through the frame's cached
    grid -> TRUE transform at the boat, its TRUE speed at most v_r."""
    frame, region, _ = polar
    cfg = _cfg(frame, region)
    p = _water_point(region, 500.0, 20.0)
    hold = _water_point(region, 510.0, 12.0)
    cmd = D.true_command(cfg, p, "position", np.zeros(2), hold)
    lon, lat = frame.to_lonlat(*hold)
    assert cmd.kind == "position" and (cmd.lat_deg, cmd.lon_deg) == (float(lat), float(lon))
    lon, lat = (float(v) for v in frame.to_lonlat(*p))
    cmd = D.true_command(cfg, p, "velocity", np.array([3.0, 4.0]), None)
    assert (cmd.vn_m_s, cmd.ve_m_s) == frame.grid_to_true_cell(lon, lat, 3.0, 4.0)
    fast = D.true_command(cfg, p, "velocity", np.array([30.0, 40.0]), None)
    assert math.hypot(fast.vn_m_s, fast.ve_m_s) == pytest.approx(V_R, rel=1e-12)


def test_decide_is_the_composition_of_its_steps(polar):
    """decide = own_position, mate_positions, rank_boats, fresh_tracks, intercept_speed / patrol_speed,
    grid_setpoint, target_events, true_command: the same command and events, with and without a track."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, u=4.0, margins=MarginsConfig(standoff_m=12.0))
    own = _fix(frame, _water_point(region, 300.0, 15.0), 9.9, vn=1.0, ve=0.5)
    mates = {2: _fix(frame, _water_point(region, 700.0, 15.0), 9.5)}
    for tracks in ({}, {7: _track(frame, region, 600.0, 250.0, 9.8)}):
        inputs = Inputs(10.0, own, mates, tracks)
        d = decide(cfg, inputs)
        p, events = D.own_position(cfg, inputs, DecisionState())
        order, c, rank = rank_boats(region.boundary, 1, {1: p, **D.mate_positions(cfg, inputs)})
        placed = D.fresh_tracks(cfg, inputs)
        u, hold_s = (D.intercept_speed(cfg, c, rank, placed)[:2] if placed else D.patrol_speed(cfg, c, rank))
        kind, v, hold_xy, u = D.grid_setpoint(cfg, p, float(c[rank]), u, hold_s, own)
        events += D.rank_events((), order, rank) + D.target_events(None, placed[0].mmsi if placed else None)
        want = D.true_command(cfg, p, kind, v, hold_xy)
        assert (d.command.kind, d.command.vn_m_s, d.command.ve_m_s, d.command.u_m_s) == (
            want.kind, want.vn_m_s, want.ve_m_s, u)
        assert d.events == tuple(events)


def test_step_hold_point_keeps_one_target_while_the_wanted_point_stays_in_the_band(polar):
    """hold_point (DESIGN sec. 7, Rover restarts its approach to every new position target): a tracked
    hold point within hold_band_m of last step's is replaced by last step's, so a creeping target is
    sent as one position target, never further than the band from it; beyond the band, without a
    hold last step, or for the s + u tau point (which moves with the boat), the new point."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, law_params=dict(hold_band_m=1.0, tau_s=0.5))
    assert D.hold_point(cfg, 500.0, 1.5) == pytest.approx(500.75)       # s + u tau within the band
    assert D.hold_point(cfg, 500.0, 5.0) is None                         # 2.5 m away: move
    assert D.hold_point(cfg, 500.0, 0.0, 500.8, 500.3) == 500.3          # a tracked target 0.5 m on: kept
    assert D.hold_point(cfg, 500.0, 0.0, 501.5, 500.3) == 501.5          # 1.2 m on: the new point
    assert D.hold_point(cfg, 500.0, 1.5, None, 500.3) == pytest.approx(500.75)   # s + u tau: not kept
    assert D.hold_point(cfg, 500.0, 5.0, None, 500.3) is None            # no hold wanted: none kept


def test_step_a_fast_boat_is_slowed_along_s_before_it_is_given_a_position_target(polar):
    """grid_setpoint on ArduPilot (hold_with_position): a boat faster than hold_entry_speed_m_s
    that should hold gets a velocity along S in the direction it moves, at half the entry speed,
    not a position target (Rover loops round toward a point behind a fast boat); slow, it holds.
    PX4 (velocity holds) is unchanged."""
    frame, region, _ = polar
    cfg = _cfg(frame, region, margins=MarginsConfig(standoff_m=12.0),
               law_params=dict(hold_entry_speed_m_s=1.5))
    p = D.aim_point(cfg, 500.0)
    lon, lat = (float(x) for x in frame.to_lonlat(*p))
    t_grid = region.boundary.tangent_at(500.0)

    def own(speed_m_s, sign):
        vn, ve = frame.grid_to_true_cell(lon, lat, sign * speed_m_s * t_grid[0], sign * speed_m_s * t_grid[1])
        return Fix(lon, lat, float(vn), float(ve), 0.0)

    for sign in (1.0, -1.0):
        kind, v, hold, u = D.grid_setpoint(cfg, p, 500.0, 0.0, hold_s_m=500.0, own=own(6.0, sign))
        assert kind == "velocity" and hold is None
        assert u == pytest.approx(sign * 0.75)
        assert float(np.dot(v, t_grid)) == pytest.approx(sign * 0.75, abs=0.05)
    kind, _, hold, _ = D.grid_setpoint(cfg, p, 500.0, 0.0, hold_s_m=500.0, own=own(1.0, 1.0))
    assert kind == "position" and np.hypot(*(hold - D.aim_point(cfg, 500.0))) < 1e-9
    px4 = _cfg(frame, region, margins=MarginsConfig(standoff_m=12.0), hull=HullConfig(hold_with_position=False))
    kind, v, _, u = D.grid_setpoint(px4, p, 500.0, 0.0, hold_s_m=500.0, own=own(6.0, 1.0))
    assert kind == "velocity" and u == 0.0


def test_decide_holds_a_creeping_patrol_target_at_one_point(polar):
    """decide: a patrol target that creeps by 0.2 m a step is held at the first point while it stays
    within hold_band_m (state.hold_s_m), then at the new one; the command is the same hold
    point, step after step, as long as it is kept."""
    frame, region, _ = polar
    target = {"s": 500.0}
    law = dict(speeds_fn=lambda c, x: np.zeros(len(c)), patrol_fn=lambda n: np.full(n, target["s"]))
    cfg = _cfg(frame, region, law=None, law_params=dict(hold_band_m=1.0))
    cfg = dataclasses.replace(cfg, law=dataclasses.replace(cfg.law, **law))
    p = _water_point(region, 500.0, 12.0)
    holds, state = [], None
    for k in range(8):
        target["s"] = 500.0 + 0.2 * k           # the boat stays at 500: within the band until k = 5
        d = D.decide(cfg, Inputs(now_s=k * 0.1, own=_fix(frame, p, k * 0.1)), state)
        state = d.state
        assert d.command.kind == "position"
        holds.append((round(d.command.lat_deg, 9), round(d.command.lon_deg, 9), state.hold_s_m))
    assert len({h[:2] for h in holds[:5]}) == 1 and holds[4][2] == pytest.approx(500.0)
    # k = 5: the target is 1 m on, out of the tracking band: the s + u tau point (u = sqrt(2 a e))
    assert holds[5][2] == pytest.approx(500.0 + 0.5 * math.sqrt(2.0)) and holds[5][:2] != holds[0][:2]
