"""`usv-intercept check` / `simulate` on scenario files, through the real dispatcher."""

import json
import math
import pathlib

import pytest

from lab.cli import main

ROOT = pathlib.Path(__file__).resolve().parent.parent
SCEN = ROOT / "configs" / "scenarios"

GOOD = """
[geometry]
boundary = [[0, 0], [100, 0]]
region = [[0, 0], [100, 0], [100, 80], [0, 80]]
[team]
n = 5
v_r = 3.0
[intruder]
v_i = 4.2
start = [50, 50]
attacker = "greedy"
[run]
law = "paper"
eps = 0.0
dt = 0.05
t_max = 200
seed = 1
"""


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_counterexample_through_the_cli(capsys):
    """DESIGN sec. 3: W(t0) ~ -0.51 m, the paper's condition holds, and law paper loses to slide by ~14.3 m."""
    path = str(SCEN / "counterexample.toml")
    code, out, _ = _run(capsys, "check", path, "--json")
    assert code == 0
    rep = json.loads(out)
    assert rep["margin_m"] == pytest.approx(-0.51, abs=0.005)
    assert rep["paper_condition_holds"] is True
    assert rep["certified_eps_m"] == pytest.approx(14.2857, abs=1e-3)
    code, out, _ = _run(capsys, "simulate", path, "--law", "paper", "--attacker", "slide", "--json")
    assert code == 0
    res = json.loads(out)
    assert res["law"] == "paper" and res["attacker"] == "slide"
    assert res["outcome"] == "escaped"
    assert res["miss_m"] == pytest.approx(14.3, abs=0.1)
    assert res["margin_t0_m"] == pytest.approx(-0.51, abs=0.005)


def test_check_json_keys_and_plain_text_wording(capsys):
    path = str(SCEN / "straight.toml")
    code, out, _ = _run(capsys, "check", path, "--json")
    rep = json.loads(out)
    assert set(rep) == {"margin_m", "worst_s_m", "paper_condition_holds", "certified_eps_m", "static_eps_m",
                        "team_size", "certificate_dynamic_m", "certificate_kinematic_m", "gain", "hull", "threat",
                        "detection_range_m", "patrol_guarantee_m", "patrol_gain"}
    assert rep["patrol_guarantee_m"] is None               # no [intruder] detection_range_m
    assert set(rep["team_size"]) == {"static", "paper_claim", "certified", "certified_dynamic"}
    assert rep["static_eps_m"] == pytest.approx(10.0)
    assert rep["team_size"]["static"] == 17                # ceil(100 / (2 * 3))
    assert rep["team_size"]["certified"] == 5              # eps* = 2.857 <= 3 < 3.571 (n = 4)
    code, text, _ = _run(capsys, "check", path)
    assert code == 0
    low = text.lower()
    assert "does not guarantee" in low and "necessary" in low
    assert "claim, not a guarantee" in low
    assert "paper law:      none" in low


def test_check_says_when_the_paper_condition_fails(tmp_path, capsys):
    p = tmp_path / "near.toml"
    p.write_text(GOOD.replace("start = [50, 50]", "start = [20, 1]"))
    code, text, _ = _run(capsys, "check", str(p))
    assert code == 0
    assert "FAILS" in text and "ANY law" in text


def test_simulate_json_keys_single_and_seeds(capsys):
    path = str(SCEN / "straight.toml")
    code, out, _ = _run(capsys, "simulate", path, "--json")
    res = json.loads(out)
    for key in ("outcome", "miss_m", "t_cross_s", "s_cross_m", "margin_t0_m", "certificate_m", "law", "attacker"):
        assert key in res
    code, out, _ = _run(capsys, "simulate", path, "--json", "--seeds", "12", "--attacker", "slide", "--law", "paper")
    res = json.loads(out)
    for key in ("outcome", "miss_m", "t_cross_s", "s_cross_m", "margin_t0_m", "certificate_m", "law", "attacker",
                "worst_miss_m", "mean_miss_m", "intercept_rate", "seeds"):
        assert key in res
    assert len(res["seeds"]) == 12 and [r["seed"] for r in res["seeds"]] == list(range(1, 13))
    misses = [r["miss_m"] for r in res["seeds"]]
    assert res["worst_miss_m"] == max(misses) == res["miss_m"]
    assert res["mean_miss_m"] == pytest.approx(sum(misses) / 12)
    assert res["intercept_rate"] == sum(r["outcome"] == "intercepted" for r in res["seeds"]) / 12
    assert res["law"] == "paper" and res["attacker"] == "slide"


def test_simulate_plot_writes_a_png(tmp_path, capsys):
    out = tmp_path / "fig.png"
    code, text, _ = _run(capsys, "simulate", str(SCEN / "paper-single.toml"), "--plot", str(out))
    assert code == 0 and "outcome" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


BAD = [
    ("missing key", lambda s: s.replace("v_r = 3.0\n", ""), "team.v_r", "missing"),
    ("wrong type", lambda s: s.replace("n = 5", 'n = "five"'), "team.n", "'five'"),
    ("S not on R", lambda s: s.replace("boundary = [[0, 0], [100, 0]]", "boundary = [[0, 5], [100, 5]]"),
     "geometry.boundary", "leaves R's boundary"),
    ("intruder outside R", lambda s: s.replace("start = [50, 50]", "start = [50, 500]"), "intruder.start", "500"),
    ("speed <= 0", lambda s: s.replace("v_i = 4.2", "v_i = 0"), "intruder.v_i", "0.0"),
    ("negative speed", lambda s: s.replace("v_r = 3.0", "v_r = -3.0"), "team.v_r", "-3.0"),
    ("unknown law", lambda s: s.replace('law = "paper"', 'law = "papr"'), "run.law", "'papr'"),
    ("unknown attacker", lambda s: s.replace('attacker = "greedy"', 'attacker = "sneaky"'),
     "intruder.attacker", "'sneaky'"),
    ("unknown key", lambda s: s.replace("seed = 1", "sead = 1"), "run.sead", "did you mean 'seed'"),
    ("bad TOML", lambda s: s + "\n[run\n", "", "invalid TOML"),
    ("waypoints missing", lambda s: s.replace('attacker = "greedy"', 'attacker = "waypoints"'),
     "intruder.waypoints", "missing"),
    ("bad attacker parameter", lambda s: s.replace('attacker = "greedy"', 'attacker = "slide"\nstandoff_m = -1'),
     "intruder.standoff_m", "-1"),
]


@pytest.mark.parametrize("what,edit,key,value", BAD, ids=[b[0] for b in BAD])
@pytest.mark.parametrize("command", ["check", "simulate"])
def test_bad_scenario_is_one_line_exit_2(tmp_path, capsys, what, edit, key, value, command):
    p = tmp_path / "bad.toml"
    p.write_text(edit(GOOD))
    code, out, err = _run(capsys, command, str(p))
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert str(p) in lines[0] and key in lines[0] and value in lines[0]


def test_missing_file_and_bad_seeds(tmp_path, capsys):
    code, _, err = _run(capsys, "check", str(tmp_path / "nope.toml"))
    assert code == 2 and "does not exist" in err
    p = tmp_path / "ok.toml"
    p.write_text(GOOD)
    code, _, err = _run(capsys, "simulate", str(p), "--seeds", "0")
    assert code == 2 and "--seeds" in err


def test_site_scenario_in_lon_lat(tmp_path, capsys):
    """[geometry] site = a site folder; the intruder start in lon_deg / lat_deg."""
    site = ROOT / "configs" / "sydney-heads"
    from mav_bridge.config import load_site
    s = load_site(site)
    # a point of the water a quarter of the way in from the middle of S
    mid = s.boundary.point_at(0.5 * s.length_m)
    cx, cy = s.region.polygon.centroid.coords[0]
    x, y = mid[0] + 0.25 * (cx - mid[0]), mid[1] + 0.25 * (cy - mid[1])
    lon, lat = (float(v) for v in s.to_lonlat(x, y))
    p = tmp_path / "site.toml"
    p.write_text(f"""
[geometry]
site = "{site}"
[team]
n = 5
v_r = 10.0
[intruder]
v_i = 15.0
lon_deg = {lon!r}
lat_deg = {lat!r}
attacker = "greedy"
[run]
law = "certified"
eps = 20.0
dt = 0.5
t_max = 600
""")
    code, out, err = _run(capsys, "check", str(p), "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert math.isfinite(rep["margin_m"])
    assert rep["static_eps_m"] == pytest.approx(s.length_m / 10)
    bad = p.read_text().replace(f"lat_deg = {lat!r}", f"lat_deg = {lon!r}")
    p.write_text(bad)
    code, _, err = _run(capsys, "check", str(p))
    assert code == 2 and "intruder.lat_deg" in err
