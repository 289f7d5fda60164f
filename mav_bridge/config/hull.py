"""The hull envelope and the threat model of a team file: the defaults (the one place they live),
their plausibility ranges, and the values the guidance takes (``guidance.hull.Hull`` / ``Threat``).

Team file keys (docs/INTERFACES.md "Team file"):

- ``[team]`` ``accel_m_s2`` (default :data:`DEFAULT_ACCEL_M_S2`), ``brake_m_s2`` (default: as
  ``accel_m_s2``), ``turn_rate_deg_s`` (:data:`DEFAULT_TURN_RATE_DEG_S`), ``latency_s``
  (:data:`DEFAULT_LATENCY_S`): every boat's hull;
- the same keys in a ``[[boat]]`` table override them for that boat; the team's certificate is the
  worst boat's (:func:`team_hull`, ``guidance.hull.worst_hull``);
- ``[threat]`` ``lat_accel_m_s2`` and ``accel_m_s2``: the intruder's turn and speed-change limits;
  absent, the threat is kinematic (the worst case).

Each key of a boat is its ``[[boat]]`` value, else its ``[team]`` value, else the default; a brake
limit that neither names is the boat's own acceleration limit.
"""

from __future__ import annotations

import math

from guidance.hull import Hull, Threat, worst_hull

__all__ = ["DEFAULT_ACCEL_M_S2", "DEFAULT_TURN_RATE_DEG_S", "DEFAULT_LATENCY_S", "HULL_KEYS", "MAX_ACCEL_M_S2",
           "MAX_TURN_RATE_DEG_S", "MAX_LATENCY_S", "check_accel", "check_turn_rate", "check_latency",
           "team_hull", "boat_hull", "team_threat", "team_certificate", "team_size_dynamic"]

#: the hull a team file gets when it names none: the mock's boat (1 m/s^2 both ways, 45 deg/s) and
#: 0.3 s from an intruder report to the hull answering (radio, decision, setpoint stream, autopilot)
DEFAULT_ACCEL_M_S2 = 1.0
#: the turn rate a team file's hull gets when it names none, deg/s (also the default standoff's)
DEFAULT_TURN_RATE_DEG_S = 45.0
DEFAULT_LATENCY_S = 0.3

#: plausibility bounds: beyond them a value is a typo or a unit mix-up
MAX_ACCEL_M_S2 = 50.0           # about 5 g: no boat, and no intruder boat, changes speed faster
MAX_TURN_RATE_DEG_S = 720.0     # two turns a second
MAX_LATENCY_S = 5.0             # beyond the track and team-mate timeouts' scale: the guidance is blind

#: the hull keys of ``[team]`` and ``[[boat]]`` (in a boat table each defaults to the team's)
HULL_KEYS = ("accel_m_s2", "brake_m_s2", "turn_rate_deg_s", "latency_s")


def check_accel(v) -> str | None:
    """An acceleration limit, m/s^2: finite (the reader checks), > 0 and at most :data:`MAX_ACCEL_M_S2`."""
    if not v > 0:
        return "must be > 0"
    if not v <= MAX_ACCEL_M_S2:
        return f"must be <= {MAX_ACCEL_M_S2:g} (m/s^2; {MAX_ACCEL_M_S2:g} m/s^2 is about 5 g: a unit mix-up?)"
    return None


def check_turn_rate(v) -> str | None:
    """A turn rate, deg/s: > 0 and at most :data:`MAX_TURN_RATE_DEG_S`."""
    if not v > 0:
        return "must be > 0"
    if not v <= MAX_TURN_RATE_DEG_S:
        return f"must be <= {MAX_TURN_RATE_DEG_S:g} (deg/s; radians given as degrees?)"
    return None


def check_latency(v) -> str | None:
    """A command latency, s: >= 0 and below :data:`MAX_LATENCY_S`."""
    if not v >= 0:
        return "must be >= 0"
    if not v < MAX_LATENCY_S:
        return f"must be < {MAX_LATENCY_S:g} (seconds; milliseconds given as seconds?)"
    return None


def _pick(boat_value, team_value):
    return team_value if boat_value is None else boat_value


def boat_hull(cfg, boat_id: str) -> Hull:
    """The hull of one boat: its ``[[boat]]`` keys over the ``[team]`` ones over the defaults.

    ``cfg`` is a loaded ``TeamConfig``; an unknown ``boat_id`` is a ``ConfigError`` (``cfg.boat``).
    """
    b, t = cfg.boat(boat_id), cfg.team
    accel = _pick(b.accel_m_s2, t.accel_m_s2)
    brake = _pick(b.brake_m_s2, t.brake_m_s2)
    return Hull(accel_m_s2=accel, brake_m_s2=accel if brake is None else brake,
                turn_rate_deg_s=_pick(b.turn_rate_deg_s, t.turn_rate_deg_s),
                latency_s=_pick(b.latency_s, t.latency_s))


def team_hull(cfg) -> Hull:
    """The envelope every boat of the team meets (``guidance.hull.worst_hull`` of :func:`boat_hull`):
    what the team's certificate and law are built for."""
    return worst_hull(boat_hull(cfg, b.id) for b in cfg.boats)


def team_threat(cfg) -> Threat:
    """The threat model of ``[threat]``: ``v_i_m_s`` and, when given, the intruder's turn
    (``lat_accel_m_s2``) and speed-change (``accel_m_s2``) limits; absent, kinematic."""
    th = cfg.threat
    return Threat(v_i_m_s=th.v_i_m_s,
                  lat_accel_m_s2=math.inf if th.lat_accel_m_s2 is None else th.lat_accel_m_s2,
                  accel_m_s2=math.inf if th.accel_m_s2 is None else th.accel_m_s2)


#: team_certificate / team_size_dynamic results by value (site file and frame, speeds, hull, threat):
#: a site's certificate costs about a second and its team size several, and the lab asks for them per run
_CACHE: dict = {}


def _cached(key, compute):
    if key not in _CACHE:
        if len(_CACHE) > 256:
            _CACHE.clear()
        _CACHE[key] = compute()
    return _CACHE[key]


def _key(cfg, *rest):
    site = cfg.site
    return (str(site.geojson_path), site.frame.description, float(site.length_m), float(cfg.team.v_r_m_s),
            float(cfg.threat.v_i_m_s), team_hull(cfg), team_threat(cfg), *rest)


def team_certificate(cfg, n: int | None = None):
    """The team's dynamic certificate on its site (``guidance.certified.dynamic_certificate``): the
    worst boat's hull (:func:`team_hull`), the threat (:func:`team_threat`), the gain k' chosen for them
    (``.gain``), for ``n`` boats (default: the team file's). Open water off S is assumed for a U-turn
    (``room_m`` inf). The one call the lab's printing and judging use, so that they agree on k'."""
    from guidance.certified import dynamic_certificate

    n = cfg.n if n is None else int(n)
    return _cached(_key(cfg, "certificate", n), lambda: dynamic_certificate(
        cfg.site.region, n, cfg.team.v_r_m_s, cfg.threat.v_i_m_s, team_hull(cfg), team_threat(cfg)))


def team_size_dynamic(cfg, eps_m: float | None = None, *, n_max: int = 1000) -> int | None:
    """The fewest boats whose dynamic certificate (:func:`team_certificate`'s hull and threat) is at
    most ``eps_m`` (default the team file's ``threat.eps_m``); None if no team of up to ``n_max``
    boats reaches it (``guidance.certified.team_size_certified_dynamic``, cached)."""
    from guidance.certified import team_size_certified_dynamic

    eps = float(cfg.threat.eps_m if eps_m is None else eps_m)
    return _cached(_key(cfg, "size", eps, n_max), lambda: team_size_certified_dynamic(
        cfg.site.region, eps, cfg.team.v_r_m_s, cfg.threat.v_i_m_s, team_hull(cfg), team_threat(cfg),
        n_max=n_max))
