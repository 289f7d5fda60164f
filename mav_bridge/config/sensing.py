"""What the team can see: ``[threat] detection_range_m``, the distance from S at which an intruder is
first tracked (the AIS gateway, radar or lookout reports it only from there in).

Optional: absent, an intruder is taken as seen wherever it is (the patrol posture is the centred
formation, and no patrol guarantee is stated). Given, the daemon patrols in the posture with the
best guarantee from first detection at that range (``guidance.blind.patrol_plan``), ``site show``
prints that guarantee, and the mock's AIS gateway reports an intruder only from that distance in.
"""

from __future__ import annotations

import math

from ..errors import ConfigError

__all__ = ["KEY", "MAX_DETECTION_RANGE_M", "check_detection_range", "take_detection_range", "team_blind_guarantee",
           "team_patrol_plan"]

KEY = "detection_range_m"
#: a detection range beyond this is a unit mix-up (1000 km: far over any radio or radar horizon)
MAX_DETECTION_RANGE_M = 1e6


def check_detection_range(v) -> str | None:
    """Why a detection range (m) is wrong, or None.

    >>> check_detection_range(800.0), check_detection_range(0.0)
    (None, 'must be > 0 (metres from S)')
    """
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return "must be a number (metres from S)"
    if not math.isfinite(v):
        return "must be finite (metres from S)"
    if not v > 0:
        return "must be > 0 (metres from S)"
    if not v <= MAX_DETECTION_RANGE_M:
        return f"must be <= {MAX_DETECTION_RANGE_M:g} (metres from S; kilometres given as metres?)"
    return None


def take_detection_range(doc: dict, path) -> float | None:
    """Remove and check ``[threat] detection_range_m`` from a parsed team file; None when absent.

    >>> take_detection_range({"threat": {"v_i_m_s": 15.0, "detection_range_m": 800}}, "team.toml")
    800.0
    >>> take_detection_range({"threat": {"v_i_m_s": 15.0}}, "team.toml") is None
    True
    """
    table = doc.get("threat")
    if not isinstance(table, dict) or KEY not in table:
        return None
    value = table.pop(KEY)
    problem = check_detection_range(value)
    if problem:
        raise ConfigError(problem, file=path, key=f"threat.{KEY}", value=value)
    return float(value)


def team_blind_guarantee(cfg, hold_over_s: float):
    """The team's blind guarantee on its site (``guidance.blind.site_blind_guarantee``): the worst, over
    loss points of R (a grid), of the guarantee the daemons' blind posture keeps against an intruder
    whose track was dropped ``hold_over_s`` after its last report, the boats in formation then.
    None for a law without a blind posture (the paper law patrols at the static barrier). Cached.

    Returns (value_m, x0 of the worst loss point (local m), guidance.blind.BlindGuarantee) or None.
    """
    from guidance.blind import site_blind_guarantee

    from .hull import _cached, _key, team_hull, team_threat

    if cfg.team.law != "certified":
        return None
    return _cached(_key(cfg, "blind", cfg.n, float(hold_over_s)), lambda: site_blind_guarantee(
        cfg.site.region, cfg.n, cfg.team.v_r_m_s, cfg.threat.v_i_m_s, team_hull(cfg), team_threat(cfg),
        elapsed_s=float(hold_over_s)))


def team_patrol_plan(cfg, detection_range_m: float | None = None):
    """The patrol posture the daemons hold for the detection range (default the team file's) and the
    guarantee from it at first detection (``guidance.blind.patrol_plan``); None without a detection
    range or for a law without one (the paper law patrols at the static barrier). Cached."""
    from guidance.blind import patrol_plan

    from .hull import _cached, _key, team_hull, team_threat

    d = cfg.threat.detection_range_m if detection_range_m is None else float(detection_range_m)
    if d is None or cfg.team.law != "certified":
        return None
    return _cached(_key(cfg, "patrol", cfg.n, float(d)), lambda: patrol_plan(
        cfg.site.region, cfg.n, cfg.team.v_r_m_s, cfg.threat.v_i_m_s, team_hull(cfg), team_threat(cfg),
        detection_range_m=float(d)))
