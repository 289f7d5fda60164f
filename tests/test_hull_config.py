"""The hull envelope and the threat model in the team file (issue 15): defaults in one place,
validated keys, per-boat overrides, the worst boat's hull for the team, and the threat limits."""

from __future__ import annotations

import math

import pytest

from guidance.hull import Hull, Threat
from lab.cli import main
from mav_bridge.config import boat_hull, load_team, team_hull, team_threat
from mav_bridge.config.hull import DEFAULT_ACCEL_M_S2, DEFAULT_LATENCY_S, DEFAULT_TURN_RATE_DEG_S
from mav_bridge.config.team import effective_standoff_m
from mav_bridge.errors import ConfigError

from test_config import make_site


def test_defaults_are_today_s_hull_and_a_kinematic_threat(tmp_path):
    cfg = load_team(make_site(tmp_path) / "team.toml")
    assert (DEFAULT_ACCEL_M_S2, DEFAULT_TURN_RATE_DEG_S, DEFAULT_LATENCY_S) == (1.0, 45.0, 0.3)
    want = Hull(accel_m_s2=1.0, brake_m_s2=1.0, turn_rate_deg_s=45.0, latency_s=0.3)
    assert boat_hull(cfg, "b1") == want and boat_hull(cfg, "b2") == want and team_hull(cfg) == want
    th = team_threat(cfg)
    assert th == Threat(15.0) and th.kinematic
    # the default standoff is still one turn radius at 45 deg/s
    assert effective_standoff_m(cfg.team) == pytest.approx(10.0 / math.radians(45.0))


def test_team_keys_and_threat_limits(tmp_path):
    team = "accel_m_s2 = 0.5\nbrake_m_s2 = 2.0\nturn_rate_deg_s = 30.0\nlatency_s = 0.1\n"
    d = make_site(tmp_path, team=team)
    text = (d / "team.toml").read_text().replace("eps_m = 20.0\n", "eps_m = 20.0\nlat_accel_m_s2 = 4.0\n"
                                                                   "accel_m_s2 = 2.5\n")
    (d / "team.toml").write_text(text)
    cfg = load_team(d / "team.toml")
    assert team_hull(cfg) == Hull(0.5, 2.0, 30.0, 0.1)
    assert team_threat(cfg) == Threat(15.0, lat_accel_m_s2=4.0, accel_m_s2=2.5)
    # the standoff follows the team's turn rate: one turn radius v_r / omega
    assert effective_standoff_m(cfg.team) == pytest.approx(10.0 / math.radians(30.0))


def test_brake_defaults_to_accel(tmp_path):
    cfg = load_team(make_site(tmp_path, team="accel_m_s2 = 0.7\n") / "team.toml")
    assert team_hull(cfg).brake_m_s2 == 0.7


def test_per_boat_override_and_the_worst_boat_for_the_team(tmp_path):
    # b1 accelerates slower and turns faster; b2 has more latency: the team meets the worst of each
    d = make_site(tmp_path, team="brake_m_s2 = 1.5\n",
                  boat="accel_m_s2 = 0.6\nturn_rate_deg_s = 90.0\n",
                  extra="latency_s = 0.8\nturn_rate_deg_s = 20.0\n")
    cfg = load_team(d / "team.toml")
    assert boat_hull(cfg, "b1") == Hull(0.6, 1.5, 90.0, 0.3)     # the team's explicit brake stands
    assert boat_hull(cfg, "b2") == Hull(1.0, 1.5, 20.0, 0.8)
    assert team_hull(cfg) == Hull(0.6, 1.5, 20.0, 0.8)
    with pytest.raises(ConfigError, match="no boat with this id"):
        boat_hull(cfg, "b9")


def test_a_boat_s_accel_sets_its_brake_when_nobody_names_one(tmp_path):
    cfg = load_team(make_site(tmp_path, boat="accel_m_s2 = 0.4\n") / "team.toml")
    assert boat_hull(cfg, "b1").brake_m_s2 == 0.4 and boat_hull(cfg, "b2").brake_m_s2 == 1.0


@pytest.mark.parametrize("where, text, key, words", [
    ("team", "accel_m_s2 = 0", "team.accel_m_s2", "must be > 0"),
    ("team", "accel_m_s2 = -1.0", "team.accel_m_s2", "must be > 0"),
    ("team", "accel_m_s2 = 900", "team.accel_m_s2", "must be <= 50"),
    ("team", "accel_m_s2 = nan", "team.accel_m_s2", "finite"),
    ("team", "accel_m_s2 = inf", "team.accel_m_s2", "finite"),
    ("team", 'accel_m_s2 = "fast"', "team.accel_m_s2", "must be a number"),
    ("team", "brake_m_s2 = 0", "team.brake_m_s2", "must be > 0"),
    ("team", "turn_rate_deg_s = 0", "team.turn_rate_deg_s", "must be > 0"),
    ("team", "turn_rate_deg_s = 1000", "team.turn_rate_deg_s", "must be <= 720"),
    ("team", "latency_s = -0.1", "team.latency_s", "must be >= 0"),
    ("team", "latency_s = 5", "team.latency_s", "must be < 5"),
    ("team", "accel_ms2 = 1", "team.accel_ms2", "did you mean 'accel_m_s2'"),
    ("boat", "accel_m_s2 = 0", "boat[0] (id 'b1').accel_m_s2", "must be > 0"),
    ("boat", "latency_s = 300", "boat[0] (id 'b1').latency_s", "must be < 5"),
    ("boat", "turn_rate_deg_s = -45", "boat[0] (id 'b1').turn_rate_deg_s", "must be > 0"),
    ("threat", "lat_accel_m_s2 = 0", "threat.lat_accel_m_s2", "must be > 0"),
    ("threat", "accel_m_s2 = -2", "threat.accel_m_s2", "must be > 0"),
    ("threat", "lat_accel_m_s2 = 1e9", "threat.lat_accel_m_s2", "must be <= 50"),
])
def test_bad_values_one_line_naming_file_key_value(tmp_path, where, text, key, words):
    if where == "threat":
        d = make_site(tmp_path)
        (d / "team.toml").write_text((d / "team.toml").read_text().replace("eps_m = 20.0\n", f"eps_m = 20.0\n{text}\n"))
    else:
        d = make_site(tmp_path, **{where: text + "\n"})
    with pytest.raises(ConfigError, match=words) as e:
        load_team(d / "team.toml")
    assert e.value.key == key and e.value.file.endswith("team.toml")
    assert "\n" not in str(e.value)


def test_bad_hull_exits_2_from_the_cli(tmp_path, capsys):
    d = make_site(tmp_path, team="latency_s = 7.5\n")
    assert main(["site", "show", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "team.toml" in err and "team.latency_s" in err and "7.5" in err


# -- the mock's hull from the team file -------------------------------------------------

def _world(team_path, faults_text=None, tmp_path=None):
    import argparse

    from sitl_mock.cli import add_arguments, build_world_config, load_faults

    parser = argparse.ArgumentParser()
    add_arguments(parser, "mock")
    argv = [str(team_path)]
    faults = {}
    if faults_text is not None:
        fp = tmp_path / "faults.toml"
        fp.write_text(faults_text)
        argv += ["--faults", str(fp)]
        faults = load_faults(fp)
    return build_world_config(load_team(team_path), parser.parse_args(argv), faults)


def test_rig_hull_is_the_team_file_default():
    from sitl_mock.autopilot import RIG_BOAT

    assert (RIG_BOAT.max_accel_m_s2, RIG_BOAT.max_brake_m_s2, RIG_BOAT.max_turn_rate_deg_s) == (
        DEFAULT_ACCEL_M_S2, DEFAULT_ACCEL_M_S2, DEFAULT_TURN_RATE_DEG_S)


def test_mock_boats_get_their_team_file_hull(tmp_path):
    d = make_site(tmp_path, team="accel_m_s2 = 0.8\nbrake_m_s2 = 2.0\n", boat="turn_rate_deg_s = 30.0\n")
    boats = {b.id: b for b in _world(d / "team.toml").boats}
    b1, b2 = boats["b1"].boat, boats["b2"].boat
    assert (b1.max_speed_m_s, b1.max_accel_m_s2, b1.max_brake_m_s2, b1.max_turn_rate_deg_s) == (10.0, 0.8, 2.0, 30.0)
    assert (b2.max_accel_m_s2, b2.max_brake_m_s2, b2.max_turn_rate_deg_s) == (0.8, 2.0, 45.0)
    assert boats["b1"].hull_fault == {} and boats["b2"].hull_fault == {}


def test_faults_file_hull_is_a_flagged_fault(tmp_path):
    d = make_site(tmp_path)
    text = "[boat]\ncurrent_north_m_s = 0.1\n[boats.b2]\nmax_accel_m_s2 = 0.5\nmax_turn_rate_deg_s = 20.0\n"
    boats = {b.id: b for b in _world(d / "team.toml", text, tmp_path).boats}
    assert boats["b1"].hull_fault == {}                  # a current is not the hull
    assert boats["b1"].boat.current_north_m_s == 0.1
    b2 = boats["b2"]
    assert (b2.boat.max_accel_m_s2, b2.boat.max_brake_m_s2, b2.boat.max_turn_rate_deg_s) == (0.5, 0.5, 20.0)
    assert b2.hull_fault == {"max_accel_m_s2": {"team_file": 1.0, "mock": 0.5},
                             "max_brake_m_s2": {"team_file": 1.0, "mock": 0.5},
                             "max_turn_rate_deg_s": {"team_file": 45.0, "mock": 20.0}}
    # the world's results say so, per boat
    from sitl_mock.world import _hull_record

    rec = _hull_record(b2)
    assert rec["hull_fault"] is True and rec["hull"]["max_accel_m_s2"] == 0.5
    assert rec["hull_fault_keys"]["max_turn_rate_deg_s"] == {"team_file": 45.0, "mock": 20.0}
    assert _hull_record(boats["b1"])["hull_fault"] is False


def test_mock_brake_limit_apart_from_acceleration():
    """A hull that brakes at 3 m/s^2 and accelerates at 1: 6 -> 0 m/s in 2 s, 0 -> 3 m/s in 3 s, and a
    reversal of the commanded speed brakes through zero first."""
    from sitl_mock.dynamics import BoatParams, BoatState, Command, step

    p = BoatParams(max_speed_m_s=10.0, max_accel_m_s2=1.0, max_brake_m_s2=3.0, max_turn_rate_deg_s=45.0,
                   max_reverse_speed_m_s=5.0)
    s = BoatState.at(-33.83, 151.30)
    s = s.__class__(frame=s.frame, north_m=s.north_m, east_m=s.east_m, speed_m_s=6.0)
    speeds = []
    for _ in range(40):
        s = step(s, Command(speed_m_s=0.0, heading_rad=0.0), 0.05, p)
        speeds.append(s.speed_m_s)
    assert speeds[19] == pytest.approx(3.0) and speeds[39] == pytest.approx(0.0)
    for _ in range(60):
        s = step(s, Command(speed_m_s=3.0, heading_rad=0.0), 0.05, p)
    assert s.speed_m_s == pytest.approx(3.0)
    s = step(s, Command(speed_m_s=2.0, heading_rad=0.0), 0.05, p)
    assert s.speed_m_s == pytest.approx(2.85)            # slowing: at the brake limit
    # reversal 2.85 -> -2: 0.95 s of braking, then 1 m/s^2 the other way; each 0.05 s step within the limits
    prev = s.speed_m_s
    for _ in range(40):
        s = step(s, Command(speed_m_s=-2.0, heading_rad=0.0), 0.05, p)
        d = s.speed_m_s - prev
        assert -3.0 * 0.05 - 1e-9 <= d <= 1e-9
        prev = s.speed_m_s
    assert s.speed_m_s == pytest.approx(-(2.0 - 0.95) * 1.0, abs=1e-9)


def test_team_size_dynamic_is_guidance_s_team_size():
    """The bisection in mav_bridge.config finds the number guidance's scan finds (demo test site)."""
    from pathlib import Path

    from guidance.certified import team_size_certified_dynamic
    from mav_bridge.config import team_certificate, team_size_dynamic

    cfg = load_team(Path(__file__).resolve().parent / "data" / "demo-site" / "team.toml")
    n = team_size_dynamic(cfg)
    assert n == team_size_certified_dynamic(cfg.site.region, cfg.threat.eps_m, cfg.team.v_r_m_s,
                                            cfg.threat.v_i_m_s, team_hull(cfg), team_threat(cfg))
    assert team_certificate(cfg, n).value_m <= cfg.threat.eps_m < team_certificate(cfg, n - 1).value_m
