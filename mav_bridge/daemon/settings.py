"""The daemon's configuration from a loaded team file: the loop's settings and the decision step's."""

from __future__ import annotations

from dataclasses import dataclass

from ..config.hull import boat_hull, team_hull, team_threat
from ..config.team import effective_standoff_m
from .decision import DecisionConfig, HullConfig, LawConfig, MarginsConfig, TimingConfig, law_functions

__all__ = ["DaemonSettings", "settings_from_team", "decision_config", "LAW_TAU_S"]

#: tracking response time of the law (s; see LawConfig.tau_s), also the certified law's control step
LAW_TAU_S = 0.5


@dataclass(frozen=True)
class DaemonSettings:
    """Everything the loop needs that is not the decision step's (from the team file)."""

    boat_id: str
    sysid: int
    flavour: str                       # ardupilot | px4
    autopilot: str                     # connection strings
    team_link: str
    team_sysids: frozenset
    engage_auto: bool
    setpoint_rate_hz: float = 10.0
    publish_rate_hz: float = 5.0
    telemetry_rate_hz: float = 1.0
    heartbeat_rate_hz: float = 1.0
    heartbeat_timeout_s: float = 3.0
    #: ask the autopilot for its HEARTBEAT at this rate (SET_MESSAGE_INTERVAL; ArduPilot and PX4
    #: honour it) so an operator's mode switch is seen within 1/rate; 0 = leave the autopilot's 1 Hz
    heartbeat_request_hz: float = 20.0
    #: a longer interval (simulated s) between two setpoints of one streaming run is a missed
    #: period beyond tolerance (team file [team] setpoint_gap_tolerance_s)
    setpoint_gap_tolerance_s: float = 0.5
    signing_key: bytes | None = None
    #: with a key, also take AIS_VESSEL unsigned on the team link (an AIS gateway that cannot
    #: sign). Off by default: anyone on the radio could then inject an intruder.
    accept_unsigned_ais: bool = False
    #: the site's fence (``mav_bridge.fence.Fence``) the autopilot should hold, checked at start: the
    #: team file's [fence] table, or its defaults; None when the defaults do not fit the site
    fence: object = None
    fence_action: str = "hold"
    #: the team file's ``[autopilot_params]``: its FENCE_* / GF_* entries are part of the fence checked
    fence_params: tuple = ()
    #: do not engage unless the autopilot's fence matches ``fence`` ([fence] require)
    fence_require: bool = False
    #: the team file has a [fence] table (a mismatch is then a warning, not a notice)
    fence_configured: bool = False
    #: why there is no fence to check (``fence`` None)
    fence_note: str = ""


def decision_config(team, boat) -> DecisionConfig:
    """The decision step's configuration from a loaded team file (``mav_bridge.config``)."""
    t, th, site = team.team, team.threat, team.site
    v_r, v_i = float(t.v_r_m_s), float(th.v_i_m_s)
    # the law is tuned to the team's envelope (the worst boat's: every boat holds the same
    # formation), the boat's own hull shapes its turns, braking and dead-man bound
    own = boat_hull(team, boat.id)
    fns = law_functions(t.law, site.region, v_r, v_i, delta_m=float(t.delta_m),
                        min_spacing_m=float(t.min_spacing_m), dt_s=LAW_TAU_S, hull=team_hull(team),
                        threat=team_threat(team), n_max=len(team.boats),
                        detection_range_m=getattr(th, "detection_range_m", None))
    standoff = effective_standoff_m(t)
    return DecisionConfig(
        region=site.region, frame=site.frame, own_sysid=int(boat.sysid), v_r_m_s=v_r, v_i_m_s=v_i,
        law=LawConfig(**fns._asdict(), name=t.law, tau_s=LAW_TAU_S,
                      cross_track_gain_per_s=float(t.cross_track_gain_per_s)),
        hull=HullConfig(brake_accel_m_s2=float(own.brake_m_s2), turn_rate_deg_s=float(own.turn_rate_deg_s),
                        hold_with_position=(boat.flavour != "px4")),
        margins=MarginsConfig(standoff_m=float(standoff), shore_clearance_m=float(t.shore_clearance_m),
                              position_error_m=float(t.position_error_m)),
        timing=TimingConfig(period_s=1.0 / float(t.setpoint_rate_hz), own_timeout_s=float(t.own_timeout_s),
                            mate_timeout_s=float(t.mate_timeout_s), track_timeout_s=float(th.track_timeout_s),
                            predict_input_age=bool(t.predict_input_age)))


def settings_from_team(team, boat) -> DaemonSettings:
    """The loop's settings for ``boat`` of a loaded team file."""
    from ..config.team import fence_config
    from ..errors import ConfigError
    from ..fence import site_fence

    t = team.team
    key = boat.signing_key()
    fence, note = None, ""
    try:
        fcfg = fence_config(team)
        fence = site_fence(team.site, fcfg.margin_m, fcfg.max_vertices)
    except ConfigError as exc:          # only without a [fence] table: the loader checked a given one
        fcfg, note = None, f"the default fence does not fit this site ({exc})"
    return DaemonSettings(
        boat_id=str(boat.id), sysid=int(boat.sysid), flavour=str(boat.flavour),
        autopilot=str(boat.autopilot), team_link=str(boat.team_link),
        team_sysids=frozenset(int(b.sysid) for b in team.boats),
        engage_auto=(str(t.engage) == "auto"),
        setpoint_rate_hz=float(t.setpoint_rate_hz), publish_rate_hz=float(t.publish_rate_hz),
        setpoint_gap_tolerance_s=float(t.setpoint_gap_tolerance_s), signing_key=key, fence=fence,
        fence_action=fcfg.action if fcfg else "hold", fence_require=bool(fcfg.require) if fcfg else False,
        fence_configured=team.fence is not None, fence_note=note,
        fence_params=tuple((team.autopilot_params or {}).items()))
