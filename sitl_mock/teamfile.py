"""The team file's ``[mock]`` table: how the simulated world starts (speed-up, attacker, where the
intruders and the boats start, a faults file), and each mock boat's hull from the team file
(:func:`boat_params`). The world reads it through ``mav_bridge``'s configuration (the same schema
reader and errors); a boat never does."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Point

from mav_bridge.config import Site, TeamConfig, boat_hull
from mav_bridge.config.schema import Field, one_of, positive, read_table, read_toml, validate_connection, within
from mav_bridge.errors import ConfigError

__all__ = ["Mock", "load_mock", "MOCK_TABLE", "boat_params", "HULL_FAULT_KEYS"]

#: the mock hull's limits a faults file may set; one that differs from the team file's is a hull fault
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


def load_mock(team: TeamConfig) -> Mock:
    """The ``[mock]`` table of a loaded team file, checked: types and ranges, the faults file exists,
    the ground-station connection string, start points (default: intruder far from S, boats at the
    static barrier) in the water and one per boat. ``ConfigError`` naming the key otherwise."""
    path = Path(team.path)
    raw = read_table(read_toml(path).get("mock", {}), MOCK_TABLE, file=path, where="mock")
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
    return Mock(**raw)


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


def boat_params(team: TeamConfig, boat_id: str, overrides: dict | None = None):
    """The mock hull of one boat: ``(BoatParams, hull_fault)``.

    The limits are the team file's (``mav_bridge.config.boat_hull``: acceleration, brake, turn rate;
    top speed ``team.v_r_m_s``). ``overrides`` are the faults file's ``[boat]`` / ``[boats.<id>]`` keys
    that ``BoatParams`` takes (``max_accel_m_s2``, ``max_turn_rate_deg_s``, currents, ...): a hull limit
    (:data:`HULL_FAULT_KEYS`) that differs from the team file's is a fault, a hull other than the one the
    guidance was told about, and ``hull_fault`` says which: ``{key: {"team_file": v, "mock": v}}``
    (empty: the mock's hull is the team file's). ``ValueError`` for a value ``BoatParams`` refuses.
    """
    from .dynamics import BoatParams

    hull = boat_hull(team, boat_id)
    claimed = {"max_speed_m_s": float(team.team.v_r_m_s), "max_accel_m_s2": float(hull.accel_m_s2),
               "max_brake_m_s2": float(hull.brake_m_s2), "max_turn_rate_deg_s": float(hull.turn_rate_deg_s)}
    kw = {**claimed, **(overrides or {})}
    if "max_accel_m_s2" in (overrides or {}) and "max_brake_m_s2" not in (overrides or {}) \
            and hull.brake_m_s2 == hull.accel_m_s2:
        kw["max_brake_m_s2"] = kw["max_accel_m_s2"]      # the hull brakes as it accelerates: so does the fault
    params = BoatParams(**kw)
    fault = {k: {"team_file": claimed[k], "mock": float(getattr(params, k))}
             for k in HULL_FAULT_KEYS if float(getattr(params, k)) != claimed[k]}
    return params, fault
