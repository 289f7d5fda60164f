"""The team file's ``[mock]`` table: how the simulated world starts (speed-up, attacker, where the
intruders and the boats start, a faults file), and each mock boat's hull (:func:`boat_params`). The
world reads it through ``mav_bridge``'s configuration (the same schema reader and errors); a boat
never does.

``[mock.hull]`` (optional, strict) describes the SIMULATED boat, not the envelope the guidance
assumes: the ``[team]`` / ``[[boat]]`` hull keys stay the guidance's conservative envelope, and
``[mock.hull]`` lets the mock copy a measured hull (``configs/sydney-heads-sitl``: the ArduPilot
Rover SITL motor boat) with the speed dependence a single number cannot hold::

    [mock.hull]
    top_speed_m_s = 10.0            # m/s (default: the team's v_r_m_s)
    accel_m_s2 = [1.27, 0.96]       # m/s^2 at rest and at top_speed_m_s, linear in between (or one number)
    brake_m_s2 = [1.26, 1.07]       # m/s^2, likewise
    turn_rate_deg_s = 53.0          # deg/s, the turn-rate limit at low speed
    lat_accel_m_s2 = 5.1            # m/s^2: above turn_rate / lat_accel the turn is lat_accel / v

Every key is optional; one left out is the team file's value for that boat. Absent, the mock hull is
the team file's hull, exactly as without the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Point

from mav_bridge.config import Site, TeamConfig, boat_hull
from mav_bridge.config.hull import check_accel, check_turn_rate
from mav_bridge.config.schema import (_SPEED, Field, one_of, positive, read_table, read_toml, validate_connection,
                                      within)
from mav_bridge.errors import ConfigError

__all__ = ["Mock", "MockHull", "load_mock", "MOCK_TABLE", "MOCK_HULL_TABLE", "boat_params", "HULL_FAULT_KEYS",
           "hull_fault_of"]

#: the envelope limits the guidance is told about, as ``BoatParams`` names them; a mock hull worse than
#: the team file's in one of them, at some speed in [0, v_r], is a hull fault (:func:`hull_fault_of`)
HULL_FAULT_KEYS = ("max_speed_m_s", "max_accel_m_s2", "max_brake_m_s2", "max_turn_rate_deg_s")


def _check_attacker(name):
    from guidance.attackers import ATTACKERS

    return one_of(tuple(ATTACKERS))(name)


MOCK_TABLE: dict[str, Field] = {
    "speedup": Field("float", 1.0, lambda v: positive(v) or within(0.01, 1000.0, "times real time",
                                                                   lo_open=False)(v)),
    "attacker": Field("str", "greedy", _check_attacker),
    "intruder_start": Field("any", None),
    "intruder_mmsi": Field("int", 503000001, lambda v: None if 100000000 <= v <= 999999999
                           else "must be a 9-digit MMSI"),
    "ground_station": Field("str", ""),
    "boat_start": Field("any", None),
    "faults": Field("str", ""),
}


def _rate_pair(check):
    """A limit given as one number or as [at_rest, at_top_speed] (numbers), each passing ``check``."""
    def is_num(v):
        return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)

    def checked(v):
        vals = v if isinstance(v, list) else [v]
        if not (1 <= len(vals) <= 2) or not all(is_num(x) for x in vals):
            return "must be a number or [at_rest, at_top_speed] (two numbers)"
        for x in vals:
            problem = check(x)
            if problem:
                return problem
        return None
    return checked


#: ``[mock.hull]``: the simulated boat (module docstring); None: the team file's value
MOCK_HULL_TABLE: dict[str, Field] = {
    "top_speed_m_s": Field("float", None, _SPEED),
    "accel_m_s2": Field("any", None, _rate_pair(check_accel)),
    "brake_m_s2": Field("any", None, _rate_pair(check_accel)),
    "turn_rate_deg_s": Field("float", None, check_turn_rate),
    "lat_accel_m_s2": Field("float", None, check_accel),
}


@dataclass(frozen=True)
class MockHull:
    """``[mock.hull]``, checked; a None field is the team file's value for each boat."""

    top_speed_m_s: float | None = None              #: m/s
    accel_m_s2: tuple[float, float] | None = None   #: m/s^2 (at rest, at top_speed_m_s)
    brake_m_s2: tuple[float, float] | None = None   #: m/s^2 (at rest, at top_speed_m_s)
    turn_rate_deg_s: float | None = None            #: deg/s
    lat_accel_m_s2: float | None = None             #: m/s^2 (None: no lateral-acceleration limit)


def _load_mock_hull(raw, *, file: Path) -> MockHull:
    t = read_table(raw, MOCK_HULL_TABLE, file=file, where="mock.hull")
    for key in ("accel_m_s2", "brake_m_s2"):
        v = t[key]
        if v is not None:
            vals = [float(x) for x in (v if isinstance(v, list) else [v])]
            t[key] = (vals[0], vals[-1])
    return MockHull(**t)


@dataclass(frozen=True)
class Mock:
    """``[mock]``: read by the world (``usv-intercept mock``) and the lab, never by a boat.

    ``intruder_start`` and ``boat_start`` are always tuples of (lon_deg,
    lat_deg) pairs here, whatever form the file used.
    """

    speedup: float = 1.0
    attacker: str = "greedy"
    intruder_start: tuple[tuple[float, float], ...] = ()   #: default: see ``load_mock``
    intruder_mmsi: int = 503000001      #: first MMSI; further intruders count up
    ground_station: str = ""            #: optional connection string for a GCS on the radio
    boat_start: tuple[tuple[float, float], ...] = ()       #: default: the law's patrol posture on S
    faults: Path | None = None          #: the mock's faults file (absolute; given relative to the team file)
    hull: MockHull | None = None        #: ``[mock.hull]``: the simulated boat (None: the team file's hull)


def load_mock(team: TeamConfig) -> Mock:
    """The ``[mock]`` table of a loaded team file, checked: types and ranges, the faults file exists,
    the ground-station connection string, start points (default: intruder far from S, boats at the
    static barrier) in the water and one per boat. ``ConfigError`` naming the key otherwise."""
    path = Path(team.path)
    table = read_toml(path).get("mock", {})
    hull_raw = None
    if isinstance(table, dict) and "hull" in table:
        table = dict(table)
        hull_raw = table.pop("hull")
    raw = read_table(table, MOCK_TABLE, file=path, where="mock")
    hull = None if hull_raw is None else _load_mock_hull(hull_raw, file=path)
    if raw["faults"]:
        fp = Path(raw["faults"]).expanduser()
        fp = (fp if fp.is_absolute() else path.parent / fp).resolve()
        if not fp.is_file():
            raise ConfigError(f"the mock's faults file {fp} does not exist (the path is relative to the team file)",
                              file=path, key="mock.faults", value=raw["faults"])
        raw["faults"] = fp
    else:
        raw["faults"] = None
    if raw["ground_station"]:
        problem = validate_connection(raw["ground_station"])
        if problem:
            raise ConfigError(f"bad connection string: {problem}", file=path, key="mock.ground_station",
                              value=raw["ground_station"])
    site, n = team.site, team.n
    if raw["intruder_start"] is None:
        intr = (_default_intruder_start(site),)
    else:
        intr = _pairs(raw["intruder_start"], file=path, key="mock.intruder_start")
    if raw["boat_start"] is None:
        bstart = _patrol_lonlat(team)
    else:
        bstart = _pairs(raw["boat_start"], file=path, key="mock.boat_start")
        if len(bstart) != n:
            raise ConfigError(f"needs one [lon, lat] per boat ({n}), got {len(bstart)}", file=path,
                              key="mock.boat_start")
    for key, pts in (("mock.intruder_start", intr), ("mock.boat_start", bstart)):
        for j, (lon, lat) in enumerate(pts):
            if not bool(site.contains_lonlat(lon, lat)):
                x, y = site.to_local(lon, lat)
                d = float(shapely.distance(site.region.polygon, Point(float(x), float(y))))
                raise ConfigError(f"position {j} is not in the water ({d:.0f} m outside R, keep-out areas "
                                  "excluded)", file=path, key=key, value=[lon, lat])
    raw["intruder_start"] = intr
    raw["boat_start"] = bstart
    return Mock(**raw, hull=hull)


def _patrol_lonlat(team) -> tuple[tuple[float, float], ...]:
    """Where the boats wait by default: the patrol posture of the team file's law (DESIGN sec. 3).

    The certified law patrols in its formation about L / 2 with the tuned gain k' of the team's
    dynamic certificate (``mav_bridge.config.team_certificate``), the paper's law at the static
    barrier. A run whose intruder sets off once the boats are engaged then starts from the posture
    the boats would hold anyway, and its certificate's formation error is the one the law itself
    leaves (k' |a(x0) - L / 2|), not the distance from wherever the boats were put in the water.
    """
    from guidance.certified import certified_patrol_targets

    from mav_bridge.config import team_certificate

    site, n = team.site, team.n
    if team.team.law != "certified":
        pts = site.static_barrier_lonlat(n)
    else:
        from mav_bridge.config.sensing import team_patrol_plan

        plan = team_patrol_plan(team)           # [threat] detection_range_m: the posture chosen for it
        arcs = certified_patrol_targets(site.region, n, team.team.v_r_m_s, team.threat.v_i_m_s,
                                        gain=team_certificate(team).gain if plan is None else plan.gain)
        lon, lat = site.lonlat_at(np.asarray(arcs, dtype=float))
        pts = np.column_stack([lon, lat])
    return tuple((float(a), float(b)) for a, b in pts)


def _pairs(value, *, file: Path, key: str) -> tuple[tuple[float, float], ...]:
    """[lon, lat] or [[lon, lat], ...] -> tuple of pairs."""
    def is_num(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return False
        try:
            return math.isfinite(v)
        except OverflowError:           # an integer beyond any float
            return False

    if isinstance(value, list) and len(value) == 2 and all(is_num(v) for v in value):
        value = [value]
    if not isinstance(value, list) or not value or not all(
            isinstance(p, list) and len(p) == 2 and all(is_num(v) for v in p) for p in value):
        raise ConfigError("must be [lon_deg, lat_deg] or a list of such pairs", file=file, key=key, value=value)
    out = []
    for j, (lon, lat) in enumerate(value):
        if abs(lat) > 90 or abs(lon) > 180:
            hint = "; this looks like [lat, lon]: the order is [lon_deg, lat_deg]" if abs(lat) > 90 >= abs(lon) else ""
            raise ConfigError(f"position {j} is out of range{hint}", file=file, key=key, value=[lon, lat])
        out.append((float(lon), float(lat)))
    return tuple(out)


def _default_intruder_start(site: Site) -> tuple[float, float]:
    """A point of R far from S: the exterior vertex of R farthest from S, pulled 10 % toward S's midpoint."""
    ext = np.asarray(site.region.polygon.exterior.coords)[:-1]
    d = shapely.distance(site.boundary.line, shapely.points(ext))
    far = ext[int(np.argmax(d))]
    mid = site.boundary.point_at(site.length_m / 2)
    p = far + 0.1 * (mid - far)
    if not site.region.contains(p):
        p = np.asarray(site.region.polygon.point_on_surface().coords[0])
    lon, lat = site.frame.to_lonlat(p[0], p[1])
    return (float(lon), float(lat))


def boat_params(team: TeamConfig, boat_id: str, overrides: dict | None = None, mock_hull: MockHull | None = None):
    """The mock hull of one boat: ``(BoatParams, hull_fault)``.

    The base is the team file's hull (``mav_bridge.config.boat_hull``: acceleration, brake, turn rate;
    top speed ``team.v_r_m_s``), with ``[mock.hull]`` (``mock_hull``) over it where given: the boat the
    mock simulates. ``overrides`` are the faults file's ``[boat]`` / ``[boats.<id>]`` keys that
    ``BoatParams`` takes (``max_accel_m_s2``, ``lat_accel_max_m_s2``, currents, ...) over that; a
    faults-file ``max_accel_m_s2`` (``max_brake_m_s2``) without its ``accel_at_top_speed_m_s2``
    (``brake_at_top_speed_m_s2``) is the same at every speed.

    ``hull_fault`` (:func:`hull_fault_of`) compares the result with the envelope the guidance was told
    about (the team file's hull keys and v_r): it names each limit in which the mock's boat is WORSE at
    some speed in [0, v_r] (``{key: {"team_file": v, "mock": worst}}``), and is empty when the mock's
    boat meets the envelope at every speed, as a measured ``[mock.hull]`` better than the team file's
    conservative keys does. ``ValueError`` for a value ``BoatParams`` refuses.
    """
    from .dynamics import BoatParams

    hull = boat_hull(team, boat_id)
    v_r = float(team.team.v_r_m_s)
    claimed = {"max_speed_m_s": v_r, "max_accel_m_s2": float(hull.accel_m_s2),
               "max_brake_m_s2": float(hull.brake_m_s2), "max_turn_rate_deg_s": float(hull.turn_rate_deg_s)}
    base = dict(claimed)
    if mock_hull is not None:
        mh = mock_hull
        if mh.top_speed_m_s is not None:
            base["max_speed_m_s"] = float(mh.top_speed_m_s)
        if mh.accel_m_s2 is not None:
            base["max_accel_m_s2"], base["accel_at_top_speed_m_s2"] = mh.accel_m_s2
        if mh.brake_m_s2 is not None:
            base["max_brake_m_s2"], base["brake_at_top_speed_m_s2"] = mh.brake_m_s2
        if mh.turn_rate_deg_s is not None:
            base["max_turn_rate_deg_s"] = float(mh.turn_rate_deg_s)
        if mh.lat_accel_m_s2 is not None:
            base["lat_accel_max_m_s2"] = float(mh.lat_accel_m_s2)
    over = dict(overrides or {})
    kw = {**base, **over}
    for rest, top in (("max_accel_m_s2", "accel_at_top_speed_m_s2"), ("max_brake_m_s2", "brake_at_top_speed_m_s2")):
        if rest in over and top not in over:
            kw.pop(top, None)                       # a faults-file limit without a profile: the same at every speed
    brake_follows = (base["max_brake_m_s2"] == base["max_accel_m_s2"]
                     and base.get("brake_at_top_speed_m_s2") == base.get("accel_at_top_speed_m_s2"))
    if "max_accel_m_s2" in over and "max_brake_m_s2" not in over and brake_follows:
        kw["max_brake_m_s2"] = kw["max_accel_m_s2"]      # the hull brakes as it accelerates: so does the fault
        kw.pop("brake_at_top_speed_m_s2", None)
        if "accel_at_top_speed_m_s2" in kw:
            kw["brake_at_top_speed_m_s2"] = kw["accel_at_top_speed_m_s2"]
    params = BoatParams(**kw)
    return params, hull_fault_of(params, claimed)


def hull_fault_of(params, claimed: dict) -> dict:
    """The limits in which the mock hull ``params`` (``BoatParams``) is worse than the envelope the
    guidance was told about, ``claimed`` (:data:`HULL_FAULT_KEYS` -> value; ``max_speed_m_s`` is v_r).

    Each limit is taken at its worst over the speeds the guidance uses, [0, v_r]: the top speed itself;
    the least acceleration and braking (their profiles are linear in |v|, so the worst is at 0 or v_r);
    the least turn rate, ``min(max_turn_rate, lat_accel / v_r)``. A limit at least as good as claimed
    at every speed is no fault. Returns ``{key: {"team_file": claimed, "mock": worst}}``.

    >>> from sitl_mock.dynamics import BoatParams
    >>> env = {"max_speed_m_s": 8.0, "max_accel_m_s2": 0.95, "max_brake_m_s2": 1.05, "max_turn_rate_deg_s": 35.0}
    >>> hull_fault_of(BoatParams(10.0, 1.27, 53.0, 1.26, accel_at_top_speed_m_s2=0.96, brake_at_top_speed_m_s2=1.07,
    ...                          lat_accel_max_m_s2=5.1), env)
    {}
    >>> f = hull_fault_of(BoatParams(10.0, 1.27, 53.0, 1.26, lat_accel_max_m_s2=4.0), env)
    >>> list(f), round(f["max_turn_rate_deg_s"]["mock"], 1)          # 4.0 / 8 rad/s
    (['max_turn_rate_deg_s'], 28.6)
    """
    v_r = float(claimed["max_speed_m_s"])
    worst = {"max_speed_m_s": float(params.max_speed_m_s),
             "max_accel_m_s2": min(params.accel_at(0.0), params.accel_at(v_r)),
             "max_brake_m_s2": min(params.brake_at(0.0), params.brake_at(v_r)),
             "max_turn_rate_deg_s": float(params.turn_rate_limit_deg_s(v_r))}
    return {k: {"team_file": float(claimed[k]), "mock": float(worst[k])}
            for k in HULL_FAULT_KEYS if worst[k] < float(claimed[k])}
