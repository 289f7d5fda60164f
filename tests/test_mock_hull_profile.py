"""The mock hull's speed-dependent limits (issue 18): a lateral-acceleration turn limit and acceleration
and braking linear in speed (sitl_mock.dynamics), and the team file's ``[mock.hull]`` table that gives
them (sitl_mock.teamfile), with the hull-fault rule: a mock boat worse than the guidance's envelope."""

from __future__ import annotations

import doctest
import hashlib
import math
import random

import pytest

from mav_bridge.config import load_team
from mav_bridge.errors import ConfigError
from sitl_mock import dynamics, teamfile
from sitl_mock.dynamics import BoatParams, BoatState, Command, step
from sitl_mock.teamfile import MockHull, boat_params, hull_fault_of, load_mock

from test_config import make_site
from test_hull_config import _world

REPO = __import__("pathlib").Path(__file__).resolve().parent.parent
SITL_SITE = REPO / "configs" / "sydney-heads-sitl"

#: the SITL motor boat as configs/sydney-heads-sitl's [mock.hull] gives it
SITL_HULL = BoatParams(max_speed_m_s=10.0, max_accel_m_s2=1.27, max_turn_rate_deg_s=53.0, max_brake_m_s2=1.26,
                       accel_at_top_speed_m_s2=0.96, brake_at_top_speed_m_s2=1.07, lat_accel_max_m_s2=5.1)


@pytest.mark.parametrize("module", [dynamics, teamfile])
def test_docstring_examples(module):
    res = doctest.testmod(module)
    assert res.attempted > 0 and res.failed == 0, res


# -- defaults: today's step, bit for bit -----------------------------------------------

#: sha256 of the final states of the 400 runs below, computed with sitl_mock/dynamics.py as it was
#: before the speed-dependent limits (commit a5e8ece); the new fields at their defaults must give it
GOLDEN_SHA256 = "ecdf1ad9d2f17365c2971ec20e8dbab47eb628f3f18163ad6e4cb59a9a75b7de"


def _golden_runs():
    rng = random.Random(18)
    out = []
    for i in range(400):
        p = BoatParams(max_speed_m_s=rng.uniform(1, 12), max_accel_m_s2=rng.uniform(0.2, 3),
                       max_turn_rate_deg_s=rng.uniform(5, 120), max_brake_m_s2=rng.choice([None, rng.uniform(0.2, 3)]),
                       max_reverse_speed_m_s=rng.uniform(0, 2), current_north_m_s=rng.uniform(-0.5, 0.5),
                       current_east_m_s=rng.uniform(-0.5, 0.5))
        s = BoatState.at(-33.83, 151.30, rng.uniform(-180, 180))
        s = BoatState(frame=s.frame, north_m=rng.uniform(-50, 50), east_m=rng.uniform(-50, 50),
                      heading_rad=s.heading_rad, speed_m_s=rng.uniform(-1, p.max_speed_m_s))
        kind = i % 4
        if kind == 0:
            c = Command(speed_m_s=rng.uniform(-2, 12), heading_rad=rng.uniform(-math.pi, math.pi))
        elif kind == 1:
            c = Command(speed_m_s=rng.uniform(0, 12), turn_rate_rad_s=rng.uniform(-2, 2))
        elif kind == 2:
            c = Command(speed_m_s=rng.uniform(0, 12), target_north_m=rng.uniform(-80, 80),
                        target_east_m=rng.uniform(-80, 80))
        else:
            c = Command(speed_m_s=rng.uniform(-3, 3))
        for _ in range(20):
            s = step(s, c, rng.choice([0.01, 0.05, 0.1, 0.4]), p)
        out.append(repr((s.north_m, s.east_m, s.heading_rad, s.speed_m_s, s.turn_rate_rad_s, s.t_s)))
    return out


def test_defaults_reproduce_the_previous_step_bit_for_bit():
    runs = _golden_runs()
    assert runs[0] == ("(-31.273212854156014, 42.228980193346565, 1.6489893583886994, 2.9939134966654346, "
                       "0.0, 2.4100000000000006)")
    assert hashlib.sha256("\n".join(runs).encode()).hexdigest() == GOLDEN_SHA256


# -- closed forms ----------------------------------------------------------------------

@pytest.mark.parametrize("speed_m_s", [2.0, 4.0, 6.0, 8.0, 10.0])
def test_turn_rate_at_speed_is_min_of_rate_and_lat_accel_over_v(speed_m_s):
    """A boat at constant speed told to turn 90 deg turns at min(53 deg/s, 5.1 / v): the SITL table's
    fit (53.0 50.0 43.4 35.3 29.5 deg/s measured at 2..10 m/s)."""
    p = BoatParams(max_speed_m_s=10.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=53.0, lat_accel_max_m_s2=5.1)
    s = BoatState(frame=BoatState.at(-33.83, 151.30).frame, speed_m_s=speed_m_s)
    s = step(s, Command(speed_m_s=speed_m_s, heading_rad=math.pi / 2), 0.5, p)
    want_deg_s = min(53.0, math.degrees(5.1 / speed_m_s))
    print(f"v={speed_m_s} m/s: turn {math.degrees(s.turn_rate_rad_s):.2f} deg/s (closed form {want_deg_s:.2f})")
    assert math.degrees(s.turn_rate_rad_s) == pytest.approx(want_deg_s, rel=1e-12)
    assert p.turn_rate_limit_deg_s(speed_m_s) == pytest.approx(want_deg_s, rel=1e-12)
    assert p.turn_rate_limit_deg_s(-speed_m_s) == p.turn_rate_limit_deg_s(speed_m_s)


@pytest.mark.parametrize("dt_s", [0.01, 0.05, 0.5])
def test_speed_ramp_follows_the_exponential_closed_form(dt_s):
    """a(v) = a0 + c v: from rest, v(t) = a0 (exp(c t) - 1) / c, whatever the step length."""
    a0, a1, top = 1.27, 0.96, 10.0
    c = (a1 - a0) / top
    s = BoatState(frame=BoatState.at(-33.83, 151.30).frame)
    t = 0.0
    for _ in range(int(round(8.0 / dt_s))):
        s = step(s, Command(speed_m_s=10.0, heading_rad=0.0), dt_s, SITL_HULL)
        t += dt_s
    want = a0 * math.expm1(c * t) / c
    print(f"dt={dt_s}: v(8 s) = {s.speed_m_s:.9f} m/s, closed form {want:.9f}")
    assert s.speed_m_s == pytest.approx(want, rel=1e-9)
    assert SITL_HULL.accel_at(0.0) == a0 and SITL_HULL.accel_at(10.0) == a1
    assert SITL_HULL.accel_at(5.0) == pytest.approx(0.5 * (a0 + a1)) and SITL_HULL.accel_at(-5.0) == SITL_HULL.accel_at(5.0)


def test_ramp_reaches_the_commanded_speed_at_the_closed_form_time_and_stops_there():
    a0, a1, top = 1.27, 0.96, 10.0
    c = (a1 - a0) / top
    t_reach = math.log1p(c * 6.0 / a0) / c          # time to 6 m/s from rest
    s = BoatState(frame=BoatState.at(-33.83, 151.30).frame)
    s = step(s, Command(speed_m_s=6.0, heading_rad=0.0), t_reach - 0.01, SITL_HULL)
    assert 5.9 < s.speed_m_s < 6.0
    s = step(s, Command(speed_m_s=6.0, heading_rad=0.0), 1.0, SITL_HULL)
    assert s.speed_m_s == 6.0


def test_braking_follows_its_closed_form_and_reversal_brakes_through_zero():
    """b(v) = b0 + c v: from v0, v(t) = (b(v0) exp(-c t) - b0) / c; braking to zero takes
    ln(b(v0) / b0) / c, then the boat gathers way astern at the acceleration from rest."""
    b0, b1, top = 1.26, 1.07, 10.0
    c = (b1 - b0) / top
    frame = BoatState.at(-33.83, 151.30).frame
    s = step(BoatState(frame=frame, speed_m_s=10.0), Command(speed_m_s=0.0), 3.0, SITL_HULL)
    want = ((b0 + c * 10.0) * math.exp(-c * 3.0) - b0) / c
    assert s.speed_m_s == pytest.approx(want, rel=1e-12)
    t0 = math.log((b0 + c * 10.0) / b0) / c
    s = step(BoatState(frame=frame, speed_m_s=10.0), Command(speed_m_s=-0.5, heading_rad=0.0), t0 + 0.2, SITL_HULL)
    assert s.speed_m_s == pytest.approx(-1.27 * math.expm1((0.96 - 1.27) / 10.0 * 0.2) / ((0.96 - 1.27) / 10.0),
                                        rel=1e-9)


def test_constant_profile_matches_the_old_ramp():
    """A profile equal at rest and at top speed gives the constant-limit ramp (the same numbers)."""
    frame = BoatState.at(-33.83, 151.30).frame
    flat = BoatParams(max_speed_m_s=8.0, max_accel_m_s2=0.9, max_turn_rate_deg_s=40.0, max_brake_m_s2=1.3,
                      accel_at_top_speed_m_s2=0.9)
    plain = BoatParams(max_speed_m_s=8.0, max_accel_m_s2=0.9, max_turn_rate_deg_s=40.0, max_brake_m_s2=1.3)
    for v0, goal in ((0.0, 8.0), (8.0, 0.0), (5.0, -1.0), (-1.0, 6.0), (3.0, 3.5)):
        a = step(BoatState(frame=frame, speed_m_s=v0), Command(speed_m_s=goal, heading_rad=0.0), 1.7, flat)
        b = step(BoatState(frame=frame, speed_m_s=v0), Command(speed_m_s=goal, heading_rad=0.0), 1.7, plain)
        assert a.speed_m_s == pytest.approx(b.speed_m_s, abs=1e-12), (v0, goal)


@pytest.mark.parametrize("field,value", [("lat_accel_max_m_s2", 0.0), ("lat_accel_max_m_s2", math.inf),
                                         ("accel_at_top_speed_m_s2", -1.0), ("brake_at_top_speed_m_s2", math.nan)])
def test_bad_profile_values_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        BoatParams(max_speed_m_s=5.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0, **{field: value})


# -- [mock.hull] ---------------------------------------------------------------------

HULL_TABLE = """
[mock.hull]
top_speed_m_s = 10.0
accel_m_s2 = [1.27, 0.96]
brake_m_s2 = [1.26, 1.07]
turn_rate_deg_s = 53.0
lat_accel_m_s2 = 5.1
"""


def _site(tmp_path, table=HULL_TABLE, team=""):
    d = make_site(tmp_path, team=team)
    (d / "team.toml").write_text((d / "team.toml").read_text() + table)
    return d / "team.toml"


def test_absent_table_keeps_the_team_file_hull(tmp_path):
    path = _site(tmp_path, table="")
    team = load_team(path)
    assert load_mock(team).hull is None
    params, fault = boat_params(team, "b1")
    assert params == BoatParams(max_speed_m_s=10.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0, max_brake_m_s2=1.0)
    assert fault == {}


def test_mock_hull_table_gives_the_simulated_boat_and_no_hull_fault(tmp_path):
    path = _site(tmp_path, team="accel_m_s2 = 0.95\nbrake_m_s2 = 1.05\nturn_rate_deg_s = 29.0\n")
    team = load_team(path)
    mh = load_mock(team).hull
    assert mh == MockHull(top_speed_m_s=10.0, accel_m_s2=(1.27, 0.96), brake_m_s2=(1.26, 1.07),
                          turn_rate_deg_s=53.0, lat_accel_m_s2=5.1)
    params, fault = boat_params(team, "b2", None, mh)
    assert params == SITL_HULL
    assert fault == {}          # better than the envelope (0.95, 1.05, 29 deg/s at v_r 10) at every speed
    # the world's boats get it, and results.json records its speed dependence
    boats = {b.id: b for b in _world(path).boats}
    assert boats["b1"].boat == SITL_HULL and boats["b1"].hull_fault == {}
    from sitl_mock.world import _hull_record

    rec = _hull_record(boats["b1"])
    assert rec["hull"]["lat_accel_max_m_s2"] == 5.1 and rec["hull_fault"] is False


def test_a_single_number_and_left_out_keys(tmp_path):
    path = _site(tmp_path, table="[mock.hull]\naccel_m_s2 = 1.5\n")
    team = load_team(path)
    params, fault = boat_params(team, "b1", None, load_mock(team).hull)
    assert (params.max_accel_m_s2, params.accel_at_top_speed_m_s2) == (1.5, 1.5)
    assert (params.max_speed_m_s, params.max_brake_m_s2, params.max_turn_rate_deg_s) == (10.0, 1.0, 45.0)
    assert params.lat_accel_max_m_s2 is None and fault == {}


@pytest.mark.parametrize("table,key,text", [
    ("[mock.hull]\naccel = 1.0\n", "mock.hull.accel", "unknown key"),
    ("[mock.hull]\naccel_m_s2 = [1.0, 2.0, 3.0]\n", "mock.hull.accel_m_s2", "at_rest, at_top_speed"),
    ("[mock.hull]\nbrake_m_s2 = \"fast\"\n", "mock.hull.brake_m_s2", "number"),
    ("[mock.hull]\naccel_m_s2 = [1.0, -0.5]\n", "mock.hull.accel_m_s2", "> 0"),
    ("[mock.hull]\nturn_rate_deg_s = 0.0\n", "mock.hull.turn_rate_deg_s", "> 0"),
    ("[mock.hull]\nlat_accel_m_s2 = 500.0\n", "mock.hull.lat_accel_m_s2", "50"),
    ("[mock.hull]\ntop_speed_m_s = -1.0\n", "mock.hull.top_speed_m_s", "> 0"),
    ("[mock]\nhull = 3\n", "mock.hull", "table"),
])
def test_mock_hull_errors_are_one_line_naming_file_and_key(tmp_path, table, key, text):
    path = _site(tmp_path, table=table)
    with pytest.raises(ConfigError) as e:
        load_mock(load_team(path))
    msg = str(e.value)
    print(msg)
    assert "\n" not in msg and str(path) in msg and key in msg and text in msg


def test_a_worse_mock_hull_is_a_hull_fault_at_the_speed_it_is_worse(tmp_path):
    """lat_accel 2.0 at v_r = 10 m/s turns at 11.5 deg/s < 45: a fault, though 53 deg/s at rest;
    acceleration that falls to 0.5 at top speed is worse than 1.0 at v_r."""
    path = _site(tmp_path, table="[mock.hull]\nturn_rate_deg_s = 53.0\nlat_accel_m_s2 = 2.0\n"
                                 "accel_m_s2 = [1.5, 0.5]\n")
    team = load_team(path)
    _, fault = boat_params(team, "b1", None, load_mock(team).hull)
    assert set(fault) == {"max_turn_rate_deg_s", "max_accel_m_s2"}
    assert fault["max_turn_rate_deg_s"]["team_file"] == 45.0
    assert fault["max_turn_rate_deg_s"]["mock"] == pytest.approx(math.degrees(2.0 / 10.0))
    assert fault["max_accel_m_s2"] == {"team_file": 1.0, "mock": 0.5}


def test_faults_file_keys_over_the_mock_hull(tmp_path):
    """A faults-file acceleration replaces [mock.hull]'s profile (the same at every speed) and is a
    fault when worse; one better than the envelope is none."""
    # an envelope the SITL hull meets (it turns at 29.2 deg/s at v_r = 10, accelerates at 0.96 there)
    path = _site(tmp_path, team="accel_m_s2 = 0.95\nbrake_m_s2 = 1.05\nturn_rate_deg_s = 29.0\n")
    team = load_team(path)
    mh = load_mock(team).hull
    assert boat_params(team, "b1", None, mh)[1] == {}
    params, fault = boat_params(team, "b1", {"max_accel_m_s2": 0.5}, mh)
    assert (params.max_accel_m_s2, params.accel_at_top_speed_m_s2) == (0.5, None)
    assert (params.max_brake_m_s2, params.brake_at_top_speed_m_s2) == (1.26, 1.07)   # its own brake stands
    assert fault == {"max_accel_m_s2": {"team_file": 0.95, "mock": 0.5}}
    params, fault = boat_params(team, "b1", {"max_turn_rate_deg_s": 90.0, "max_accel_m_s2": 2.0})
    assert fault == {} and params.max_turn_rate_deg_s == 90.0
    # against the default envelope (1 m/s^2, 45 deg/s) the same [mock.hull] is worse at v_r = 10 m/s:
    # it accelerates at 0.96 and turns at 29.2 deg/s there
    (tmp_path / "other").mkdir()
    _, fault = boat_params(load_team(_site(tmp_path / "other")), "b1", None, mh)
    assert set(fault) == {"max_accel_m_s2", "max_turn_rate_deg_s"}
    assert fault["max_accel_m_s2"]["mock"] == pytest.approx(0.96)


def test_hull_fault_of_is_the_worst_over_zero_to_v_r():
    env = {"max_speed_m_s": 8.0, "max_accel_m_s2": 1.0, "max_brake_m_s2": 1.0, "max_turn_rate_deg_s": 40.0}
    ok = BoatParams(max_speed_m_s=8.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=40.0)
    assert hull_fault_of(ok, env) == {}
    slow = BoatParams(max_speed_m_s=7.5, max_accel_m_s2=1.0, max_turn_rate_deg_s=40.0)
    assert hull_fault_of(slow, env) == {"max_speed_m_s": {"team_file": 8.0, "mock": 7.5}}
    # accel rising with speed: worst at rest
    rising = BoatParams(max_speed_m_s=10.0, max_accel_m_s2=0.8, max_turn_rate_deg_s=40.0, max_brake_m_s2=1.0,
                        accel_at_top_speed_m_s2=2.0)
    assert hull_fault_of(rising, env) == {"max_accel_m_s2": {"team_file": 1.0, "mock": 0.8}}
    # the lateral limit binds only above lat / omega: 5.6 / 8 m/s = 40.1 deg/s, no fault
    turn = BoatParams(max_speed_m_s=10.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=60.0, lat_accel_max_m_s2=5.6)
    assert hull_fault_of(turn, env) == {}


def test_shipped_sitl_site_copies_the_measured_hull_without_a_hull_fault():
    team = load_team(SITL_SITE / "team.toml")
    mh = load_mock(team).hull
    assert mh == MockHull(top_speed_m_s=10.0, accel_m_s2=(1.27, 0.96), brake_m_s2=(1.26, 1.07),
                          turn_rate_deg_s=53.0, lat_accel_m_s2=5.1)
    for b in team.boats:
        params, fault = boat_params(team, b.id, None, mh)
        assert params == SITL_HULL and fault == {}, b.id
    # the measured turn-rate column within 15 % (the 1st-order fit of the table)
    for v, measured in zip((2.0, 4.0, 6.0, 8.0, 10.0), (53.0, 50.0, 43.4, 35.3, 29.5)):
        assert SITL_HULL.turn_rate_limit_deg_s(v) == pytest.approx(measured, rel=0.15), v
