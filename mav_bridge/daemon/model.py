"""What the decision step reads and returns: its configuration (grouped) and its value types.

:class:`DecisionConfig` holds the site (region, frame), the boat's identity and the two speeds,
and five groups, each a frozen dataclass with its own defaults:

- :class:`LawConfig` (``cfg.law``): the guidance law as callables and how its along-track
  speed is tracked (response time, hold band, cross-track gain);
- :class:`HullConfig` (``cfg.hull``): what the boat and its autopilot can be relied on for
  (braking, turn rate, how it holds, how long it obeys a last setpoint);
- :class:`MarginsConfig` (``cfg.margins``): safety distances from S and from the coast;
- :class:`TimingConfig` (``cfg.timing``): the setpoint period, freshness timeouts and how far
  inputs are predicted;
- :class:`GateConfig` (``cfg.gate``): the AIS plausibility gate.

Build one from a loaded team file with :func:`mav_bridge.daemon.settings.decision_config`.
Everything here is a value: no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

__all__ = ["DecisionConfig", "LawConfig", "HullConfig", "MarginsConfig", "TimingConfig", "GateConfig",
           "Fix", "Track", "Inputs", "Command", "DecisionState", "Event", "Decision",
           "SpeedsFn", "PatrolFn", "MarginFn", "TeamFn", "TargetsFn", "BlindFn", "LastSeen", "BlindState"]

#: c (n,), x (2,) -> u (n,): along-track speeds of all ranked boats against intruder x
SpeedsFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
#: n -> targets (n,): patrol arc lengths when there is no intruder
PatrolFn = Callable[[int], np.ndarray]
#: c (n,), x (2,) -> (margin_m, worst_s_m)
MarginFn = Callable[[np.ndarray, np.ndarray], tuple]
#: (c (n,), intruders (m, 2), ids (m,), previous plan) -> (u (n,), intruder index per boat (n,), plan)
#: the several-intruder hook (guidance.assign: paper eq. 22 for the paper law, ours for the certified law)
TeamFn = Callable[[np.ndarray, np.ndarray, np.ndarray, Any], tuple]
#: c (n,), x (2,) -> the law's target arc lengths c_i* (n,)
TargetsFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
#: (n, x0 (2,), c (n,), elapsed_s) -> guidance.blind.BlindGuarantee: the blind posture (and its
#: guarantee) of boats at c against an intruder last seen at x0, elapsed_s before the track was dropped
BlindFn = Callable[[int, np.ndarray, np.ndarray, float], Any]


@dataclass(frozen=True)
class LawConfig:
    """The guidance law (callables from :func:`mav_bridge.daemon.decision.law_functions`) and how
    the decision step turns its along-track speed into a command."""

    speeds_fn: SpeedsFn
    patrol_fn: PatrolFn
    margin_fn: MarginFn | None = None   # escape margin for telemetry; None: not reported
    team_fn: TeamFn | None = None       # several intruders; None: every boat answers the lowest MMSI
    #: the law's target points c_i* when it has them (certified); they are tracked with feed-forward
    #: of their motion instead of taking the law's speed
    targets_fn: TargetsFn | None = None
    #: the blind posture when a track is lost beyond its hold-over (certified: guidance.blind); None:
    #: the patrol posture (the paper law's patrol is the static barrier already)
    blind_fn: BlindFn | None = None
    #: the law's gain k' for n boats; None: k
    gain_fn: Callable[[int], float] | None = None
    name: str = "certified"             # certified | paper (the team file's [team] law)
    #: tracking response time (s): the law's control step (certified: u = (c* - c) / tau) and the
    #: patrol gain 1 / tau. A hull closes a gap in about this time, not in one setpoint period; a
    #: gain of 1 / period would make a boat that cannot reverse overshoot and turn round
    tau_s: float = 0.5
    #: the target's motion for feed-forward is taken from the target at the track dead-reckoned
    #: this far ahead (s)
    lookahead_s: float = 0.5
    #: pull toward the aim line, per second of cross-track error (team file [team])
    cross_track_gain_per_s: float = 0.5
    #: a boat holds (position target) when the point it would reach within tau is closer than this
    #: along S (m): it stops at its target instead of creeping
    hold_band_m: float = 1.0
    #: a final command slower than this (m/s) becomes a hold
    hold_speed_m_s: float = 0.05
    #: a boat faster than this (m/s) is not sent a position target but slowed along S first
    #: (ArduPilot: Rover's position controller loops round toward a point behind a fast boat)
    hold_entry_speed_m_s: float = 1.5


@dataclass(frozen=True)
class HullConfig:
    """What the boat and its autopilot can be relied on for."""

    #: deceleration the hull can be relied on for (m/s^2): the along-track speed toward a target
    #: follows the braking profile sqrt(2 a e), so the boat stops at it
    brake_accel_m_s2: float = 1.0
    #: turn rate the hull manages (deg/s): its turning circle has radius v / omega
    turn_rate_deg_s: float = 45.0
    #: how the autopilot holds: True sends a position target (ArduPilot turns a zero velocity into
    #: "stop and face north"); False a velocity toward the hold point (PX4 holds on zero velocity)
    hold_with_position: bool = True
    #: how long the autopilot keeps obeying the last setpoint if this daemon dies (s): ArduPilot's
    #: guided timeout is 3 s (PX4 leaves OFFBOARD after COM_OF_LOSS_T = 1 s). The landward part of
    #: every velocity is bounded so that this run plus braking stays on the water side of S;
    #: None: no such bound
    deadman_s: float | None = 3.0


@dataclass(frozen=True)
class MarginsConfig:
    """Safety distances (m) that keep a hull that overshoots, or a fix that is off, in the water."""

    #: the cross-track term aims at the line this far into the water from S (and holds there), so a
    #: hull that swings wide while turning stays in R (team file [team] standoff_m)
    standoff_m: float = 0.0
    #: aim points (cross-track, chord, holds) stay at least this far from the coast, the part of R's
    #: boundary that is not S (team file [team] shore_clearance_m): at S's ends the standoff line
    #: runs into the headland, and a boat aimed at the corner has no room for position error there
    shore_clearance_m: float = 0.0
    #: how far the boat's own position fix may be off (team file [team] position_error_m): taken off
    #: its distance from S wherever the step decides how close to the land it may swing (the turn
    #: side in shape_turn, the dead-man bound)
    position_error_m: float = 0.0


@dataclass(frozen=True)
class TimingConfig:
    """The setpoint period, when inputs are fresh, and how far they are predicted (s)."""

    period_s: float = 0.1               # setpoint period: the step must not carry a boat past S's ends in it
    own_timeout_s: float = 1.0          # own fix older than this: command nothing
    mate_timeout_s: float = 3.0         # a team-mate silent longer than this leaves the ranking
    track_timeout_s: float = 5.0        # an intruder track older than this is stale (the gate forgets it)
    #: an intruder track is predicted (constant velocity) at most this long after its last report
    #: (and never past track_timeout_s); older, it is lost: track_lost, the blind posture. 5 s: under
    #: 30 % loss per radio hop (49 % of the 2 Hz AIS reports delivered) a 3 s hold-over ran out 11-18
    #: times in a five-boat run, 5 s once (usv-intercept faults --only 'radio loss 30% latency 300 ms')
    track_predict_s: float = 5.0
    max_extrapolation_s: float = 1.0    # own and team-mate fixes are dead-reckoned at most this far
    #: predict own and team-mate positions forward by their age (constant velocity, at most
    #: ``max_extrapolation_s``); False: take them where they were reported (team file
    #: [team] predict_input_age)
    predict_input_age: bool = True


@dataclass(frozen=True)
class GateConfig:
    """The AIS plausibility gate (:func:`mav_bridge.daemon.gate.gate_track`): a report farther
    from the accepted track than ``speed_factor * v_i * dt + noise_m`` is rejected, unless
    ``confirm_n`` consecutive rejected reports agree with each other (then it is the new truth)."""

    speed_factor: float = 1.5           # headroom over v_i for a report's implied speed
    noise_m: float = 10.0               # AIS position noise allowed on top (m)
    confirm_n: int = 3                  # agreeing rejected reports that confirm a jump


@dataclass(frozen=True)
class DecisionConfig:
    """The values of the team file the decision step needs, plus the law as callables.

    ``frame`` is a ``mav_bridge.geo.LocalFrame`` (the decision step uses ``to_local``,
    ``to_lonlat`` and its cached transforms ``true_to_grid_cell`` / ``grid_to_true_cell``).
    """

    region: Any                         # guidance.Region (R with its Boundary S)
    frame: Any                          # mav_bridge.geo.LocalFrame
    own_sysid: int
    v_r_m_s: float                      # our boats' maximum speed (the law's and the setpoint cap)
    v_i_m_s: float                      # the intruder's assumed maximum speed
    law: LawConfig
    hull: HullConfig = HullConfig()
    margins: MarginsConfig = MarginsConfig()
    timing: TimingConfig = TimingConfig()
    gate: GateConfig = GateConfig()


@dataclass(frozen=True)
class Fix:
    """A position report (own boat or a team-mate), TRUE north/east velocity, arrival time,
    TRUE heading (deg; nan: unknown), and the measured transit before arrival (s): the fix was
    sampled at ``t_s - transit_s``. A mate's freshness counts from the arrival (a mate is silent
    when it is not heard); the own fix's from its sample (arrival less transit: the daemon gives
    own fixes no transit, see stamps.BacklogMeter for why). The position is predicted over
    arrival age + transit."""

    lon_deg: float
    lat_deg: float
    vn_m_s: float
    ve_m_s: float
    t_s: float
    hdg_deg: float = math.nan
    transit_s: float = 0.0


@dataclass(frozen=True)
class Track:
    """An AIS intruder track, keyed by MMSI; arrival time ``t_s``; ``transit_s`` its estimated
    age on arrival (AIS_VESSEL has no sample time: the daemon uses the radio's measured transit).
    Freshness and the gate count from arrival; the law's position is predicted over arrival age
    + transit.

    ``has_velocity`` False: the report had no valid COG/SOG (vn = ve = 0); the gate then takes
    the velocity from the last two reports.
    """

    mmsi: int
    lon_deg: float
    lat_deg: float
    vn_m_s: float
    ve_m_s: float
    t_s: float
    has_velocity: bool = True
    transit_s: float = 0.0


@dataclass(frozen=True)
class Inputs:
    now_s: float
    own: Fix | None
    mates: Mapping[int, Fix] = field(default_factory=dict)
    tracks: Mapping[int, Track] = field(default_factory=dict)
    want_margin: bool = True            # compute the escape margin (telemetry; costs time)


@dataclass(frozen=True)
class Command:
    """What the streamer sends this period.

    ``kind`` is ``"velocity"`` (vn/ve TRUE NED, m/s), ``"position"`` (hold at
    lat/lon) or ``"none"`` (send nothing: own position stale).
    """

    kind: str
    vn_m_s: float = 0.0
    ve_m_s: float = 0.0
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    posture: str = "stale"              # intercept | blind | patrol | stale
    s_m: float = math.nan               # own arc length on S
    u_m_s: float = 0.0                  # along-track speed asked by the law (after end limits)
    rank: int = 0                       # 1-based, 0 = unranked
    n_boats: int = 0
    neighbours: tuple = ()              # (lower sysid or None, upper sysid or None)
    target_mmsi: int | None = None
    margin_m: float = math.nan
    worst_s_m: float = math.nan


@dataclass(frozen=True)
class DecisionState:
    own_fresh: bool = False
    posture: str = "stale"
    target_mmsi: int | None = None
    ranked: tuple = ()                  # sysids in arc-length order
    rank: int = 0
    plan: Any = field(default=None, compare=False)   # the last several-intruder plan (hysteresis)
    #: the answered intruder's last report, kept while tracks are fresh (the blind posture starts from it)
    last_seen: Any = field(default=None, compare=False)
    #: the blind posture since a track was lost (BlindState), None otherwise
    blind: Any = field(default=None, compare=False)
    left_out: tuple = ()                # MMSIs of fresh tracks beyond the answered cap (decision.most_threatening)
    hold_s_m: float | None = None       # the arc length held at last step (decision.hold_point's hysteresis)


@dataclass(frozen=True)
class LastSeen:
    """The answered intruder's last report: where it was (local m, at its sample time) and when (the
    report's arrival less its transit, daemon clock s)."""

    mmsi: int
    xy: tuple
    t_s: float


@dataclass(frozen=True)
class BlindState:
    """The blind posture under way: its plan (guidance.blind.BlindPlan), when it started, its guarantee."""

    mmsi: int
    plan: Any
    t_start_s: float
    guarantee_m: float


@dataclass(frozen=True)
class Event:
    """A state change worth a STATUSTEXT and a log line. ``kind`` is a short tag."""

    kind: str
    text: str
    severity: int = 6                   # MAV_SEVERITY_INFO; 4 = WARNING, 2 = CRITICAL


@dataclass(frozen=True)
class Decision:
    command: Command
    state: DecisionState
    events: tuple
