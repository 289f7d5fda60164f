"""Malformed site and team files generated from the shipped ones (DESIGN sec. 5, hostile input).

Every mutation of ``configs/sydney-heads`` and ``configs/harbour-breakwater`` (deleted keys and
tables, wrong types, NaN and infinities, huge and tiny values, integers beyond any float, duplicated
ids, unknown keys, swapped longitude/latitude, open or crossing rings, S off R's boundary,
truncated TOML and JSON, binary garbage, deep nesting) must be refused before anything starts
with exit code 2 and ONE line naming a file of the site (DESIGN sec. 5). The test suite checks
each case; ``run_config_mutations`` runs them all for the fault campaign's report.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import pathlib
import shutil
import tempfile
import tomllib

import tomli_w

__all__ = ["CONFIGS", "SITES", "cases", "write_case", "site_show", "run_config_mutations",
           "mutated_team_texts", "mutated_geo_texts"]

CONFIGS = pathlib.Path(__file__).resolve().parent.parent / "configs"
SITES = ("sydney-heads", "harbour-breakwater")


def _set(path, value):
    def mutate(t):
        o = t
        for k in path[:-1]:
            o = o[k] if isinstance(k, int) else o.setdefault(k, {})
        o[path[-1]] = value
    return mutate


def _delete(path):
    def mutate(t):
        o = t
        for k in path[:-1]:
            o = o[k]
        del o[path[-1]]
    return mutate


def _copy_field(src, dst):
    def mutate(t):
        t["boat"][dst[0]][dst[1]] = t["boat"][src[0]][src[1]]
    return mutate


def _swap_intruder(t):
    t.setdefault("mock", {})["intruder_start"] = [[lat, lon] for lon, lat in _starts(t)]


def _starts(t):
    s = t.get("mock", {}).get("intruder_start", [151.3, -33.83])
    return [s] if not isinstance(s[0], list) else s


def _boat_start_count(t):
    t.setdefault("mock", {})["boat_start"] = [_starts(t)[0]]


TEAM_MUTATIONS = {
    # deleted keys and tables
    "no v_i": _delete(["threat", "v_i_m_s"]), "no eps": _delete(["threat", "eps_m"]),
    "no v_r": _delete(["team", "v_r_m_s"]), "no [threat]": _delete(["threat"]), "no [team]": _delete(["team"]),
    "no boats": _delete(["boat"]), "no boat id": _delete(["boat", 0, "id"]),
    "no boat sysid": _delete(["boat", 0, "sysid"]), "no autopilot": _delete(["boat", 0, "autopilot"]),
    "no team_link": _delete(["boat", 1, "team_link"]),
    # wrong types
    "v_i string": _set(["threat", "v_i_m_s"], "fast"), "v_i bool": _set(["threat", "v_i_m_s"], True),
    "v_i list": _set(["threat", "v_i_m_s"], [15.0]), "v_i table": _set(["threat", "v_i_m_s"], {"value": 15.0}),
    "eps string": _set(["threat", "eps_m"], "20 m"), "v_r bool": _set(["team", "v_r_m_s"], False),
    "law int": _set(["team", "law"], 3), "engage bool": _set(["team", "engage"], True),
    "allow_nonconvex string": _set(["team", "allow_nonconvex"], "yes"),
    "sysid float": _set(["boat", 0, "sysid"], 1.5), "sysid string": _set(["boat", 0, "sysid"], "1"),
    "id int": _set(["boat", 0, "id"], 7), "autopilot int": _set(["boat", 0, "autopilot"], 14561),
    "intruder_start string": _set(["mock", "intruder_start"], "east"),
    "intruder_start nested": _set(["mock", "intruder_start"], [[[151.3, -33.83]]]),
    "team is a list": _set(["team"], [1, 2]), "boat is a table": _set(["boat"], {"id": "b1"}),
    "boat is a list of ints": _set(["boat"], [1, 2]),
    # NaN and infinities
    **{f"{k} {v}": _set(p, float(v)) for k, p in (("v_i", ["threat", "v_i_m_s"]), ("eps", ["threat", "eps_m"]),
                                                   ("v_r", ["team", "v_r_m_s"]))
       for v in ("nan", "inf", "-inf")},
    "track_timeout nan": _set(["threat", "track_timeout_s"], math.nan),
    # zero and negative
    "v_i zero": _set(["threat", "v_i_m_s"], 0.0), "v_r negative": _set(["team", "v_r_m_s"], -1.0),
    "eps zero": _set(["threat", "eps_m"], 0), "setpoint rate zero": _set(["team", "setpoint_rate_hz"], 0.0),
    "track_timeout negative": _set(["threat", "track_timeout_s"], -5.0),
    "min_spacing negative": _set(["team", "min_spacing_m"], -1.0),
    "delta negative": _set(["team", "delta_m"], -0.5),
    # huge and tiny
    "v_i huge": _set(["threat", "v_i_m_s"], 1e300), "v_r 1e9": _set(["team", "v_r_m_s"], 1e9),
    "v_i in km/h": _set(["threat", "v_i_m_s"], 540.0), "eps huge": _set(["threat", "eps_m"], 1e300),
    "eps tiny": _set(["threat", "eps_m"], 1e-300), "setpoint rate huge": _set(["team", "setpoint_rate_hz"], 1e6),
    "setpoint rate tiny": _set(["team", "setpoint_rate_hz"], 1e-300),
    "publish rate tiny": _set(["team", "publish_rate_hz"], 1e-300),
    "own_timeout huge": _set(["team", "own_timeout_s"], 1e300),
    "mate_timeout tiny": _set(["team", "mate_timeout_s"], 1e-300),
    "speedup huge": _set(["mock", "speedup"], 1e300), "min_spacing huge": _set(["team", "min_spacing_m"], 1e300),
    "gain huge": _set(["team", "cross_track_gain_per_s"], 1e300), "delta huge": _set(["team", "delta_m"], 1e300),
    "v_i integer beyond float": _set(["threat", "v_i_m_s"], 10 ** 400),
    "intruder integer beyond float": _set(["mock", "intruder_start"], [10 ** 400, 5]),
    "mmsi huge": _set(["mock", "intruder_mmsi"], 10 ** 30),
    # ids out of range and duplicated
    "sysid 0": _set(["boat", 0, "sysid"], 0), "sysid 255": _set(["boat", 0, "sysid"], 255),
    "sysid negative": _set(["boat", 0, "sysid"], -1), "sysid 1e30": _set(["boat", 0, "sysid"], 10 ** 30),
    "duplicate id": _copy_field((0, "id"), (1, "id")), "duplicate sysid": _copy_field((0, "sysid"), (1, "sysid")),
    "duplicate autopilot": _copy_field((0, "autopilot"), (1, "autopilot")),
    "team_link = other autopilot": _copy_field((0, "autopilot"), (1, "team_link")),
    # unknown keys and tables
    "typo key": _set(["team", "v_r_ms"], 10.0), "typo table": _set(["mok"], {"speedup": 2.0}),
    "typo boat key": _set(["boat", 0, "flavor"], "px4"),
    # bad strings
    "law typo": _set(["team", "law"], "paperr"), "flavour typo": _set(["boat", 0, "flavour"], "ardupiolt"),
    "MAVSDK url": _set(["boat", 0, "autopilot"], "udpin://0.0.0.0:14540"),
    "port 70000": _set(["boat", 0, "team_link"], "udpout:127.0.0.1:70000"),
    "ground station junk": _set(["mock", "ground_station"], "bogus"),
    "attacker unknown": _set(["mock", "attacker"], "nope"), "id with space": _set(["boat", 0, "id"], "b 1"),
    "geojson missing": _set(["site", "geojson"], "missing.geojson"),
    "geojson NUL": _set(["site", "geojson"], "site\x00.geojson"),
    "geojson is a folder": _set(["site", "geojson"], "."),
    "key file missing": _set(["boat", 0, "signing_key_file"], "nokey.key"),
    "key file NUL": _set(["boat", 0, "signing_key_file"], "a\x00.key"),
    "key file is a folder": _set(["boat", 0, "signing_key_file"], "."),
    "crs geographic": _set(["frame", "crs"], "EPSG:4326"), "crs unknown": _set(["frame", "crs"], "EPSG:99999999"),
    "crs far zone": _set(["frame", "crs"], "EPSG:32633"),
    "law paper, non-convex R": _set(["team", "law"], "paper"),      # sydney: convex, so a wrong type instead
    # positions
    "intruder lon/lat swapped": _swap_intruder,
    "intruder at 0,0": _set(["mock", "intruder_start"], [0.0, 0.0]),
    "intruder out of range": _set(["mock", "intruder_start"], [200.0, -33.8]),
    "boat_start count": _boat_start_count,
}


def mutated_team_texts(site: str):
    base = tomllib.loads((CONFIGS / site / "team.toml").read_text())
    text = (CONFIGS / site / "team.toml").read_text()
    out = {}
    for name, mutate in TEAM_MUTATIONS.items():
        t = copy.deepcopy(base)
        if name == "law paper, non-convex R" and site == "sydney-heads":
            t["team"]["law"] = ["paper"]             # the sydney R is convex: paper is allowed there
        else:
            mutate(t)
        out[f"team: {name}"] = tomli_w.dumps(t)
    # truncated just after the k-th '=' (a key with no value: never valid TOML)
    eqs = [i for i, c in enumerate(text) if c == "=" and text[i - 1] == " "]
    for k in (0, 1, len(eqs) // 2, len(eqs) - 1):
        out[f"team: truncated after '=' #{k}"] = text[: eqs[k] + 1]
    out["team: truncated inside a string"] = text[: text.index('"', text.index("[[boat]]")) + 3]
    out["team: empty"] = ""
    out["team: binary"] = "\udcff"          # written as invalid UTF-8 below
    out["team: nested 100000 deep"] = "a = " + "[" * 100_000
    return out


def _geo(site):
    return json.loads((CONFIGS / site / "site.geojson").read_text())


def _role(doc, role):
    return next(f for f in doc["features"] if f["properties"]["role"] == role)


def _swap_all(doc):
    def sw(c):
        if isinstance(c[0], (int, float)):
            return [c[1], c[0], *c[2:]]
        return [sw(x) for x in c]
    for f in doc["features"]:
        f["geometry"]["coordinates"] = sw(f["geometry"]["coordinates"])


def _crossing(doc):
    ring = _role(doc, "water")["geometry"]["coordinates"][0]
    ring[1], ring[2] = ring[2], ring[1]


def _shift_guarded(doc):
    for p in _role(doc, "guarded")["geometry"]["coordinates"]:
        p[0] += 0.003


def _guarded_reversed_on_land(doc):
    g = _role(doc, "guarded")["geometry"]["coordinates"]
    g[:] = [[g[0][0] - 0.01, g[0][1]], [g[-1][0] - 0.01, g[-1][1]]]


GEO_MUTATIONS = {
    "no water feature": lambda d: d["features"].remove(_role(d, "water")),
    "no guarded feature": lambda d: d["features"].remove(_role(d, "guarded")),
    "no features": lambda d: d.pop("features"), "no type": lambda d: d.pop("type"),
    "water without coordinates": lambda d: _role(d, "water")["geometry"].pop("coordinates"),
    "guarded without geometry": lambda d: _role(d, "guarded").pop("geometry"),
    "features is an object": lambda d: d.__setitem__("features", {}),
    "coordinates a string": lambda d: _role(d, "water")["geometry"].__setitem__("coordinates", "x"),
    "role an int": lambda d: _role(d, "water")["properties"].__setitem__("role", 5),
    "guarded is a polygon": lambda d: _role(d, "guarded").__setitem__("geometry",
                                                                      copy.deepcopy(_role(d, "water")["geometry"])),
    "water is a line": lambda d: _role(d, "water").__setitem__("geometry",
                                                               copy.deepcopy(_role(d, "guarded")["geometry"])),
    "lon/lat swapped": _swap_all,
    "NaN coordinate": lambda d: _role(d, "water")["geometry"]["coordinates"][0][1].__setitem__(0, math.nan),
    "Infinity coordinate": lambda d: _role(d, "guarded")["geometry"]["coordinates"][0].__setitem__(1, math.inf),
    "1e308 coordinate": lambda d: _role(d, "water")["geometry"]["coordinates"][0][2].__setitem__(1, 1e308),
    "integer beyond float": lambda d: _role(d, "water")["geometry"]["coordinates"][0][1].__setitem__(0, 10 ** 400),
    "string coordinate": lambda d: _role(d, "water")["geometry"]["coordinates"][0][1].__setitem__(0, "151.3"),
    "open ring": lambda d: _role(d, "water")["geometry"]["coordinates"][0].pop(),
    "ring of 3": lambda d: _role(d, "water")["geometry"]["coordinates"].__setitem__(
        0, _role(d, "water")["geometry"]["coordinates"][0][:2] + _role(d, "water")["geometry"]["coordinates"][0][:1]),
    "guarded of 1 position": lambda d: _role(d, "guarded")["geometry"]["coordinates"].__setitem__(
        slice(1, None), []),
    "guarded off R's boundary": _shift_guarded, "guarded on land": _guarded_reversed_on_land,
    "ring crosses itself": _crossing,
    "two water features": lambda d: d["features"].append(copy.deepcopy(_role(d, "water"))),
    "two guarded features": lambda d: d["features"].append(copy.deepcopy(_role(d, "guarded"))),
    "role typo": lambda d: _role(d, "water")["properties"].__setitem__("role", "waters"),
    "position with 4 numbers": lambda d: _role(d, "guarded")["geometry"]["coordinates"][0].extend([0, 0]),
}


def mutated_geo_texts(site: str):
    text = (CONFIGS / site / "site.geojson").read_text()
    out = {}
    for name, mutate in GEO_MUTATIONS.items():
        d = _geo(site)
        mutate(d)
        out[f"geojson: {name}"] = json.dumps(d)          # NaN/Infinity written as JSON's extensions
    end = text.rindex("}")
    for frac in (0.25, 0.5, 0.75):
        out[f"geojson: truncated at {int(frac * 100)} %"] = text[: int(frac * end)]
    out["geojson: truncated before the last brace"] = text[:end]
    out["geojson: empty"] = ""
    out["geojson: binary"] = "\udcff"
    out["geojson: nested 100000 deep"] = "[" * 100_000
    return out


def write_case(path: pathlib.Path, text: str):
    if text == "\udcff":
        path.write_bytes(b"\xff\xfe\x00garbage\x80")
    else:
        path.write_text(text, encoding="utf-8")


def cases():
    """(site, name, text) for every mutation; ``name`` starts with 'team:' or 'geojson:'."""
    return [(site, name, text) for site in SITES
            for name, text in {**mutated_team_texts(site), **mutated_geo_texts(site)}.items()]


def site_show(folder: pathlib.Path) -> tuple[int, str]:
    """``usv-intercept site show FOLDER`` in-process: (exit code, stderr)."""
    from .cli import main

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(["site", "show", str(folder)])
    return rc, err.getvalue()


def run_config_mutations(seed: int = 0) -> dict:
    """Run every mutation through ``site show``; counts of one-line rejections, acceptances, crashes.

    The mutations are fixed (``seed`` is recorded only); a crash is any exception escaping the CLI.
    """
    total = rejected = accepted = crashed = multiline = 0
    failures = []
    with tempfile.TemporaryDirectory(prefix="usv-mutations-") as tmp:
        for i, (site, name, text) in enumerate(cases()):
            folder = pathlib.Path(tmp) / f"{i}"
            shutil.copytree(CONFIGS / site, folder)
            write_case(folder / ("team.toml" if name.startswith("team:") else "site.geojson"), text)
            total += 1
            try:
                rc, err = site_show(folder)
            except Exception as exc:                     # noqa: BLE001 - counting crashes is the point
                crashed += 1
                failures.append(f"{site}/{name}: {type(exc).__name__}")
                continue
            lines = err.strip().splitlines()
            if rc == 2 and len(lines) == 1:
                rejected += 1
            elif rc == 2:
                multiline += 1
                failures.append(f"{site}/{name}: {len(lines)} lines")
            else:
                accepted += 1
                failures.append(f"{site}/{name}: exit {rc}")
            shutil.rmtree(folder, ignore_errors=True)
    return {"seed": seed, "total": total, "rejected": rejected, "accepted": accepted,
            "multiline": multiline, "crashed": crashed, "failures": failures[:20]}
