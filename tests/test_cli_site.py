"""`usv-intercept site show`: every broken site is refused with exit 2 and one line naming
its defect; the good sites print their numbers, JSON and a map.

The broken sites live in tests/data/bad_sites/ (regenerate with its _make.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lab.cli import main

ROOT = Path(__file__).resolve().parents[1]
BAD = ROOT / "tests" / "data" / "bad_sites"

#: folder -> phrases the one-line message must contain (the defect, the key or feature, the value)
DEFECTS = {
    "missing_geojson": ["site.geojson", "does not exist"],
    "invalid_json": ["site.geojson", "invalid JSON", "line 11, column 27"],
    "invalid_toml": ["team.toml", "invalid TOML", "line 7, column 13"],
    "water_multipolygon": ["role 'water'", "must be one Polygon", "'MultiPolygon'"],
    "guarded_not_linestring": ["role 'guarded'", "must be one LineString", "'Polygon'"],
    "missing_guarded": ["no feature with role 'guarded'"],
    "unknown_role": ["feature 1.properties.role", "did you mean 'guarded'", "'gaurded'"],
    "latitude_out_of_range": ["latitude 151.2936 is out of range", "looks like [lat, lon]"],
    "guarded_swapped": ["role 'guarded'", "km from the water polygon", "longitude and latitude swapped"],
    "open_ring": ["exterior ring", "the ring is open", "(lon 151.326200, lat -33.813000)"],
    "self_intersecting_ring": ["role 'water'", "a ring crosses itself near (lon 151.29"],
    "guarded_off_boundary": ["role 'guarded'", "not on the water polygon's boundary", "m off at (lon 151.29",
                             "tolerance 0.5 m"],
    "guarded_too_short": ["team.min_spacing_m", "too short", "5 boats x min_spacing_m 400 m", "L = 1866.7 m"],
    "keep_out_cuts_guarded": ["role 'keep_out'", "cuts the guarded line", "m of S lie inside it"],
    "duplicate_boat_id": ["boat[1] (id 'b1').id", "duplicate boat id", "'b1'"],
    "duplicate_sysid": ["boat[1] (id 'b2').sysid", "duplicate MAVLink system id", "(got 1)"],
    "speed_zero": ["team.v_r_m_s", "must be > 0", "(got 0.0)"],
    "intruder_speed_negative": ["threat.v_i_m_s", "must be > 0", "(got -15.0)"],
    "eps_zero": ["threat.eps_m", "must be > 0", "(got 0.0)"],
    "unknown_key": ["team.v_r_ms", "unknown key", "did you mean 'v_r_m_s'"],
    "paper_law_nonconvex": ["team.law", "convex", "non-convex", 'law = "certified"', "allow_nonconvex"],
    "bad_connection": ["boat[2] (id 'b3').autopilot", "MAVSDK's URL form", "'udpin://0.0.0.0:14563'"],
    "missing_signing_key": ["keys/b1.key", "signing key file does not exist"],
    "intruder_on_land": ["mock.intruder_start", "not in the water", "[151.27, -33.83]"],
    "geographic_crs": ["frame.crs", "not a projected CRS", "'EPSG:4326'"],
}


def test_every_bad_site_has_a_test():
    folders = {p.name for p in BAD.iterdir() if p.is_dir()}
    assert folders == set(DEFECTS)


@pytest.mark.parametrize("name", sorted(DEFECTS))
def test_bad_site_rejected(name, capsys):
    code = main(["site", "show", str(BAD / name)])
    out, err = capsys.readouterr()
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("usv-intercept site: error: ")
    for phrase in DEFECTS[name]:
        assert phrase in lines[0], f"{name}: {phrase!r} not in {lines[0]!r}"


def test_show_sydney_text(capsys):
    assert main(["site", "show", str(ROOT / "configs" / "sydney-heads")]) == 0
    out = capsys.readouterr().out
    assert "L = 1866.7 m (geodesic 1866.7 m)" in out
    assert "convex" in out and "non-convex" not in out
    assert "azimuthal equidistant" in out
    assert "eps* = 62.22 m" in out                   # (1 - 10/15) * 1866.7 / (2 * 5)
    # issue 15: the dynamic certificate for the team file's hulls first, the kinematic one beside it,
    # and the team sized from the dynamic one
    from mav_bridge.config import load_team, team_certificate, team_size_dynamic

    cfg = load_team(ROOT / "configs" / "sydney-heads")
    d = team_certificate(cfg)
    assert f"miss <= {d.value_m:.2f} m with these hulls (dynamic certificate, gain k' = {d.gain:.3f}" in out
    assert "accel 1 m/s^2, brake 1 m/s^2, turn 45 deg/s, latency 0.3 s; intruder: kinematic" in out
    assert "static barrier 47" in out
    assert f"certified {team_size_dynamic(cfg)} with these hulls (kinematic 16)" in out


def test_show_json_harbour(capsys):
    assert main(["site", "show", str(ROOT / "configs" / "harbour-breakwater"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["convex"] is False
    assert s["keep_out_areas"] == 1 and s["water_holes"] == 1
    assert s["length_m"] == pytest.approx(s["geodesic_length_m"], rel=1e-3)
    t = s["team"]
    assert t["n"] == 3 and t["law"] == "certified"
    k = 8.0 / 12.0
    assert t["certificate_m"] == pytest.approx((1 - k) * s["length_m"] / 6, rel=1e-9)
    assert t["static_barrier_miss_m"] == pytest.approx(s["length_m"] / 6)
    # issue 15 keys, beside today's
    from mav_bridge.config import load_team, team_certificate, team_size_dynamic

    cfg = load_team(ROOT / "configs" / "harbour-breakwater")
    d = team_certificate(cfg)
    assert t["certificate_dynamic_m"] == pytest.approx(d.value_m) and t["gain"] == pytest.approx(d.gain)
    assert t["certificate_m"] <= t["certificate_dynamic_m"] <= t["static_barrier_miss_m"] + 1e-9
    assert t["team_size_certified_dynamic"] == team_size_dynamic(cfg) >= t["team_size_certified"]
    assert t["hull"] == {"accel_m_s2": 1.0, "brake_m_s2": 1.0, "turn_rate_deg_s": 45.0, "latency_s": 0.3}


def test_show_geojson_without_team(capsys):
    assert main(["site", "show", str(ROOT / "configs" / "sydney-heads" / "site.geojson"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert "team" not in s and s["team_file"] is None


def test_show_with_utm_crs(capsys):
    assert main(["site", "show", str(ROOT / "configs" / "sydney-heads"), "--crs", "EPSG:32756", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert "32756" in s["frame"]
    assert s["length_m"] == pytest.approx(s["geodesic_length_m"], rel=1e-3)


def test_missing_site_is_a_usage_error(capsys, tmp_path):
    assert main(["site", "show", str(tmp_path / "nowhere")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


@pytest.mark.parametrize("site", ["sydney-heads", "harbour-breakwater"])
def test_plot_draws_the_map(site, tmp_path, capsys):
    """The PNG holds water, the guarded line and keep-out colours where the site has them."""
    from matplotlib.image import imread

    out = tmp_path / "map.png"
    assert main(["site", "show", str(ROOT / "configs" / site), "--plot", str(out)]) == 0
    assert f"plot: {out}" in capsys.readouterr().out
    img = imread(out)[..., :3]
    assert img.shape[0] > 600 and img.shape[1] > 600

    def share(rgb_hex):
        rgb = np.array([int(rgb_hex[i:i + 2], 16) for i in (1, 3, 5)]) / 255
        return float(np.mean(np.all(np.abs(img - rgb) < 0.02, axis=-1)))

    assert share("#bcdcf2") > 0.10          # water
    assert share("#e06000") > 0.0005        # the guarded line S
    assert share("#e9e4d8") > 0.02          # outside R
    if site == "harbour-breakwater":
        assert share("#f3b9b0") > 0.0005    # keep-out


def test_plot_needs_png(tmp_path, capsys):
    assert main(["site", "show", str(ROOT / "configs" / "sydney-heads"), "--plot", str(tmp_path / "x.pdf")]) == 2
    assert "PNG" in capsys.readouterr().err
