"""Scenario files for ``usv-intercept check`` and ``simulate`` (TOML, local metres).

```toml
[geometry]                      # local frame, metres
boundary = [[0, 0], [100, 0]]   # S, P1 first
region = [[0, 0], [100, 0], [100, 80], [0, 80]]
# site = "../sydney-heads"      # instead of boundary/region: a site folder (GeoJSON, lon/lat)
[team]
n = 5                           # at static barrier positions unless `start` is given
# start = [10, 30, 50, 70, 90]  # arc lengths (m), or "static" | "patrol" | "formation"
v_r = 3.0
# accel_m_s2 = 1.0              # the hull (guidance.hull.Hull): speed gain limit, m/s^2;
# brake_m_s2 = 1.0              #   speed loss limit (default: accel_m_s2); turn_rate_deg_s = 45.0;
# latency_s = 0.3               #   latency_s; none of them: the kinematic hull (no limit)
[intruder]
v_i = 4.2
start = [50, 50]                # local metres; with a site: lon_deg = ..., lat_deg = ... instead
attacker = "greedy"             # straight | greedy | slide | feint | waypoints | random
# lat_accel_m_s2 = 4.0          # the intruder's turn limit, m/s^2; accel_m_s2 its speed-change limit;
# accel_m_s2 = 2.0              #   none of them: the kinematic threat (no limit)
# detection_range_m = 50.0      # first tracked this far from S, m (check: the patrol guarantee)
# waypoints = [[20, 40], [70, 20]]   # with a site: [[lon, lat], ...]
# standoff_m, first, switch_t_s, switch_fraction, hold_s, drift: attacker parameters
[run]
law = "paper"                   # paper | certified | static
eps = 0.0
dt = 0.01
t_max = 200
seed = 1
# delta = 0.0                   # paper law boundary layer (m)
# min_spacing = 0.0             # paper law minimum spacing (m)
```

Every defect raises :class:`ConfigError` naming the file, the key and the value.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from guidance import GuidanceError, Region
from guidance.attackers import ATTACKERS, attacker_parameters, make_attacker
from guidance.hull import Hull, Threat
from guidance.sim import LAWS

from mav_bridge.config.hull import check_accel, check_latency, check_turn_rate
from mav_bridge.errors import ConfigError

__all__ = ["Scenario", "load_scenario", "ATTACKER_PARAMS"]

#: attacker parameters a scenario may set in [intruder] (validated by the policy itself)
ATTACKER_PARAMS = ("waypoints", "standoff_m", "first", "switch_t_s", "switch_fraction", "hold_s", "drift")

_KEYS = {
    "geometry": ("boundary", "region", "site"),
    "team": ("n", "start", "v_r", "accel_m_s2", "brake_m_s2", "turn_rate_deg_s", "latency_s"),
    "intruder": ("v_i", "start", "lon_deg", "lat_deg", "attacker", "lat_accel_m_s2", "accel_m_s2",
                 "detection_range_m") + ATTACKER_PARAMS,
    "run": ("law", "eps", "dt", "t_max", "seed", "delta", "min_spacing"),
}
_POSTURES = ("static", "patrol", "formation")


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario (local metres; ``site`` is the loaded site or None)."""

    path: Path
    region: Region
    n: int
    boats_start: object          #: "static" | "patrol" | "formation" or ndarray (n,) of arc lengths
    v_r: float
    v_i: float
    intruder_start: np.ndarray   #: (2,) local metres
    attacker: str
    attacker_params: dict
    law: str
    eps_m: float
    dt_s: float
    t_max_s: float
    seed: int
    delta_m: float = 0.0
    min_spacing_m: float = 0.0
    site: object = field(default=None, repr=False)
    hull: Hull | None = None     #: the boats' limits ([team] accel_m_s2, ...); None: kinematic
    threat: Threat | None = None  #: the intruder's limits ([intruder] lat_accel_m_s2, ...); None: kinematic
    #: [intruder] detection_range_m: first tracked this far from S (m); None: seen anywhere (``check`` prints
    #: the patrol guarantee for it; the simulator does not model it)
    detection_range_m: float | None = None

    def dynamics(self) -> dict:
        """``hull=`` / ``threat=`` for ``guidance.sim.simulate`` and ``simulate_batch``: only those the
        scenario names, so that a kinematic scenario makes exactly today's call."""
        return {k: v for k, v in (("hull", self.hull), ("threat", self.threat)) if v is not None}

    def with_overrides(self, *, law=None, attacker=None) -> "Scenario":
        """A copy with the law and/or attacker replaced (command-line overrides)."""
        kw = dict(self.__dict__)
        if law is not None:
            if law not in LAWS:
                raise ConfigError(f"unknown law (choose from {', '.join(LAWS)}){_dym(law, LAWS)}",
                                  key="--law", value=law)
            kw["law"] = law
        if attacker is not None:
            if attacker not in ATTACKERS:
                raise ConfigError(f"unknown attacker (choose from {', '.join(ATTACKERS)}){_dym(attacker, ATTACKERS)}",
                                  key="--attacker", value=attacker)
            if attacker == "waypoints" and "waypoints" not in self.attacker_params:
                raise ConfigError("the waypoints attacker needs intruder.waypoints in the scenario",
                                  file=self.path, key="intruder.waypoints")
            kw["attacker"] = attacker
        return Scenario(**kw)

    def params_for(self, attacker: str) -> dict:
        """The scenario's attacker parameters that the given policy accepts."""
        accepted = attacker_parameters(attacker)
        return {k: v for k, v in self.attacker_params.items() if k in accepted}


def _dym(word, choices) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _number(raw, key, path, *, positive=False, non_negative=False, default=None, required=True):
    table, name = key.split(".")
    if name not in raw:
        if required and default is None:
            raise ConfigError("missing key", file=path, key=key)
        return default
    v = raw[name]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ConfigError("must be a finite number", file=path, key=key, value=v)
    v = float(v)
    if positive and not v > 0:
        raise ConfigError("must be > 0", file=path, key=key, value=v)
    if non_negative and not v >= 0:
        raise ConfigError("must be >= 0", file=path, key=key, value=v)
    return v


def _points(v, key, path, *, min_rows=1):
    ok = isinstance(v, list) and len(v) >= min_rows and all(
        isinstance(p, list) and len(p) == 2
        and all(not isinstance(q, bool) and isinstance(q, (int, float)) and math.isfinite(q) for q in p)
        for p in v)
    if not ok:
        raise ConfigError(f"must be a list of at least {min_rows} [x, y] pairs of numbers",
                          file=path, key=key, value=v)
    return np.asarray(v, dtype=float)


def load_scenario(path) -> Scenario:
    """Read and validate a scenario file; ``ConfigError`` names the key and the value."""
    path = Path(path)
    raw = _read_tables(path)
    region, site = _geometry(raw["geometry"], path)
    v_r, n, boats_start = _team(raw["team"], path, region.boundary.length_m)
    intr = raw["intruder"]
    v_i = _number(intr, "intruder.v_i", path, positive=True)
    x0 = _intruder_start(intr, path, region, site)
    attacker, params = _attacker(intr, path, region, site)
    hull, threat = _limits(raw["team"], intr, path, v_i)
    run = _run(raw["run"], path)
    _check_attacker_parameters(attacker, params, path, region, v_i, v_r, run)
    return Scenario(path=path, region=region, n=int(n), boats_start=boats_start, v_r=v_r, v_i=v_i,
                    intruder_start=x0, attacker=attacker, attacker_params=params, law=run["law"],
                    eps_m=run["eps"], dt_s=run["dt"], t_max_s=run["t_max"], seed=run["seed"],
                    delta_m=run["delta"], min_spacing_m=run["spacing"], site=site, hull=hull, threat=threat,
                    detection_range_m=_detection_range(intr, path))


def _detection_range(intr: dict, path: Path) -> float | None:
    """``[intruder] detection_range_m`` checked as the team file's (``mav_bridge.config.sensing``)."""
    from mav_bridge.config.sensing import check_detection_range

    if "detection_range_m" not in intr:
        return None
    v = intr["detection_range_m"]
    problem = check_detection_range(v)
    if problem:
        raise ConfigError(problem, file=path, key="intruder.detection_range_m", value=v)
    return float(v)


#: scenario key -> (its check, the keyword of guidance.hull.Hull / Threat)
_HULL_KEYS = {"team.accel_m_s2": (check_accel, "accel_m_s2"), "team.brake_m_s2": (check_accel, "brake_m_s2"),
              "team.turn_rate_deg_s": (check_turn_rate, "turn_rate_deg_s"),
              "team.latency_s": (check_latency, "latency_s")}
_THREAT_KEYS = {"intruder.lat_accel_m_s2": (check_accel, "lat_accel_m_s2"),
                "intruder.accel_m_s2": (check_accel, "accel_m_s2")}


def _limits(team: dict, intr: dict, path: Path, v_i: float) -> tuple[Hull | None, Threat | None]:
    """The hull and the threat the scenario names (None where it names no limit: kinematic), with
    the team file's ranges (``mav_bridge.config.hull``)."""
    def read(table, keys):
        out = {}
        for key, (check, kw) in keys.items():
            v = _number(table, key, path, default=None, required=False)
            if v is None:
                continue
            problem = check(v)
            if problem:
                raise ConfigError(problem, file=path, key=key, value=v)
            out[kw] = v
        return out
    h = read(team, _HULL_KEYS)
    t = read(intr, _THREAT_KEYS)
    return (Hull(**h) if h else None), (Threat(v_i, **t) if t else None)


def _read_tables(path: Path) -> dict:
    """The file's TOML: every table of ``_KEYS`` present, no unknown table or key."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("scenario file does not exist", file=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the scenario file ({exc})", file=path) from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML: {exc}", file=path) from None
    for table in raw:
        if table not in _KEYS:
            raise ConfigError(f"unknown table (known: {', '.join(_KEYS)}){_dym(table, _KEYS)}",
                              file=path, key=table)
    for table, keys in _KEYS.items():
        if table not in raw:
            raise ConfigError("missing table", file=path, key=table)
        if not isinstance(raw[table], dict):
            raise ConfigError("must be a table", file=path, key=table, value=raw[table])
        for k in raw[table]:
            if k not in keys:
                raise ConfigError(f"unknown key (known: {', '.join(keys)}){_dym(k, keys)}",
                                  file=path, key=f"{table}.{k}")
    return raw


def _geometry(geo: dict, path: Path):
    """(region, site): a site folder (``geometry.site``) or a boundary + region in metres."""
    site = None
    if "site" in geo:
        if "boundary" in geo or "region" in geo:
            raise ConfigError("give either site or boundary + region, not both", file=path, key="geometry.site")
        if not isinstance(geo["site"], str) or not geo["site"].strip():
            raise ConfigError("must be a path to a site folder", file=path, key="geometry.site", value=geo["site"])
        from mav_bridge.config import load_site
        site_path = (path.parent / geo["site"]).resolve()
        if not site_path.exists():
            raise ConfigError("site folder does not exist", file=path, key="geometry.site", value=geo["site"])
        site = load_site(site_path)
        region = site.region
    else:
        for k in ("boundary", "region"):
            if k not in geo:
                raise ConfigError("missing key (or give geometry.site)", file=path, key=f"geometry.{k}")
        boundary = _points(geo["boundary"], "geometry.boundary", path, min_rows=2)
        ring = _points(geo["region"], "geometry.region", path, min_rows=3)
        try:
            region = Region(ring, boundary)
        except GuidanceError as exc:
            text = str(exc)
            about_s = text.startswith("boundary") or " of S" in text
            key = "geometry.boundary" if about_s else "geometry.region"
            raise ConfigError(text, file=path, key=key, value=geo["boundary" if about_s else "region"]) from None
    return region, site


def _team(team: dict, path: Path, L: float):
    """(v_r, n, boats_start): a posture name with ``team.n``, or sorted arc lengths on S."""
    v_r = _number(team, "team.v_r", path, positive=True)
    n = None
    if "n" in team:
        n = team["n"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError("must be a positive integer", file=path, key="team.n", value=n)
    start = team.get("start", "static")
    if isinstance(start, str):
        if start not in _POSTURES:
            raise ConfigError(f"unknown posture (choose from {', '.join(_POSTURES)} or give arc lengths)"
                              f"{_dym(start, _POSTURES)}", file=path, key="team.start", value=start)
        if n is None:
            raise ConfigError("missing key (needed unless team.start lists arc lengths)", file=path, key="team.n")
        boats_start = start
    else:
        ok = isinstance(start, list) and len(start) >= 1 and all(
            not isinstance(q, bool) and isinstance(q, (int, float)) and math.isfinite(q) for q in start)
        if not ok:
            raise ConfigError("must be a list of arc lengths in metres or a posture name",
                              file=path, key="team.start", value=start)
        c = np.asarray(start, dtype=float)
        if n is not None and c.size != n:
            raise ConfigError(f"has {c.size} arc lengths but team.n = {n}", file=path, key="team.start", value=start)
        if np.any(np.diff(c) < 0):
            raise ConfigError("arc lengths must be sorted from P1 (boats never pass each other, eq. 2)",
                              file=path, key="team.start", value=start)
        if c[0] < 0 or c[-1] > L + 1e-9 * L:
            raise ConfigError(f"arc lengths must lie on S, in [0, {L:.6g}] m", file=path, key="team.start", value=start)
        n = int(c.size)
        boats_start = np.clip(c, 0.0, L)
    return v_r, n, boats_start


def _intruder_start(intr: dict, path: Path, region, site) -> np.ndarray:
    """The intruder's start in metres: lon/lat with a site, [x, y] without; inside R."""
    if site is not None:
        if "start" in intr:
            raise ConfigError("with geometry.site give the start as lon_deg / lat_deg", file=path,
                              key="intruder.start", value=intr["start"])
        lon = _number(intr, "intruder.lon_deg", path)
        lat = _number(intr, "intruder.lat_deg", path)
        if not (-180 <= lon <= 180):
            raise ConfigError("longitude out of range [-180, 180]", file=path, key="intruder.lon_deg", value=lon)
        if not (-90 <= lat <= 90):
            raise ConfigError("latitude out of range [-90, 90] (lon/lat swapped?)", file=path,
                              key="intruder.lat_deg", value=lat)
        x, y = site.to_local(lon, lat)
        x0 = np.array([float(x), float(y)])
        start_key, start_val = "intruder.lon_deg", [lon, lat]
    else:
        for k in ("lon_deg", "lat_deg"):
            if k in intr:
                raise ConfigError("lon_deg / lat_deg need geometry.site; give start = [x, y] in metres",
                                  file=path, key=f"intruder.{k}", value=intr[k])
        if "start" not in intr:
            raise ConfigError("missing key", file=path, key="intruder.start")
        x0 = _points([intr["start"]], "intruder.start", path)[0] if isinstance(intr["start"], list) else None
        if x0 is None:
            raise ConfigError("must be [x, y] in metres", file=path, key="intruder.start", value=intr["start"])
        start_key, start_val = "intruder.start", intr["start"]
    if not bool(region.contains(x0)):
        raise ConfigError("the intruder starts outside R", file=path, key=start_key, value=start_val)
    return x0


def _attacker(intr: dict, path: Path, region, site) -> tuple[str, dict]:
    """(attacker name, its parameters); waypoints in metres and inside R."""
    attacker = intr.get("attacker", "greedy")
    if attacker not in ATTACKERS:
        raise ConfigError(f"unknown attacker (choose from {', '.join(ATTACKERS)}){_dym(attacker, ATTACKERS)}",
                          file=path, key="intruder.attacker", value=attacker)
    params = {k: intr[k] for k in ATTACKER_PARAMS if k in intr}
    if "waypoints" in params:
        wp = _points(params["waypoints"], "intruder.waypoints", path)
        if site is not None:
            if np.any(np.abs(wp[:, 0]) > 180) or np.any(np.abs(wp[:, 1]) > 90):
                raise ConfigError("with geometry.site waypoints are [lon_deg, lat_deg] pairs",
                                  file=path, key="intruder.waypoints", value=params["waypoints"])
            wx, wy = site.to_local(wp[:, 0], wp[:, 1])
            wp = np.column_stack([wx, wy])
        inside = region.contains(wp)
        if not inside.all():
            i = int(np.flatnonzero(~inside)[0])
            raise ConfigError(f"waypoint {i} is outside R", file=path, key="intruder.waypoints",
                              value=params["waypoints"][i])
        params["waypoints"] = wp.tolist()
    if attacker == "waypoints" and "waypoints" not in params:
        raise ConfigError("missing key (the waypoints attacker needs it)", file=path, key="intruder.waypoints")
    return attacker, params


def _run(run: dict, path: Path) -> dict:
    """``[run]``: law, eps, dt, t_max, seed, delta, min_spacing, with their defaults."""
    law = run.get("law", "certified")
    if law not in LAWS:
        raise ConfigError(f"unknown law (choose from {', '.join(LAWS)}){_dym(law, LAWS)}",
                          file=path, key="run.law", value=law)
    eps = _number(run, "run.eps", path, non_negative=True, default=0.0, required=False)
    dt = _number(run, "run.dt", path, positive=True, default=0.01, required=False)
    t_max = _number(run, "run.t_max", path, positive=True, default=200.0, required=False)
    if dt > t_max:
        raise ConfigError(f"the step is longer than run.t_max = {t_max:g} s", file=path, key="run.dt", value=dt)
    seed = run.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError("must be a non-negative integer", file=path, key="run.seed", value=seed)
    delta = _number(run, "run.delta", path, non_negative=True, default=0.0, required=False)
    spacing = _number(run, "run.min_spacing", path, non_negative=True, default=0.0, required=False)
    return {"law": law, "eps": eps, "dt": dt, "t_max": t_max, "seed": seed, "delta": delta, "spacing": spacing}


def _check_attacker_parameters(attacker: str, params: dict, path: Path, region, v_i: float, v_r: float,
                               run: dict) -> None:
    """Let each policy given parameters check them now, before anything runs."""
    eps, seed, dt = run["eps"], run["seed"], run["dt"]
    for name in ATTACKERS:
        own = {k: v for k, v in params.items() if k in attacker_parameters(name)}
        if name != attacker and not own:
            continue
        if name == "waypoints" and "waypoints" not in own:
            continue
        try:
            make_attacker(name, region, v_i, eps, seed, v_r=v_r, dt_s=dt, **own)
        except GuidanceError as exc:
            bad = next((k for k in own if k in str(exc)), None)
            raise ConfigError(str(exc), file=path, key=f"intruder.{bad}" if bad else "intruder",
                              value=own.get(bad) if bad else None) from None
