"""Scenario TOML with hull and threat limits (issue 15): [team] accel_m_s2, brake_m_s2, turn_rate_deg_s,
latency_s and [intruder] lat_accel_m_s2, accel_m_s2 build guidance.hull values; absent, the scenario is
kinematic and every number is what it was."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from guidance.hull import Hull, Threat
from lab.cli import main
from lab.scenario import load_scenario
from mav_bridge.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "configs" / "scenarios" / "straight.toml"


def _with(tmp_path, team="", intruder="", name="s.toml"):
    text = STRAIGHT.read_text().replace("v_r = 3.0\n", "v_r = 3.0\n" + team).replace(
        'attacker = "greedy"\n', 'attacker = "greedy"\n' + intruder)
    p = tmp_path / name
    p.write_text(text)
    return p


def test_absent_keys_are_kinematic_and_today_s_numbers(capsys):
    sc = load_scenario(STRAIGHT)
    assert sc.hull is None and sc.threat is None and sc.dynamics() == {}
    # the numbers of the simulator before the hull existed (commit 1fc0c91), to the last digit
    assert main(["simulate", str(STRAIGHT), "--attacker", "slide", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["miss_m"] == 2.8682845774325756 and out["t_cross_s"] == 23.812821820969198
    assert out["certificate_m"] == 2.8571428571428568 and out["bound_m"] == 31.428571428571427


def test_keys_build_the_hull_and_the_threat(tmp_path):
    sc = load_scenario(_with(tmp_path, team="accel_m_s2 = 0.5\nturn_rate_deg_s = 30.0\nlatency_s = 0.2\n",
                             intruder="lat_accel_m_s2 = 4.0\naccel_m_s2 = 2.0\n"))
    assert sc.hull == Hull(accel_m_s2=0.5, brake_m_s2=0.5, turn_rate_deg_s=30.0, latency_s=0.2)
    assert sc.threat == Threat(4.2, lat_accel_m_s2=4.0, accel_m_s2=2.0)
    assert set(sc.dynamics()) == {"hull", "threat"}
    only = load_scenario(_with(tmp_path, team="accel_m_s2 = 1.0\nbrake_m_s2 = 3.0\n", name="b.toml"))
    assert only.hull == Hull(accel_m_s2=1.0, brake_m_s2=3.0) and only.threat is None
    assert set(only.dynamics()) == {"hull"}
    # overriding the law or the attacker keeps the limits
    assert sc.with_overrides(law="paper").hull == sc.hull


@pytest.mark.parametrize("team, intruder, key, words", [
    ("accel_m_s2 = 0\n", "", "team.accel_m_s2", "must be > 0"),
    ("accel_m_s2 = 80\n", "", "team.accel_m_s2", "must be <= 50"),
    ("brake_m_s2 = -1\n", "", "team.brake_m_s2", "must be > 0"),
    ("turn_rate_deg_s = 0\n", "", "team.turn_rate_deg_s", "must be > 0"),
    ("latency_s = 5.0\n", "", "team.latency_s", "must be < 5"),
    ("latency_s = -0.5\n", "", "team.latency_s", "must be >= 0"),
    ('accel_m_s2 = "x"\n', "", "team.accel_m_s2", "finite number"),
    ("", "lat_accel_m_s2 = 0\n", "intruder.lat_accel_m_s2", "must be > 0"),
    ("", "accel_m_s2 = inf\n", "intruder.accel_m_s2", "finite number"),
    ("", "lat_acel_m_s2 = 4\n", "intruder.lat_acel_m_s2", "did you mean 'lat_accel_m_s2'"),
])
def test_bad_values_name_file_key_value(tmp_path, team, intruder, key, words):
    with pytest.raises(ConfigError, match=words) as e:
        load_scenario(_with(tmp_path, team=team, intruder=intruder))
    assert e.value.key == key and e.value.file.endswith("s.toml")


def test_bad_value_exits_2_from_the_cli(tmp_path, capsys):
    p = _with(tmp_path, team="accel_m_s2 = -2.0\n")
    assert main(["check", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "team.accel_m_s2" in err and "-2.0" in err and "s.toml" in err


def test_a_hull_reaches_the_simulator(tmp_path, capsys):
    """The same scenario with a 0.5 m/s^2 hull and a turn-limited intruder: the simulator moves the
    boats through the hull (a different run) and states the dynamic certificate for it."""
    p = _with(tmp_path, team="accel_m_s2 = 0.5\n", intruder="lat_accel_m_s2 = 4.0\n")
    assert main(["simulate", str(p), "--attacker", "slide", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["miss_m"] != 2.8682845774325756
    assert out["certificate_m"] == pytest.approx(2.8571428571428568)
    assert out["certificate_dynamic_m"] > out["certificate_m"]


def test_check_json_adds_the_dynamic_certificate(tmp_path, capsys):
    assert main(["check", str(STRAIGHT), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    # kinematic scenario: the dynamic certificate is today's, at the full gain k
    assert rep["certificate_dynamic_m"] == rep["certificate_kinematic_m"] == rep["certified_eps_m"]
    assert rep["gain"] == pytest.approx(3.0 / 4.2) and rep["hull"] is None and rep["threat"] is None
    assert rep["team_size"]["certified_dynamic"] == rep["team_size"]["certified"]
    p = _with(tmp_path, team="accel_m_s2 = 0.5\n")
    assert main(["check", str(p)]) == 0
    text = capsys.readouterr().out
    assert "(dynamic certificate, gain k' = " in text and "hull accel_m_s2 0.5" in text
    assert "kinematic eps* = 2.857 m" in text
