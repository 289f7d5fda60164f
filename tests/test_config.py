"""load_site / load_team: the shipped sites, snapping, defaults, keys, links, signing keys.

The rejection of each broken site in tests/data/bad_sites/ is tested through
the command line in test_cli_site.py; this file tests the loader's API.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from sitl_mock.teamfile import load_mock
from mav_bridge.config import (SNAP_TOLERANCE_M, Boat, TeamConfig, load_site, load_team,
                               validate_connection)
from mav_bridge.errors import ConfigError
from mav_bridge.geo import GEOD

ROOT = Path(__file__).resolve().parents[1]
SYDNEY = ROOT / "configs" / "sydney-heads"
HARBOUR = ROOT / "configs" / "harbour-breakwater"

A = [151.2936, -33.8206]
B = [151.2814, -33.8340]
C = [151.3140, -33.8440]
D = [151.3262, -33.8130]

TEAM = """
[site]
geojson = "site.geojson"
{frame}
[threat]
v_i_m_s = 15.0
eps_m = 20.0

[team]
v_r_m_s = 10.0
{team}
[[boat]]
id = "b1"
sysid = 1
autopilot = "udpout:127.0.0.1:14561"
team_link = "udpout:127.0.0.1:14661"
{boat}
[[boat]]
id = "b2"
sysid = 2
autopilot = "udpout:127.0.0.1:14562"
team_link = "udpout:127.0.0.1:14662"
{extra}
"""


def geojson(water, guarded, keep_out=()):
    feats = [{"type": "Feature", "properties": {"role": "water"},
              "geometry": {"type": "Polygon", "coordinates": water}},
             {"type": "Feature", "properties": {"role": "guarded"},
              "geometry": {"type": "LineString", "coordinates": guarded}}]
    for k in keep_out:
        feats.append({"type": "Feature", "properties": {"role": "keep_out"},
                      "geometry": {"type": "Polygon", "coordinates": k}})
    return {"type": "FeatureCollection", "features": feats}


def make_site(tmp_path, *, water=None, guarded=None, keep_out=(), frame="", team="", boat="", extra=""):
    d = tmp_path / "site"
    d.mkdir(exist_ok=True)
    water = water if water is not None else [[A, B, C, D, A]]
    guarded = guarded if guarded is not None else [A, B]
    (d / "site.geojson").write_text(json.dumps(geojson(water, guarded, keep_out)))
    (d / "team.toml").write_text(TEAM.format(frame=frame, team=team, boat=boat, extra=extra))
    return d


# -- the shipped sites ------------------------------------------------------------

def test_sydney_heads_is_the_issue_s_site():
    cfg = load_team(SYDNEY / "team.toml")
    assert isinstance(cfg, TeamConfig)
    assert [b.id for b in cfg.boats] == ["b1", "b2", "b3", "b4", "b5"]
    assert (cfg.team.v_r_m_s, cfg.threat.v_i_m_s, cfg.threat.eps_m) == (10.0, 15.0, 20.0)
    s = cfg.site
    assert s.is_convex
    # P1 North Head, P2 South Head, in lon/lat order
    np.testing.assert_allclose(s.guarded_lonlat[0], A, atol=1e-9)
    np.testing.assert_allclose(s.guarded_lonlat[-1], B, atol=1e-9)
    # R reaches about 3 km out to sea (east of S)
    ext = np.asarray(s.region.polygon.exterior.coords)
    far = shapely.distance(s.boundary.line, shapely.points(ext)).max()
    assert 2500 < far < 4000
    # the mock's intruder starts in the water
    assert bool(s.contains_lonlat(*load_mock(cfg).intruder_start[0]))


@pytest.mark.parametrize("folder", [SYDNEY, HARBOUR])
def test_guarded_length_matches_geodesic(folder):
    """L in the frame vs the WGS 84 geodesic length of S as written in the GeoJSON: within 0.1 %."""
    site = load_site(folder)
    doc = json.loads((folder / "site.geojson").read_text())
    g = np.asarray(next(f for f in doc["features"] if f["properties"]["role"] == "guarded")
                   ["geometry"]["coordinates"])
    geodesic = GEOD.line_length(g[:, 0], g[:, 1])
    assert site.length_m == pytest.approx(geodesic, rel=1e-3)
    assert site.geodesic_length_m == pytest.approx(geodesic, rel=1e-3)


def test_harbour_is_non_convex_and_paths_bend_round_the_breakwater():
    cfg = load_team(HARBOUR)
    s = cfg.site
    assert not s.is_convex
    assert "keep-out" in s.nonconvex_reason and "hole" in s.nonconvex_reason
    assert len(s.region.polygon.interiors) == 2            # the island and the breakwater
    # from just seaward of the (detached) breakwater to the middle of S: blocked, so longer
    bw = np.asarray(s.keep_out_lonlat[0][0])
    bx, by = s.to_local(bw[:, 0], bw[:, 1])
    x = np.array([bx.max() + 20.0, 0.5 * (by.min() + by.max())])
    mid = s.length_m / 2
    straight = float(np.hypot(*(x - s.boundary.point_at(mid))))
    alpha = float(s.region.alpha(x, np.array([mid]))[0])
    assert alpha > straight + 5.0


# -- helpers for the other parts --------------------------------------------------

def test_arc_length_round_trip_and_static_barrier():
    site = load_site(SYDNEY)
    s = np.array([0.0, 100.0, site.length_m / 2, site.length_m])
    lon, lat = site.lonlat_at(s)
    np.testing.assert_allclose(site.s_of_lonlat(lon, lat), s, atol=1e-6)
    b = site.static_barrier_s(5)
    np.testing.assert_allclose(b, (2 * np.arange(1, 6) - 1) * site.length_m / 10)
    ll = site.static_barrier_lonlat(5)
    np.testing.assert_allclose(site.s_of_lonlat(ll[:, 0], ll[:, 1]), b, atol=1e-6)
    # the mock's boats wait at the law's patrol posture by default (certified: the formation about L/2
    # with the team's tuned gain k'; sitl_mock.teamfile)
    from guidance.certified import certified_patrol_targets
    from mav_bridge.config import team_certificate

    cfg = load_team(SYDNEY)
    arcs = certified_patrol_targets(cfg.site.region, 5, 10.0, 15.0, gain=team_certificate(cfg).gain)
    start = np.asarray(load_mock(cfg).boat_start)
    np.testing.assert_allclose(site.s_of_lonlat(start[:, 0], start[:, 1]), arcs, atol=1e-6)


def test_load_site_accepts_folder_geojson_and_team_file():
    a = load_site(SYDNEY)
    b = load_site(SYDNEY / "site.geojson")
    c = load_site(SYDNEY / "team.toml")
    assert a.length_m == pytest.approx(b.length_m) == pytest.approx(c.length_m)
    assert a.team_path == (SYDNEY / "team.toml").resolve() and b.team_path is None


def test_site_arrays_are_read_only():
    site = load_site(SYDNEY)
    with pytest.raises(ValueError):
        site.guarded_lonlat[0, 0] = 0.0


def test_defaults_are_the_interfaces_defaults(tmp_path):
    cfg = load_team(make_site(tmp_path) / "team.toml")
    t = cfg.team
    assert (t.law, t.delta_m, t.engage, t.setpoint_rate_hz, t.publish_rate_hz, t.own_timeout_s,
            t.mate_timeout_s, t.min_spacing_m, t.cross_track_gain_per_s, t.allow_nonconvex) == (
        "certified", 1.0, "manual", 10.0, 5.0, 1.0, 3.0, 5.0, 0.5, False)
    assert cfg.threat.track_timeout_s == 5.0
    assert t.setpoint_gap_tolerance_s == 0.5 and t.shore_clearance_m == 5.0 and t.position_error_m == 2.0
    assert cfg.boats[0].flavour == "ardupilot" and cfg.boats[0].signing_key() is None
    m = load_mock(cfg)
    assert (m.speedup, m.attacker, m.intruder_mmsi, m.ground_station) == (1.0, "greedy", 503000001, "")
    assert len(m.boat_start) == 2 and len(m.intruder_start) == 1
    # the default intruder start is in the water and well away from S
    lon, lat = m.intruder_start[0]
    assert bool(cfg.site.contains_lonlat(lon, lat))
    x, y = cfg.site.to_local(lon, lat)
    assert cfg.site.boundary.project(np.array([float(x), float(y)]))[1] > 1000
    assert cfg.site.frame.description.startswith("azimuthal equidistant")


def test_intruder_start_list_of_pairs(tmp_path):
    d = make_site(tmp_path, extra="[mock]\nintruder_start = [[151.318, -33.830], [151.31, -33.825]]\n")
    cfg = load_team(d / "team.toml")
    assert load_mock(cfg).intruder_start == ((151.318, -33.830), (151.31, -33.825))


def test_utm_frame_from_team_file(tmp_path):
    d = make_site(tmp_path, frame='[frame]\ncrs = "EPSG:32756"\n')
    site = load_team(d / "team.toml").site
    assert "32756" in site.frame.description
    assert site.length_m == pytest.approx(site.geodesic_length_m, rel=1e-3)


def test_crs_of_another_zone_rejected(tmp_path):
    d = make_site(tmp_path, frame='[frame]\ncrs = "EPSG:32633"\n')
    with pytest.raises(ConfigError, match="frame.crs") as e:
        load_team(d / "team.toml")
    assert "EPSG:32633" in str(e.value)


# -- snapping S onto R's boundary --------------------------------------------------

def _offset_east(p, metres):
    lon, lat, _ = GEOD.fwd(p[0], p[1], 90.0, metres)
    return [float(lon), float(lat)]


def test_guarded_within_tolerance_is_snapped_exactly(tmp_path):
    """S 0.3 m off R's edge (rounded GIS coordinates) is accepted and moved onto it exactly."""
    g = [_offset_east(A, 0.3), _offset_east(B, 0.3)]
    site = load_site(make_site(tmp_path, guarded=g))
    assert 0.1 < site.snap_m < SNAP_TOLERANCE_M
    d = shapely.distance(site.region.polygon.exterior, shapely.points(site.boundary.vertices))
    assert d.max() < 1e-6
    assert site.length_m == pytest.approx(load_site(SYDNEY).length_m, abs=1.0)


def test_guarded_beyond_tolerance_is_rejected_with_distance(tmp_path):
    g = [_offset_east(A, 3.0), _offset_east(B, 3.0)]
    with pytest.raises(ConfigError, match=r"not on the water polygon's boundary: \d+\.\d+ m off at \(lon "):
        load_site(make_site(tmp_path, guarded=g))


def test_guarded_follows_a_bent_shore(tmp_path):
    """R has a shore vertex 0.2 m off the straight P1-P2 line: S takes the shore's vertices."""
    mid = _offset_east([(A[0] + B[0]) / 2, (A[1] + B[1]) / 2], -0.2)
    site = load_site(make_site(tmp_path, water=[[A, mid, B, C, D, A]]))
    assert site.boundary.vertices.shape[0] == 3
    np.testing.assert_allclose(site.guarded_lonlat[1], mid, atol=1e-9)


def test_guarded_direction_kept_against_ring_orientation(tmp_path):
    """S drawn P2 -> P1 relative to R's ring still starts at the file's P1."""
    site = load_site(make_site(tmp_path, guarded=[B, A]))
    np.testing.assert_allclose(site.guarded_lonlat[0], B, atol=1e-9)
    np.testing.assert_allclose(site.guarded_lonlat[-1], A, atol=1e-9)


def test_guarded_on_several_edges(tmp_path):
    """An L-shaped S along two edges of R (P1 -> corner -> P2)."""
    site = load_site(make_site(tmp_path, guarded=[D, A, B]))
    assert site.boundary.vertices.shape[0] == 3
    _, _, d1 = GEOD.inv(D[0], D[1], A[0], A[1])
    _, _, d2 = GEOD.inv(A[0], A[1], B[0], B[1])
    assert site.length_m == pytest.approx(d1 + d2, rel=1e-3)
    assert not site.boundary.is_straight


# -- team file rules -----------------------------------------------------------------

def test_paper_law_allowed_on_nonconvex_when_asked(tmp_path):
    d = tmp_path / "h"
    d.mkdir()
    (d / "site.geojson").write_text((HARBOUR / "site.geojson").read_text())
    team = (HARBOUR / "team.toml").read_text().replace("\nlaw = \"certified\"", "\nlaw = \"paper\"\nallow_nonconvex = true")
    (d / "team.toml").write_text(team)
    cfg = load_team(d)
    assert cfg.team.law == "paper" and cfg.team.allow_nonconvex


@pytest.mark.parametrize("team, key, words", [
    ('law = "paperr"', "team.law", "did you mean 'paper'"),
    ('engage = "automatic"', "team.engage", "did you mean 'auto'"),
    ("setpoint_rate_hz = 0", "team.setpoint_rate_hz", "must be > 0"),
    ("setpoint_gap_tolerance_s = 0.1", "team.setpoint_gap_tolerance_s", "at least 1.5 setpoint periods"),
    ("setpoint_gap_tolerance_s = 4", "team.setpoint_gap_tolerance_s", "GUID_TIMEOUT"),
    ("min_spacing_m = -1", "team.min_spacing_m", "must be >= 0"),
    ("shore_clearance_m = -2", "team.shore_clearance_m", "must be >= 0"),
    ("shore_clearance_m = 5000", "team.shore_clearance_m", "must be <= 1000"),
    ("position_error_m = -1", "team.position_error_m", "must be >= 0"),
    ('v_r_m_s2 = 3', "team.v_r_m_s2", "did you mean 'v_r_m_s'"),
    ("allow_nonconvex = 1", "team.allow_nonconvex", "true or false"),
])
def test_team_key_errors(tmp_path, team, key, words):
    d = make_site(tmp_path, team=team)
    with pytest.raises(ConfigError, match=words) as e:
        load_team(d / "team.toml")
    assert e.value.key == key and e.value.file.endswith("team.toml")


@pytest.mark.parametrize("boat, key, words", [
    ('flavour = "ardupiolt"', "flavour", "did you mean 'ardupilot'"),
    ('signing_key_file = 3', "signing_key_file", "must be a string"),
])
def test_boat_key_errors(tmp_path, boat, key, words):
    d = make_site(tmp_path, boat=boat)
    with pytest.raises(ConfigError, match=words) as e:
        load_team(d / "team.toml")
    assert e.value.key == f"boat[0] (id 'b1').{key}"


def test_sysid_type_and_range(tmp_path):
    text = make_site(tmp_path)
    t = (text / "team.toml").read_text()
    (text / "team.toml").write_text(t.replace("sysid = 1\n", 'sysid = "1"\n'))
    with pytest.raises(ConfigError, match="must be an integer"):
        load_team(text / "team.toml")
    (text / "team.toml").write_text(t.replace("sysid = 1\n", "sysid = 255\n"))
    with pytest.raises(ConfigError, match="1..254"):
        load_team(text / "team.toml")


def test_unknown_table_did_you_mean(tmp_path):
    d = make_site(tmp_path, extra="[mok]\nspeedup = 2.0\n")
    with pytest.raises(ConfigError, match="did you mean 'mock'"):
        load_team(d / "team.toml")


def test_single_boat_table_is_explained(tmp_path):
    d = make_site(tmp_path)
    t = (d / "team.toml").read_text().split("[[boat]]")[0] + '[boat]\nid = "b1"\n'
    (d / "team.toml").write_text(t)
    with pytest.raises(ConfigError, match=r"write \[\[boat\]\]"):
        load_team(d / "team.toml")


def test_duplicate_connection_rejected(tmp_path):
    d = make_site(tmp_path)
    t = (d / "team.toml").read_text().replace("udpout:127.0.0.1:14662", "udpout:127.0.0.1:14661")
    (d / "team.toml").write_text(t)
    with pytest.raises(ConfigError, match=r"already used by boat\[0\].team_link"):
        load_team(d / "team.toml")


def test_boat_start_count_and_water(tmp_path):
    """[mock] is the world's table: a boat loads the team file, the world refuses the bad start."""
    d = make_site(tmp_path, extra="[mock]\nboat_start = [[151.29, -33.826]]\n")
    team = load_team(d / "team.toml")
    with pytest.raises(ConfigError, match="one \\[lon, lat\\] per boat"):
        load_mock(team)
    d = make_site(tmp_path, extra="[mock]\nboat_start = [[151.29, -33.826], [151.25, -33.826]]\n")
    with pytest.raises(ConfigError, match="position 1 is not in the water"):
        load_mock(load_team(d / "team.toml"))


def test_boat_lookup(tmp_path):
    cfg = load_team(make_site(tmp_path) / "team.toml")
    assert cfg.boat("b2").sysid == 2
    with pytest.raises(ConfigError, match="did you mean 'b1'"):
        cfg.boat("b11")


# -- signing keys ----------------------------------------------------------------------

def test_signing_key_hex_and_passphrase(tmp_path):
    hexkey = "00112233445566778899aabbccddeeff" * 2
    (tmp_path / "hex.key").write_text(hexkey + "\n")
    (tmp_path / "pass.key").write_text("  correct horse battery staple \n")
    b = Boat(id="b1", sysid=1, autopilot="udpout:127.0.0.1:1", team_link="udpout:127.0.0.1:2",
             signing_key_file=tmp_path / "hex.key")
    assert b.signing_key() == bytes.fromhex(hexkey)
    b2 = Boat(id="b1", sysid=1, autopilot="udpout:127.0.0.1:1", team_link="udpout:127.0.0.1:2",
              signing_key_file=tmp_path / "pass.key")
    assert b2.signing_key() == hashlib.sha256(b"correct horse battery staple").digest()
    assert len(b2.signing_key()) == 32


def test_signing_key_relative_to_team_file_and_empty_file(tmp_path):
    d = make_site(tmp_path, boat='signing_key_file = "keys/b1.key"')
    (d / "keys").mkdir()
    (d / "keys" / "b1.key").write_text("")
    with pytest.raises(ConfigError, match="signing key file is empty") as e:
        load_team(d / "team.toml")
    assert e.value.file.endswith("b1.key")
    (d / "keys" / "b1.key").write_text("a passphrase")
    cfg = load_team(d / "team.toml")
    assert cfg.boats[0].signing_key_file == (d / "keys" / "b1.key").resolve()
    assert cfg.boats[0].signing_key() == hashlib.sha256(b"a passphrase").digest()


# -- connection strings ------------------------------------------------------------------

@pytest.mark.parametrize("text", [
    "udpout:127.0.0.1:14550", "udpin:0.0.0.0:14550", "udp:localhost:14550", "tcp:192.168.1.5:5760",
    "tcpin:0.0.0.0:5760", "/dev/ttyUSB0", "/dev/ttyAMA0,57600", "COM3", "COM12,115200",
    "udpout:boat-3.local:14550",
])
def test_good_connections(text):
    assert validate_connection(text) is None


@pytest.mark.parametrize("text, words", [
    ("", "empty"),
    ("udpin://0.0.0.0:14540", "MAVSDK's URL form"),
    ("udpot:127.0.0.1:14550", "did you mean 'udpout'"),
    ("udpout:127.0.0.1", "want udpout:HOST:PORT"),
    ("udpout:127.0.0.1:0", "1..65535"),
    ("udpout:127.0.0.1:70000", "1..65535"),
    ("udpout::14550", "HOST:PORT"),
    ("/dev/ttyUSB0:57600", "serial device"),
    ("serial0", "not a connection string"),
    (" udpout:127.0.0.1:14550", "spaces"),
])
def test_bad_connections(text, words):
    problem = validate_connection(text)
    assert problem is not None and words in problem


def test_attacker_name_checked(tmp_path):
    from guidance.attackers import ATTACKERS

    d = make_site(tmp_path, extra='[mock]\nattacker = "greedyy"\n')
    with pytest.raises(ConfigError, match="did you mean 'greedy'") as e:
        load_mock(load_team(d / "team.toml"))
    assert e.value.key == "mock.attacker"
    assert "greedy" in ATTACKERS


def _ring_around(lonlat_pts):
    p = [list(q) for q in lonlat_pts]
    return [p + [p[0]]]


def test_keep_out_along_guarded_edge_cuts_it(tmp_path):
    """A keep-out area sharing 600 m of S's edge (a moored barge line) removes the water beside S."""
    m1 = [A[0] + 0.3 * (B[0] - A[0]), A[1] + 0.3 * (B[1] - A[1])]
    m2 = [A[0] + 0.6 * (B[0] - A[0]), A[1] + 0.6 * (B[1] - A[1])]
    ko = _ring_around([m1, m2, _offset_east(m2, 50.0), _offset_east(m1, 50.0)])
    with pytest.raises(ConfigError, match="cuts the guarded line"):
        load_site(make_site(tmp_path, keep_out=[ko]))


def test_keep_out_touching_p2_is_allowed(tmp_path):
    """A breakwater whose root touches S only at P2 does not cut S; R becomes non-convex."""
    def fwd(p, az, m):
        lon, lat, _ = GEOD.fwd(p[0], p[1], az, m)
        return [float(lon), float(lat)]

    x1 = fwd(B, 100.0, 300.0)              # S leaves P2 at an azimuth of about 37 degrees
    ko = _ring_around([B, x1, fwd(x1, 10.0, 25.0), fwd(B, 60.0, 25.0)])
    site = load_site(make_site(tmp_path, keep_out=[ko]))
    assert not site.is_convex and "keep-out" in site.nonconvex_reason
    assert site.length_m == pytest.approx(load_site(SYDNEY).length_m, abs=1e-6)


def test_keep_out_covering_the_water(tmp_path):
    ko = _ring_around([[151.25, -33.86], [151.35, -33.86], [151.35, -33.80], [151.25, -33.80]])
    with pytest.raises(ConfigError):
        load_site(make_site(tmp_path, keep_out=[ko]))


@pytest.mark.parametrize("inward_m, convex", [(0.05, True), (1.0, False)])
def test_nearly_convex_water_taken_as_convex(tmp_path, inward_m, convex):
    """A shore vertex a few cm inside a straight edge (rounding) keeps R convex; a metre does not."""
    az, _, dist = GEOD.inv(C[0], C[1], D[0], D[1])
    mlon, mlat, _ = GEOD.fwd(C[0], C[1], az, dist / 2)          # on the edge (the geodesic midpoint)
    lon, lat, _ = GEOD.fwd(mlon, mlat, az - 90.0, inward_m)       # square to the edge, into R
    site = load_site(make_site(tmp_path, water=[[A, B, C, [float(lon), float(lat)], D, A]]))
    assert site.is_convex is convex
    if convex:
        assert 0 < site.convexified_m <= 0.1
    else:
        assert site.convexified_m == 0.0 and "outline is not convex" in site.nonconvex_reason


def test_guarded_skipping_a_narrow_inlet_is_rejected(tmp_path):
    """S passes within 0.2 m of both sides of a 0.4 m wide, 50 m deep inlet of R's boundary:
    every point of S is near the boundary, but the boundary between P1 and P2 is not near S."""
    az, _, dist = GEOD.inv(A[0], A[1], B[0], B[1])

    def on_s(frac, side_m=0.0):
        lon, lat, _ = GEOD.fwd(A[0], A[1], az, frac * dist)
        if side_m:
            lon, lat, _ = GEOD.fwd(lon, lat, az - 90.0, side_m)      # west of S: outside R (land)
        return [float(lon), float(lat)]

    w = 0.2 / dist
    inlet = [on_s(0.5 - w), on_s(0.5 - w, 50.0), on_s(0.5 + w, 50.0), on_s(0.5 + w)]
    with pytest.raises(ConfigError, match=r"leaves the water polygon's boundary between P1 and P2: "
                                          r"the boundary is 5\d\.\d\d m from S"):
        load_site(make_site(tmp_path, water=[[A] + inlet + [B, C, D, A]]))
