"""Regenerate the broken sites of tests/data/bad_sites/ (one defect each).

    .venv/bin/python tests/data/bad_sites/_make.py

Each folder is a copy of a good site (Sydney Heads, or the non-convex
harbour) with exactly one defect; tests/test_cli_site.py lists the message
each must produce. Edit here, rerun, commit the folders.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

HERE = Path(__file__).resolve().parent
CONFIGS = HERE.parents[2] / "configs"

A = [151.2936, -33.8206]          # North Head, P1
B = [151.2814, -33.8340]          # South Head, P2
C = [151.3140, -33.8440]
D = [151.3262, -33.8130]


def feature(role, gtype, coords, name=None):
    props = {"role": role}
    if name:
        props["name"] = name
    return {"type": "Feature", "properties": props, "geometry": {"type": gtype, "coordinates": coords}}


def good_geojson():
    return {"type": "FeatureCollection", "features": [
        feature("water", "Polygon", [[A, B, C, D, A]], "ocean off the heads"),
        feature("guarded", "LineString", [A, B], "North Head to South Head"),
    ]}


BOATS = "".join(
    f'\n[[boat]]\nid = "b{i}"\nsysid = {i}\nautopilot = "udpout:127.0.0.1:{14560 + i}"\n'
    f'team_link = "udpout:127.0.0.1:{14660 + i}"\n'
    for i in range(1, 6))

GOOD_TEAM = """# a broken site for the tests: see tests/data/bad_sites/_make.py
[site]
geojson = "site.geojson"

[threat]
v_i_m_s = 15.0
eps_m = 20.0

[team]
v_r_m_s = 10.0
law = "certified"
""" + BOATS + """
[mock]
intruder_start = [151.318, -33.830]
"""


def write(name, geojson=None, team=GOOD_TEAM, raw_geojson=None):
    d = HERE / name
    if d.exists():
        shutil.rmtree(d)
    d.mkdir()
    if raw_geojson is not None:
        (d / "site.geojson").write_text(raw_geojson)
    elif geojson is not None:
        (d / "site.geojson").write_text(json.dumps(geojson, indent=2) + "\n")
    (d / "team.toml").write_text(team)


def main():
    g = good_geojson()

    write("missing_geojson", None)

    raw = json.dumps(g, indent=2).replace('"Polygon",', '"Polygon",,', 1)
    write("invalid_json", raw_geojson=raw)

    write("invalid_toml", g, GOOD_TEAM.replace("eps_m = 20.0", "eps_m = 20.0.0"))

    x = copy.deepcopy(g)
    x["features"][0]["geometry"] = {"type": "MultiPolygon", "coordinates": [[[A, B, C, D, A]]]}
    write("water_multipolygon", x)

    x = copy.deepcopy(g)
    x["features"][1]["geometry"] = {"type": "Polygon", "coordinates": [[A, B, C, A]]}
    write("guarded_not_linestring", x)

    x = copy.deepcopy(g)
    del x["features"][1]
    write("missing_guarded", x)

    x = copy.deepcopy(g)
    x["features"][1]["properties"]["role"] = "gaurded"
    write("unknown_role", x)

    x = copy.deepcopy(g)
    x["features"][0]["geometry"]["coordinates"] = [[p[::-1] for p in [A, B, C, D, A]]]
    write("latitude_out_of_range", x)

    # Table Bay, Cape Town: |lon| < 90, so swapping S keeps both values in range;
    # only "S lies far outside R" can reveal it.
    a, b, c, d = [18.42, -33.90], [18.44, -33.90], [18.44, -33.88], [18.42, -33.88]
    x = {"type": "FeatureCollection", "features": [
        feature("water", "Polygon", [[a, b, c, d, a]]),
        feature("guarded", "LineString", [a[::-1], b[::-1]]),
    ]}
    team = GOOD_TEAM.replace("intruder_start = [151.318, -33.830]", "intruder_start = [18.43, -33.89]")
    write("guarded_swapped", x, team)

    x = copy.deepcopy(g)
    x["features"][0]["geometry"]["coordinates"] = [[A, B, C, D]]
    write("open_ring", x)

    x = copy.deepcopy(g)
    x["features"][0]["geometry"]["coordinates"] = [[A, B, D, C, A]]      # a bow tie
    write("self_intersecting_ring", x)

    x = copy.deepcopy(g)
    # S moved about 40 m east (seaward) of the water's edge
    x["features"][1]["geometry"]["coordinates"] = [[A[0] + 0.00045, A[1]], [B[0] + 0.00045, B[1]]]
    write("guarded_off_boundary", x)

    write("guarded_too_short", g, GOOD_TEAM.replace('law = "certified"\n', 'law = "certified"\nmin_spacing_m = 400.0\n'))

    x = copy.deepcopy(g)
    mid = [(A[0] + B[0]) / 2, (A[1] + B[1]) / 2]
    h = 0.0008
    sq = [[mid[0] - h, mid[1] - h], [mid[0] + h, mid[1] - h], [mid[0] + h, mid[1] + h],
          [mid[0] - h, mid[1] + h], [mid[0] - h, mid[1] - h]]
    x["features"].append(feature("keep_out", "Polygon", [sq], "moored dredger"))
    write("keep_out_cuts_guarded", x)

    write("duplicate_boat_id", g, GOOD_TEAM.replace('id = "b2"', 'id = "b1"'))
    write("duplicate_sysid", g, GOOD_TEAM.replace("sysid = 2", "sysid = 1"))
    write("speed_zero", g, GOOD_TEAM.replace("v_r_m_s = 10.0", "v_r_m_s = 0.0"))
    write("intruder_speed_negative", g, GOOD_TEAM.replace("v_i_m_s = 15.0", "v_i_m_s = -15.0"))
    write("eps_zero", g, GOOD_TEAM.replace("eps_m = 20.0", "eps_m = 0"))
    write("unknown_key", g, GOOD_TEAM.replace("v_r_m_s = 10.0", "v_r_ms = 10.0"))

    hb = json.loads((CONFIGS / "harbour-breakwater" / "site.geojson").read_text())
    hb_team = (GOOD_TEAM.replace('law = "certified"', 'law = "paper"')
               .replace("intruder_start = [151.318, -33.830]", "intruder_start = [150.9750, -34.4485]"))
    write("paper_law_nonconvex", hb, hb_team)

    write("bad_connection", g, GOOD_TEAM.replace('autopilot = "udpout:127.0.0.1:14563"',
                                                'autopilot = "udpin://0.0.0.0:14563"'))
    write("missing_signing_key", g, GOOD_TEAM.replace('team_link = "udpout:127.0.0.1:14661"\n',
                                                     'team_link = "udpout:127.0.0.1:14661"\n'
                                                     'signing_key_file = "keys/b1.key"\n'))
    write("intruder_on_land", g, GOOD_TEAM.replace("intruder_start = [151.318, -33.830]",
                                                  "intruder_start = [151.270, -33.830]"))
    write("geographic_crs", g, GOOD_TEAM.replace("[threat]", '[frame]\ncrs = "EPSG:4326"\n\n[threat]'))


if __name__ == "__main__":
    main()
