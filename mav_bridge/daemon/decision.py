"""The daemon's decision step: a pure function of (own fix, team-mates, tracks, config, now).

``decide(cfg, inputs, prev)`` is what the event loop calls once per setpoint
period. It never touches a socket or a clock: ``inputs.now_s`` is given, and
every input carries the time it arrived. It returns the command to stream,
the new decision state and the events (state changes) an operator should see.

What it does (DESIGN sec. 2-4):

1. Freshness. Own fix older than ``own_timeout_s``: command ``none`` (send
   nothing; the autopilot's own guided timeout stops the boat). Team-mates
   silent for more than ``mate_timeout_s`` leave the ranking. Own and mate
   fixes are predicted forward by their age (``predict_input_age``). A track is
   predicted at constant velocity for at most min(``track_timeout_s``,
   ``track_predict_s``) after its last report, then dropped (``track_lost``).
   Tracks reach the step through :func:`gate_track`, the AIS plausibility gate
   (the daemon calls it on arrival).
2. Ranking. Own and fresh team-mate positions are projected onto S with the
   site's local frame; rank = position in arc-length order (ties by system id),
   neighbours = the adjacent fresh boats.
3. Guidance. With one fresh intruder track the law gives the along-track
   speed u_i of every ranked boat. With several, the assignment hook
   (``team_fn``: guidance.assign, the paper's eq. 22 for the paper law, our
   contiguous-group plan for the certified law, tracks ordered by MMSI so
   every boat computes the same plan) says which intruder each boat answers
   and its speed. Without one, the law's patrol
   posture: the static barrier c_i = (2i - 1) L / (2n) for the paper law, the
   formation about L/2 for the certified law (sec. 3). A law that names target
   points (certified: c_i* = k a(x) + (1 - k) b_i; ours for several intruders;
   every patrol posture) is tracked by :func:`track_target`: feed-forward of the
   target's motion plus a braking-limited pull, so a real hull stops at its
   target instead of overshooting and turning round.
4. Setpoint. u_i along S's tangent plus a cross-track term pulling the boat
   onto S, the whole vector capped at v_r, never past S's ends and never
   pointing out of R, converted from the local grid to TRUE north/east (meridian
   convergence). The cross-track term aims at S moved ``standoff_m`` into the
   water, and turns near S are shaped (:func:`shape_turn`) so the hull's turning
   circle stays in R. A boat that should hold still gets a position target at its
   point of S: ArduPilot turns a zero velocity into "stop and face north".
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, NamedTuple

import numpy as np
import shapely
import shapely.ops

__all__ = [
    "DecisionConfig", "Fix", "Track", "Inputs", "Command", "DecisionState", "Event",
    "Decision", "decide", "rank_boats", "make_setpoint", "track_target", "law_functions", "LawFunctions",
    "TrackGate", "GateVerdict", "gate_track", "track_fresh_s", "inward_normal", "aim_point", "default_standoff_m",
    "shape_turn", "own_heading_grid",
]

#: c (n,), x (2,) -> u (n,): along-track speeds of all ranked boats against intruder x
SpeedsFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
#: n -> targets (n,): patrol arc lengths when there is no intruder
PatrolFn = Callable[[int], np.ndarray]
#: c (n,), x (2,) -> (margin_m, worst_s_m)
MarginFn = Callable[[np.ndarray, np.ndarray], tuple]
#: (c (n,), intruders (m, 2), ids (m,), previous plan) -> (u (n,), intruder index per boat (n,), plan)
#: the several-intruder hook (guidance.assign: paper eq. 22 for the paper law, ours for the certified law)
TeamFn = Callable[[np.ndarray, np.ndarray, np.ndarray, Any], tuple]


@dataclass(frozen=True)
class DecisionConfig:
    """The values of the team file the decision step needs, plus the law as callables.

    Build it from a loaded team file with :func:`mav_bridge.daemon.app.decision_config`.
    ``frame`` is a ``mav_bridge.geo.LocalFrame`` (anything with ``to_local``,
    ``to_lonlat`` and ``grid_to_true``).
    """

    region: Any                         # guidance.Region (R with its Boundary S)
    frame: Any                          # LocalFrame
    own_sysid: int
    v_r_m_s: float
    v_i_m_s: float
    speeds_fn: SpeedsFn
    patrol_fn: PatrolFn
    margin_fn: MarginFn | None = None
    team_fn: TeamFn | None = None       # several intruders; None: every boat answers the lowest MMSI
    law: str = "certified"
    period_s: float = 0.1               # setpoint period
    own_timeout_s: float = 1.0
    mate_timeout_s: float = 3.0
    track_timeout_s: float = 5.0
    cross_track_gain_per_s: float = 0.5
    #: tracking response time: the law's control step (certified: u = (c* - c) / tau) and the patrol
    #: gain 1/tau. NOT the setpoint period: a hull cannot close a gap in 0.1 s, and asking it to
    #: (gain 10/s) makes a boat that never reverses (ArduPilot Rover) overshoot and turn round.
    law_tau_s: float = 0.5
    #: the boat holds (position target at F(c + u tau)) when that point is closer than this along S
    hold_band_m: float = 1.0
    hold_speed_m_s: float = 0.05        # a final command slower than this becomes a hold
    #: deceleration the hull can be relied on for (m/s^2): along-track speed toward a target follows
    #: the braking profile sqrt(2 a e) so the boat stops at it (the mock's hull: 1 m/s^2)
    brake_accel_m_s2: float = 1.0
    #: how long the autopilot keeps obeying the last setpoint if this daemon dies (s): ArduPilot's
    #: guided timeout (3 s; PX4 leaves OFFBOARD after COM_OF_LOSS_T = 1 s). The landward part of
    #: every velocity is bounded so that this run plus braking stays on the water side of S
    deadman_s: float | None = 3.0       # None: no such bound (tests of the other terms)
    #: c (n,), x (2,) -> the law's targets c_i* (n,), when the law has them (certified); tracked with
    #: feed-forward of their motion (targets at the track dead-reckoned ``lookahead_s`` ahead)
    targets_fn: Callable | None = None
    lookahead_s: float = 0.5
    max_extrapolation_s: float = 1.0    # own and team-mate fixes are dead-reckoned at most this far
    hold_with_position: bool = True     # ArduPilot: True (zero velocity = "face north"); PX4: False
    #: predict own and team-mate positions forward by their age (constant velocity, at most
    #: ``max_extrapolation_s``); False: take them where they were reported (team file
    #: ``[team] predict_input_age``)
    predict_input_age: bool = True
    #: an intruder track is predicted (constant velocity) at most this long after its last report;
    #: older, it is stale (as is one older than ``track_timeout_s``): ``track_lost``, patrol
    track_predict_s: float = 3.0
    #: AIS plausibility gate (:func:`gate_track`): a report farther from the accepted track than
    #: ``track_speed_factor * v_i * dt + track_noise_m`` is rejected, unless ``track_confirm_n``
    #: consecutive rejected reports agree with each other (then it is the new truth)
    track_speed_factor: float = 1.5
    track_noise_m: float = 10.0
    track_confirm_n: int = 3
    #: the cross-track term aims at the line offset this far into the water from S (and holds
    #: there), so a hull that overshoots while turning stays in R (team file ``[team] standoff_m``)
    standoff_m: float = 0.0
    #: aim points (cross-track, chord, holds) are kept at least this far from the coast, the part of
    #: R's boundary that is not S (team file ``[team] shore_clearance_m``). At S's ends the standoff
    #: line runs into a headland; without it a boat sent to s = 0 aimed at the corner itself, and
    #: 2 m of GPS noise took it 1.2 m onto land in the faults campaign
    shore_clearance_m: float = 0.0
    #: how far the boat's own position fix may be off (m; team file ``[team] position_error_m``):
    #: taken off its distance from S where the daemon decides how close to the land it may swing
    #: (the turn side in :func:`shape_turn`, the dead-man bound)
    position_error_m: float = 0.0
    #: turn rate the hull is assumed to manage (deg/s): turn radius v / omega in :func:`shape_turn`
    turn_rate_deg_s: float = 45.0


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

    ``has_velocity`` False: the report had no valid COG/SOG (vn = ve = 0);
    :func:`gate_track` then takes the velocity from the last two reports.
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
class TrackGate:
    """What the plausibility gate knows of one MMSI: the accepted track and the run of
    consecutive rejected reports that agree with each other (a candidate new truth)."""

    track: Track
    pending: tuple = ()
    rejected: int = 0                   # reports rejected so far (this MMSI)


class GateVerdict(NamedTuple):
    gate: TrackGate
    verdict: str                        # new | accepted | rejected | confirmed
    implied_speed_m_s: float            # distance from the accepted track / interval (nan: new)
    allowed_m: float                    # the distance the gate allowed (nan: new)
    distance_m: float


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
    posture: str = "stale"              # intercept | patrol | stale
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


#: the frame's jacobian is taken at the centre of the JACOBIAN_CELL_DEG cell holding a point
#: (about 110 m x 90 m here): across it the meridian convergence turns by about 1e-5 rad (a
#: 0.1 mm/s error at 10 m/s) while each exact jacobian costs two geodesic steps and three
#: projections (a fifth of decide's time at 5 boats). A function of the point alone: decide stays pure.
JACOBIAN_CELL_DEG = 1e-3
_JACOBIANS: dict = {}


def _cell_jacobian(frame, lon_deg: float, lat_deg: float):
    """The 2x2 grid-per-true jacobian at the centre of (lon, lat)'s cell, or None when the frame has
    no ``jacobian`` or the point is not finite (memoised per frame and cell)."""
    jac = getattr(frame, "jacobian", None)
    if jac is None or not (math.isfinite(lon_deg) and math.isfinite(lat_deg)):
        return None
    i, k = round(lon_deg / JACOBIAN_CELL_DEG), round(lat_deg / JACOBIAN_CELL_DEG)
    key = (id(frame), i, k)
    hit = _JACOBIANS.get(key)
    if hit is not None and hit[0] is frame:
        return hit[1]
    j = np.asarray(jac(i * JACOBIAN_CELL_DEG, k * JACOBIAN_CELL_DEG), dtype=float).reshape(2, 2)
    if len(_JACOBIANS) > 4096:
        _JACOBIANS.clear()
    _JACOBIANS[key] = (frame, j)            # the frame is held, so its id is not reused meanwhile
    return j


def true_to_grid(frame, lon_deg, lat_deg, vn_m_s, ve_m_s):
    """(east, north) grid components of a TRUE north/east vector at (lon, lat)."""
    j = _cell_jacobian(frame, float(lon_deg), float(lat_deg))
    if j is None:
        ve_g, vn_g = frame.true_to_grid(lon_deg, lat_deg, vn_m_s, ve_m_s)
        return float(np.asarray(ve_g)), float(np.asarray(vn_g))
    ve, vn = float(ve_m_s), float(vn_m_s)
    return float(j[0, 0] * ve + j[0, 1] * vn), float(j[1, 0] * ve + j[1, 1] * vn)


def grid_to_true(frame, lon_deg, lat_deg, ve_grid, vn_grid):
    """(north, east) TRUE components of a grid (east, north) vector at (lon, lat)."""
    j = _cell_jacobian(frame, float(lon_deg), float(lat_deg))
    if j is None:
        vn, ve = frame.grid_to_true(lon_deg, lat_deg, ve_grid, vn_grid)
        return float(np.asarray(vn)), float(np.asarray(ve))
    det = j[0, 0] * j[1, 1] - j[0, 1] * j[1, 0]
    xe, xn = float(ve_grid), float(vn_grid)
    ve = (j[1, 1] * xe - j[0, 1] * xn) / det
    vn = (j[0, 0] * xn - j[1, 0] * xe) / det
    return float(vn), float(ve)


def _dead_reckon(lon_deg, lat_deg, vn, ve, age_s, cfg: DecisionConfig, horizon_s: float | None = None) -> np.ndarray:
    """Local (x, y) of a report moved on by its own velocity for min(age, horizon)
    (default horizon: ``max_extrapolation_s``)."""
    xy = np.asarray(cfg.frame.to_local(lon_deg, lat_deg), dtype=float).reshape(2)
    dt = min(max(age_s, 0.0), cfg.max_extrapolation_s if horizon_s is None else horizon_s)
    if dt > 0 and (vn or ve):
        ve_g, vn_g = true_to_grid(cfg.frame, lon_deg, lat_deg, vn, ve)
        xy = xy + dt * np.array([ve_g, vn_g])
    return xy


def _try_dead_reckon(lon_deg, lat_deg, vn, ve, age_s, cfg: DecisionConfig, horizon_s: float | None = None):
    """``_dead_reckon``, or None when the report cannot be placed in the frame (out of range)."""
    try:
        xy = _dead_reckon(lon_deg, lat_deg, vn, ve, age_s, cfg, horizon_s)
    except (ValueError, RuntimeError, ArithmeticError):    # pyproj ProjError is a RuntimeError
        return None
    return xy if bool(np.all(np.isfinite(xy))) else None


def _track_xy(cfg: DecisionConfig, t: Track):
    return np.asarray(cfg.frame.to_local(t.lon_deg, t.lat_deg), dtype=float).reshape(2)


def gate_track(cfg: DecisionConfig, gate: TrackGate | None, report: Track) -> GateVerdict:
    """AIS plausibility gate: is a new report of an intruder believable against its accepted track?

    An intruder cannot move faster than v_i (the threat model, DESIGN sec. 2), so
    between the accepted track (time t0) and a report at t the distance is at most
    v_i (t - t0) plus position noise. The gate allows
    ``d_max = track_speed_factor * v_i * max(t - t0, 0) + track_noise_m``; a report
    farther away is *rejected* (the accepted track stays: a spoofed jump is not taken
    as truth). Rejected reports that agree with each other (each within ``d_max`` of
    the previous one, same rule) accumulate; ``track_confirm_n`` of them in a row
    *confirm* the new position (it was the accepted track that was wrong, or the
    intruder really reappeared elsewhere): the lock-out is bounded. A previous track
    older than ``track_timeout_s`` is forgotten (the report is *new*). A report
    without a valid velocity gets the velocity of the last two accepted reports
    (when at least 0.2 s apart).

    Pure: no clock; times are the reports' arrival times.

    Returns
    -------
    GateVerdict
        ``(gate, verdict, implied_speed_m_s, allowed_m, distance_m)``; ``gate.track``
        is the track to use.
    """
    nan = math.nan
    if gate is None or report.t_s - gate.track.t_s > cfg.track_timeout_s:
        return GateVerdict(TrackGate(report, (), 0 if gate is None else gate.rejected), "new", nan, nan, nan)

    def allowed(dt):
        return cfg.track_speed_factor * cfg.v_i_m_s * max(dt, 0.0) + cfg.track_noise_m

    prev = gate.track
    p_new = _track_xy(cfg, report)
    dt = report.t_s - prev.t_s
    d = float(np.hypot(*(p_new - _track_xy(cfg, prev))))
    d_max = allowed(dt)
    implied = d / dt if dt > 1e-6 else (0.0 if d == 0.0 else math.inf)
    if d <= d_max:
        return GateVerdict(TrackGate(_with_velocity(cfg, prev, report), (), gate.rejected), "accepted",
                           implied, d_max, d)
    pending = gate.pending
    if pending:
        last = pending[-1]
        dp = float(np.hypot(*(p_new - _track_xy(cfg, last))))
        pending = pending + (report,) if dp <= allowed(report.t_s - last.t_s) else (report,)
    else:
        pending = (report,)
    if len(pending) >= cfg.track_confirm_n:
        return GateVerdict(TrackGate(_with_velocity(cfg, pending[-2], report), (), gate.rejected + 1),
                           "confirmed", implied, d_max, d)
    return GateVerdict(TrackGate(prev, pending, gate.rejected + 1), "rejected", implied, d_max, d)


def _with_velocity(cfg: DecisionConfig, prev: Track, report: Track) -> Track:
    """``report``, its velocity from ``prev`` -> ``report`` when it has none of its own."""
    if report.has_velocity:
        return report
    dt = report.t_s - prev.t_s
    if dt < 0.2:
        return replace(report, vn_m_s=prev.vn_m_s, ve_m_s=prev.ve_m_s)
    dx, dy = (_track_xy(cfg, report) - _track_xy(cfg, prev)) / dt
    vn, ve = grid_to_true(cfg.frame, report.lon_deg, report.lat_deg, dx, dy)
    sp = math.hypot(vn, ve)
    if sp > cfg.v_i_m_s:                  # noise over a short interval: never faster than v_i
        vn, ve = vn * cfg.v_i_m_s / sp, ve * cfg.v_i_m_s / sp
    return replace(report, vn_m_s=vn, ve_m_s=ve)


def track_fresh_s(cfg: DecisionConfig) -> float:
    """How long after its last report a track is used (predicted): min(track_timeout_s, track_predict_s)."""
    return min(cfg.track_timeout_s, cfg.track_predict_s)


def rank_boats(boundary, own_sysid: int, positions_xy: Mapping[int, np.ndarray]):
    """Rank the fresh boats along S.

    Parameters
    ----------
    boundary : guidance.Boundary
    own_sysid : int
    positions_xy : mapping sysid -> (x, y)
        Own and fresh team-mates only (the caller drops the stale ones).

    Returns
    -------
    order : tuple of int
        System ids in ascending arc length (ties by system id).
    c_m : numpy.ndarray, shape (n,)
        Their arc lengths, ascending.
    rank : int
        Own 0-based index in ``order``.

    Examples
    --------
    >>> from guidance import Boundary
    >>> b = Boundary([[0, 0], [100, 0]])
    >>> order, c, r = rank_boats(b, 2, {1: (60, 5), 2: (20, 3), 3: (20, 1)})
    >>> order, c.tolist(), r
    ((2, 3, 1), [20.0, 20.0, 60.0], 0)
    """
    ids = sorted(positions_xy)
    pts = np.array([positions_xy[i] for i in ids], dtype=float).reshape(-1, 2)
    s = boundary.arclength_of(pts)
    idx = sorted(range(len(ids)), key=lambda k: (float(s[k]), ids[k]))
    order = tuple(ids[k] for k in idx)
    return order, np.asarray([float(s[k]) for k in idx]), order.index(own_sysid)


#: turn rate the default standoff assumes (deg/s): the mock's hull; a planing boat turns faster
DEFAULT_TURN_RATE_DEG_S = 45.0


def default_standoff_m(v_r_m_s: float, turn_rate_deg_s: float = DEFAULT_TURN_RATE_DEG_S) -> float:
    """The default standoff: one turn radius r = v_r / omega of a hull at full speed.

    A boat turning at omega from a heading across S onto S's tangent sweeps up to r
    sideways; aiming at the line r into the water keeps that sweep inside R.

    >>> round(default_standoff_m(10.0), 2)
    12.73
    """
    return float(v_r_m_s) / math.radians(turn_rate_deg_s)


def inward_normal(cfg: DecisionConfig, s_m: float) -> np.ndarray:
    """Unit normal of S at ``s_m`` pointing into the water R (zeros where neither side is water)."""
    b = cfg.region.boundary
    t = b.tangent_at(s_m)
    n = np.array([-t[1], t[0]])
    foot = b.point_at(s_m)
    probe = min(1.0, 1e-3 * b.length_m)
    for sign in (1.0, -1.0):
        if bool(cfg.region.contains(foot + sign * probe * n)):
            return sign * n
    return np.zeros(2)


#: region -> {(clearance, standoff): (clear, inner)}: built on first use, dropped with the region
_CLEAR_WATER: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _clear_targets(region, clearance_m: float, standoff_m: float):
    """(clear, inner): the part of R at least ``clearance_m`` from the coast (R's boundary less S),
    and the part of that at least (almost) ``standoff_m`` from S too (None when empty); None when the
    clearance is 0 or nothing of R is that far from the coast. Prepared for point tests."""
    if clearance_m <= 0:
        return None
    per_region = _CLEAR_WATER.setdefault(region, {})
    key = (float(clearance_m), float(standoff_m))
    if key in per_region:
        return per_region[key]
    coast = region.polygon.boundary.difference(region.boundary.line.buffer(10.0 * region.tolerance_m + 1e-9))
    clear = region.polygon if coast.is_empty else region.polygon.difference(coast.buffer(clearance_m))
    out = None
    if not clear.is_empty and clear.area > 0:
        inner = clear.difference(region.boundary.line.buffer(0.999 * standoff_m)) if standoff_m > 0 else clear
        inner = None if inner.is_empty or inner.area <= 0 else inner
        for g in (clear, inner):
            if g is not None:
                shapely.prepare(g)
        out = (clear, inner)
    per_region[key] = out
    return out


def aim_point(cfg: DecisionConfig, s_m: float) -> np.ndarray:
    """F(s) moved ``standoff_m`` into the water along S's inward normal (less where R is narrower:
    halved until the point, and the straight way to it, are in R; F(s) itself if no offset fits),
    then, when that point is closer than ``shore_clearance_m`` to the coast (near S's ends, at a
    headland), the nearest point that is not: one still a standoff from S if there is one within
    reach, else the nearest clear point. A move is taken only if it is at most twice the clearance
    plus the standoff and the straight way to it is in R (narrow water, another basin: no move)."""
    q = _standoff_point(cfg, s_m)
    if not np.all(np.isfinite(q)):
        return q
    targets = _clear_targets(cfg.region, cfg.shore_clearance_m, cfg.standoff_m)
    if targets is None:
        return q
    pt = shapely.Point(float(q[0]), float(q[1]))
    if targets[0].contains(pt):
        return q
    reach = 2.0 * (cfg.shore_clearance_m + cfg.standoff_m) + 1e-9
    for poly in (targets[1], targets[0]):
        if poly is None:
            continue
        near = shapely.ops.nearest_points(poly, pt)[0]
        moved = np.array([near.x, near.y], dtype=float)
        if float(np.hypot(*(moved - q))) <= reach and bool(cfg.region.segments_inside(q, moved)[0]):
            return moved
    return q


def _standoff_point(cfg: DecisionConfig, s_m: float) -> np.ndarray:
    b = cfg.region.boundary
    foot = b.point_at(s_m)
    d = cfg.standoff_m
    if d <= 0:
        return foot
    n = inward_normal(cfg, s_m)
    if not n.any():
        return foot
    for _ in range(6):
        q = foot + d * n
        # q and the way to it in R: 8 points along it (an island or a breakwater thicker than d / 8
        # between F(s) and q is seen; cheaper than an exact segment test, which doubled decide's cost)
        if bool(np.all(cfg.region.contains(foot + np.outer(_ALONG, q - foot)))):
            return q
        d *= 0.5
    return foot


_ALONG = np.linspace(1.0 / 8.0, 1.0, 8)


def _deadman_bound(cfg: DecisionConfig, p: np.ndarray, s_m: float, v: np.ndarray) -> np.ndarray:
    """Bound the landward component of ``v`` so that, if the daemon died now, the autopilot's run on
    it for ``deadman_s`` and then its straight braking (``brake_accel_m_s2``) stay on the water side
    of S: landward speed <= d / (deadman_s + |v| / 2a), d the boat's distance from S into the water.
    The component along S is kept (a boat on its standoff line runs along S at full speed)."""
    if cfg.deadman_s is None:
        return v
    n = inward_normal(cfg, s_m)
    if not n.any():
        return v
    d = max(0.0, float(np.dot(p - cfg.region.boundary.point_at(s_m), n)) - cfg.position_error_m)
    landward = -float(np.dot(v, n))
    if landward <= 0.0:
        return v
    horizon_s = cfg.deadman_s + float(np.hypot(*v)) / (2.0 * cfg.brake_accel_m_s2)
    allowed = d / horizon_s
    if landward <= allowed:
        return v
    return v + (landward - allowed) * n


def make_setpoint(cfg: DecisionConfig, p_xy, s_m: float, u_m_s: float, *, hold_s_m: float | None = None,
                  force_hold: bool = False):
    """The velocity vector in the local grid for along-track speed ``u_m_s`` at ``s_m``.

    v = u T(s) + k_x (A(s) - p), with T the unit tangent of S, A(s) the foot of
    the boat on S moved ``standoff_m`` into the water (:func:`aim_point`; F(s)
    itself with no standoff) and k_x the cross-track gain. Then, in this order:
    u is limited so the boat does not pass S's ends within one period; the sum
    is scaled down to at most v_r; its landward part is bounded so that a dead
    daemon's last setpoint cannot carry the boat across S (:func:`_deadman_bound`); if the boat is in R and the segment it would
    travel in one period leaves R, the command is replaced by a straight run to
    the point of S it should reach, A(s + u dt) (a chord of S, inside R near S); if
    that also leaves R, hold. Below ``hold_speed_m_s`` (or with ``force_hold``)
    the boat holds at A(hold_s_m) (default A(s)): a position target on
    ArduPilot (``hold_with_position``), a velocity toward that point on PX4.

    Returns
    -------
    (kind, v_grid (2,), hold_xy (2,) or None, u_m_s)
        ``kind`` is ``"velocity"`` or ``"position"``; ``v_grid`` is (east, north)
        in the local grid, m/s.
    """
    b = cfg.region.boundary
    dt = cfg.period_s
    p = np.asarray(p_xy, dtype=float).reshape(2)
    L = b.length_m
    s = float(np.clip(s_m, 0.0, L))
    u = float(np.clip(u_m_s, -cfg.v_r_m_s, cfg.v_r_m_s))
    u = float(np.clip(u, -s / dt, (L - s) / dt))          # never past S's ends
    foot = aim_point(cfg, s)
    tangent = b.tangent_at(s)
    v = u * tangent + cfg.cross_track_gain_per_s * (foot - p)
    speed = float(np.hypot(*v))
    if speed > cfg.v_r_m_s:
        v = v * (cfg.v_r_m_s / speed)
        speed = cfg.v_r_m_s
    v = _deadman_bound(cfg, p, s, v)
    speed = float(np.hypot(*v))
    in_r = bool(cfg.region.contains(p))
    # a boat just outside R (on the land side of S: GPS noise, a hold that stopped short) may move
    # along S as long as it gets no further from the water
    d_out = 0.0 if in_r else float(shapely.distance(cfg.region.polygon, shapely.Point(p)))

    def _ok(vec) -> bool:
        q = p + vec * dt
        if in_r:
            return bool(cfg.region.segments_inside(p, q)[0])
        return bool(cfg.region.contains(q)) or (
            float(shapely.distance(cfg.region.polygon, shapely.Point(q))) <= d_out + 1e-9)

    if not _ok(v):
        chord = (aim_point(cfg, float(np.clip(s + u * dt, 0.0, L))) - p) / dt
        cs = float(np.hypot(*chord))
        if cs > cfg.v_r_m_s:
            chord = chord * (cfg.v_r_m_s / cs)
        v = chord if _ok(chord) else np.zeros(2)
        speed = float(np.hypot(*v))
    hold_xy = aim_point(cfg, s if hold_s_m is None else float(np.clip(hold_s_m, 0.0, L)))
    if speed < cfg.hold_speed_m_s or force_hold:
        if cfg.hold_with_position:
            return "position", np.zeros(2), hold_xy, 0.0
        # PX4 holds on a zero velocity: keep only the pull toward the hold point
        pull = (hold_xy - p) / cfg.law_tau_s
        ps = float(np.hypot(*pull))
        if ps > cfg.v_r_m_s:
            pull = pull * (cfg.v_r_m_s / ps)
        return "velocity", pull, None, 0.0
    return "velocity", v, None, u


#: a boat heading toward the land side of S while it turns is not asked for less than this (m/s):
#: it keeps steerage while it turns instead of accelerating across S
TURN_SPEED_FLOOR_M_S = 0.5
#: a heading within this of straight at the land (deg) has no better side to turn to
LANDWARD_CONE_DEG = 20.0


def own_heading_grid(cfg: DecisionConfig, own: Fix):
    """Own heading as a unit (east, north) grid vector: the reported heading, else the course when
    moving faster than 0.5 m/s; None when unknown."""
    if math.isfinite(own.hdg_deg):
        h = math.radians(own.hdg_deg)
        vn, ve = math.cos(h), math.sin(h)
    elif math.hypot(own.vn_m_s, own.ve_m_s) > 0.5:
        vn, ve = own.vn_m_s, own.ve_m_s
    else:
        return None
    e, n = true_to_grid(cfg.frame, own.lon_deg, own.lat_deg, vn, ve)
    norm = math.hypot(e, n)
    return np.array([e / norm, n / norm]) if norm > 0 else None


def _landward_sweep_m(cfg: DecisionConfig, h, n, turn_rad: float, speed_m_s: float) -> float:
    """How far toward the land (against n) a hull at ``speed_m_s`` swings while it turns by
    ``turn_rad`` (CCW positive) from heading h, on a circle of radius r = speed / omega.

    With gamma the angle from n to the heading, the position along n is
    y(theta) = sigma r (sin(gamma0 + sigma theta) - sin(gamma0)), sigma = sign(turn),
    theta in [0, |turn|]; the sweep is max(0, -min y).
    """
    r = max(speed_m_s, 0.0) / math.radians(cfg.turn_rate_deg_s)
    sigma = 1.0 if turn_rad >= 0 else -1.0
    g0 = math.atan2(n[0] * h[1] - n[1] * h[0], n[0] * h[0] + n[1] * h[1])
    theta = np.linspace(0.0, abs(turn_rad), 37)
    y = sigma * r * (np.sin(g0 + sigma * theta) - math.sin(g0))
    return float(max(0.0, -y.min()))


def shape_turn(cfg: DecisionConfig, p_xy, s_m: float, v_grid, heading_grid, speed_now_m_s: float = 0.0):
    """Keep a turning hull on the water side of S: the velocity command, shaped for the turn.

    A hull does not follow a velocity command at once: it turns at a limited rate
    omega (``turn_rate_deg_s``) on a circle of radius r = v / omega while it keeps
    its speed v. Within 1.5 standoffs of S two rules apply, with h the boat's
    heading, w the commanded direction, n the inward normal of S and d the boat's
    distance from S (0 outside R):

    1. a turn of more than 90 deg whose shortest way round would swing the hull
       more than d - e toward the land (:func:`_landward_sweep_m`: up to 2 r for a
       U-turn along S, r at the current speed or the speed floor of rule 2, whichever is
       more; e = ``position_error_m``) is commanded the long way round: w is replaced by
       h turned 90 deg toward the water, re-evaluated every period until the direct turn
       goes through the water. Not while the boat heads within ``LANDWARD_CONE_DEG`` of
       straight at the land: there both ways are alike, and choosing by side made the
       command flip every period. When the short way fits, the speed is held to the speed
       whose U-turn would still fit (omega (d - e) / 2, at least the floor, or the current
       speed) so the hull does not accelerate into a wider circle (while more than 90 deg of
       turn is left: a known gap, see the cap's comment);
    2. within half a standoff of S, while h points toward the land (h . n < 0), the
       speed is scaled by cos(w, h) (at least ``TURN_SPEED_FLOOR_M_S``), so the boat
       turns before it accelerates across S (a boat starting on S facing the land).

    Off when ``standoff_m`` is 0, when the heading is unknown, or far from S.

    Returns
    -------
    numpy.ndarray, shape (2,)
        The shaped (east, north) grid velocity.
    """
    v = np.asarray(v_grid, dtype=float).reshape(2)
    speed = float(np.hypot(*v))
    if cfg.standoff_m <= 0 or heading_grid is None or speed < 1e-9:
        return v
    b = cfg.region.boundary
    p = np.asarray(p_xy, dtype=float).reshape(2)
    in_r = bool(cfg.region.contains(p))
    dist = float(np.hypot(*(p - b.point_at(s_m)))) if in_r else 0.0
    if dist > 1.5 * cfg.standoff_m:
        return v
    n = inward_normal(cfg, s_m)
    if not n.any():
        return v
    h = np.asarray(heading_grid, dtype=float)
    w = v / speed
    err = math.atan2(h[0] * w[1] - h[1] * w[0], float(h @ w))     # signed turn h -> w, CCW positive
    side = math.copysign(1.0, h[0] * n[1] - h[1] * n[0])           # +1: the water is to the left of h
    # the hull turns at least at the speed floor rule 2 allows it (a boat at rest accelerates while
    # it turns), and the room it has is its distance less the position error it may be off by
    turn_speed = max(speed_now_m_s, min(speed, TURN_SPEED_FLOOR_M_S))
    room = max(0.0, dist - cfg.position_error_m)
    # heading (nearly) straight at the land, both ways round are alike and the side test flips with
    # every degree of heading: leave the turn to the direct way (rule 2 slows the boat)
    at_land = float(h @ n) < -math.cos(math.radians(LANDWARD_CONE_DEG))
    if abs(err) > math.pi / 2 and math.copysign(1.0, err) != side and not at_land:
        if _landward_sweep_m(cfg, h, n, err, turn_speed) > room:
            a = side * math.pi / 2
            w = np.array([h[0] * math.cos(a) - h[1] * math.sin(a), h[0] * math.sin(a) + h[1] * math.cos(a)])
            err = a
        else:
            # the short way fits at the speed the hull has now; it must not speed up in the turn beyond
            # the speed whose U-turn (2 r) still fits (a hull accelerates while it turns). Known gap
            # (review): once less than 90 deg is left, or the boat faces the land, this cap lapses
            v_fit = max(TURN_SPEED_FLOOR_M_S, math.radians(cfg.turn_rate_deg_s) * room / 2.0)
            speed = min(speed, max(v_fit, speed_now_m_s))
    if float(h @ n) < 0 and dist < 0.5 * cfg.standoff_m:
        speed = max(speed * max(math.cos(err), 0.0), min(speed, TURN_SPEED_FLOOR_M_S))
    return speed * w


def track_target(cfg: DecisionConfig, s_m: float, target_s_m: float, feedforward_m_s: float = 0.0):
    """Along-track speed that brings a boat at ``s_m`` to a (moving) target on S without overshoot.

    u = clip(u_ff + sign(e) min(|e| / tau, sqrt(2 a |e|)), -v_r, v_r), e = target - s:
    feed-forward of the target's own speed, a proportional term with the
    tracking response time tau, limited by the braking profile of a hull that
    decelerates at ``brake_accel_m_s2`` (so it stops at the target instead of
    overshooting by v^2 / 2a and turning round).

    Returns
    -------
    (u_m_s, hold_s_m or None)
        ``hold_s_m`` is the target when the boat should hold there (within
        ``hold_band_m`` of a target that moves slower than ``hold_speed_m_s``).
    """
    e = float(target_s_m) - float(s_m)
    fb = math.copysign(min(abs(e) / cfg.law_tau_s, math.sqrt(2.0 * cfg.brake_accel_m_s2 * abs(e))), e)
    u = float(np.clip(feedforward_m_s + fb, -cfg.v_r_m_s, cfg.v_r_m_s))
    if abs(e) < cfg.hold_band_m and abs(feedforward_m_s) < cfg.hold_speed_m_s * 4:
        return u, float(target_s_m)
    return u, None


def _setpoint_or_hold(cfg: DecisionConfig, p, s_m: float, u_m_s: float, hold_s_m=None):
    """A hold (position target at F(hold_s_m)) or a velocity command.

    Without a hold point from target tracking (the paper law's speeds), hold
    at F(s + u tau) when that point is within ``hold_band_m`` of s.
    """
    L = cfg.region.boundary.length_m
    if hold_s_m is None:
        goal = float(np.clip(s_m + u_m_s * cfg.law_tau_s, 0.0, L))
        if abs(goal - s_m) < cfg.hold_band_m:
            hold_s_m = goal
    if hold_s_m is not None:
        kind, v, hold_xy, _ = make_setpoint(cfg, p, s_m, 0.0, hold_s_m=hold_s_m, force_hold=True)
        return kind, v, hold_xy, 0.0
    return make_setpoint(cfg, p, s_m, u_m_s)


def decide(cfg: DecisionConfig, inputs: Inputs, prev: DecisionState | None = None) -> Decision:
    """One decision step (see the module docstring). Pure: same inputs, same output."""
    prev = prev or DecisionState()
    now = inputs.now_s
    events: list[Event] = []
    own = inputs.own
    # own: the age counts from the sample (arrival less transit; the daemon passes none for own fixes)
    own_fresh = own is not None and now - own.t_s + own.transit_s <= cfg.own_timeout_s
    if not own_fresh:
        if prev.own_fresh:
            age = "never" if own is None else f"{now - own.t_s + own.transit_s:.1f} s old"
            events.append(Event("failsafe", f"own position stale ({age}): not commanding", 4))
        state = replace(prev, own_fresh=False, posture="stale")
        return Decision(Command("none"), state, tuple(events))
    b = cfg.region.boundary
    age_h = None if cfg.predict_input_age else 0.0       # input-age compensation on / off
    p = _try_dead_reckon(own.lon_deg, own.lat_deg, own.vn_m_s, own.ve_m_s, now - own.t_s + own.transit_s, cfg,
                         age_h)
    if p is None:
        if prev.own_fresh:
            events.append(Event("failsafe", f"own position unusable ({own.lat_deg}, {own.lon_deg}): "
                                "not commanding", 4))
        return Decision(Command("none"), replace(prev, own_fresh=False, posture="stale"), tuple(events))
    if not prev.own_fresh:
        events.append(Event("position", "own position OK"))
    positions = {cfg.own_sysid: p}
    for sysid, m in inputs.mates.items():
        if sysid != cfg.own_sysid and now - m.t_s <= cfg.mate_timeout_s:
            xy = _try_dead_reckon(m.lon_deg, m.lat_deg, m.vn_m_s, m.ve_m_s, now - m.t_s + m.transit_s, cfg,
                                  age_h)
            if xy is not None:
                positions[sysid] = xy
    order, c, rank = rank_boats(b, cfg.own_sysid, positions)
    n = len(order)
    if order != prev.ranked:
        joined = sorted(set(order) - set(prev.ranked))
        left = sorted(set(prev.ranked) - set(order))
        parts = [f"rank {rank + 1}/{n}"]
        if joined and prev.ranked:
            parts.append("joined " + ",".join(map(str, joined)))
        if left:
            parts.append("lost " + ",".join(map(str, left)))
        events.append(Event("rank", " ".join(parts)))
    neighbours = (order[rank - 1] if rank > 0 else None, order[rank + 1] if rank + 1 < n else None)

    fresh, placed = [], []
    fresh_s = track_fresh_s(cfg)
    for mmsi, t in sorted(inputs.tracks.items()):
        if now - t.t_s <= fresh_s:
            # constant-velocity prediction across a gap of at most track_predict_s
            transit_s = t.transit_s if cfg.predict_input_age else 0.0
            xy = _try_dead_reckon(t.lon_deg, t.lat_deg, t.vn_m_s, t.ve_m_s, now - t.t_s + transit_s, cfg,
                                  fresh_s + transit_s)
            if xy is not None:                 # a track that cannot be placed is ignored, not fatal
                fresh.append((mmsi, t))
                placed.append(xy)
    margin_m = worst_s = math.nan
    target = None
    plan = None
    if fresh:
        xs = np.array(placed)
        ids = np.array([mmsi for mmsi, _ in fresh], dtype=np.int64)
        cr = float(c[rank])
        hold_s = None
        if len(fresh) == 1 or cfg.team_fn is None:
            k = 0
            if cfg.targets_fn is not None:
                # the law's own target c_i*, tracked with feed-forward of its motion: the target at
                # the track dead-reckoned ahead by lookahead_s gives dc*/dt
                t = fresh[0][1]
                ve_g, vn_g = true_to_grid(cfg.frame, t.lon_deg, t.lat_deg, t.vn_m_s, t.ve_m_s)
                tgt = float(np.asarray(cfg.targets_fn(c, xs[0])).reshape(-1)[rank])
                ahead = xs[0] + cfg.lookahead_s * np.array([ve_g, vn_g])
                tgt2 = float(np.asarray(cfg.targets_fn(c, ahead)).reshape(-1)[rank])
                u, hold_s = track_target(cfg, cr, tgt, (tgt2 - tgt) / cfg.lookahead_s)
            else:
                u = float(np.asarray(cfg.speeds_fn(c, xs[0]), dtype=float).reshape(-1)[rank])
        else:
            u_all, which, plan = cfg.team_fn(c, xs, ids, prev.plan)
            k = int(np.asarray(which).reshape(-1)[rank])
            tgt_all = getattr(plan, "target_s_m", None)
            tgt = float(np.asarray(tgt_all).reshape(-1)[rank]) if tgt_all is not None else math.nan
            if math.isfinite(tgt):
                u, hold_s = track_target(cfg, cr, tgt)
            else:
                u = float(np.asarray(u_all, dtype=float).reshape(-1)[rank])
        target = fresh[k][0] if k >= 0 else None
        x = xs[k] if k >= 0 else None
        kind, v, hold_xy, u = _setpoint_or_hold(cfg, p, cr, u, hold_s)
        posture = "intercept"
        if cfg.margin_fn is not None and x is not None and inputs.want_margin:
            margin_m, worst_s = (float(v_) for v_ in cfg.margin_fn(c, x))
    else:
        targets = np.asarray(cfg.patrol_fn(n), dtype=float).reshape(-1)
        u, hold_s = track_target(cfg, float(c[rank]), float(targets[rank]))
        kind, v, hold_xy, u = _setpoint_or_hold(cfg, p, float(c[rank]), u, hold_s)
        posture = "patrol"

    if target != prev.target_mmsi:
        if target is not None:
            events.append(Event("assigned", f"intruder {target} assigned", 4))
        else:
            events.append(Event("track_lost", f"track {prev.target_mmsi} lost: patrol", 4))

    if kind == "velocity":
        v = shape_turn(cfg, p, float(c[rank]), v, own_heading_grid(cfg, own), math.hypot(own.vn_m_s, own.ve_m_s))
    lon, lat = cfg.frame.to_lonlat(p[0], p[1])
    if kind == "position":
        hlon, hlat = cfg.frame.to_lonlat(hold_xy[0], hold_xy[1])
        cmd = Command("position", 0.0, 0.0, float(hlat), float(hlon))
    else:
        vn, ve = grid_to_true(cfg.frame, lon, lat, v[0], v[1])
        true_speed = math.hypot(vn, ve)
        if true_speed > cfg.v_r_m_s:          # the cap is on TRUE speed (grid scale factor k != 1)
            vn, ve = vn * cfg.v_r_m_s / true_speed, ve * cfg.v_r_m_s / true_speed
        cmd = Command("velocity", vn, ve)
    cmd = replace(cmd, posture=posture, s_m=float(c[rank]), u_m_s=u, rank=rank + 1, n_boats=n,
                  neighbours=neighbours, target_mmsi=target, margin_m=margin_m, worst_s_m=worst_s)
    state = DecisionState(own_fresh=True, posture=posture, target_mmsi=target, ranked=order, rank=rank + 1,
                          plan=plan)
    return Decision(cmd, state, tuple(events))


class LawFunctions(NamedTuple):
    speeds_fn: SpeedsFn
    patrol_fn: PatrolFn
    margin_fn: MarginFn
    team_fn: TeamFn
    targets_fn: Callable | None


def law_functions(kind: str, region, v_r_m_s: float, v_i_m_s: float, *, delta_m: float = 0.0,
                  min_spacing_m: float = 0.0, dt_s: float = 0.1):
    """(speeds_fn, patrol_fn, margin_fn) for the law named in the team file.

    ``paper``: eq. 7/17 with the boundary layer ``delta_m``; patrol at the static
    barrier c_i = (2i - 1) L / (2n) (sec. 4.3). ``certified``: DESIGN sec. 3,
    ``dt_s`` its control step; patrol in the formation about L/2,
    c_i* = k L/2 + (1 - k) b_i, k = min(v_r / v_i, 1). The margin is the escape
    margin W (eq. 10) and its worst point. Several intruders: guidance.assign,
    ``assign_paper22`` (eq. 21-22) for the paper law, ``assign_ours`` (with its
    hysteresis on the previous plan) for the certified law.

    Returns
    -------
    LawFunctions
        ``(speeds_fn, patrol_fn, margin_fn, team_fn, targets_fn)``; pass as
        ``DecisionConfig(**law._asdict(), ...)``.
    """
    from guidance import assign as _assign
    from guidance.margin import escape_margin

    def margin_fn(c, x):
        return escape_margin(region, c, x, v_r_m_s, v_i_m_s)

    if kind == "paper":
        from guidance.paper_law import paper_law, static_barrier

        L = region.boundary.length_m

        def speeds_fn(c, x):
            return paper_law(region, c, x, v_r_m_s, v_i_m_s, delta_m=delta_m, min_spacing_m=min_spacing_m)

        def patrol_fn(n):
            return static_barrier(L, n)

        targets_fn = None
    elif kind == "certified":
        from guidance.certified import certified_law, certified_patrol_targets, certified_targets

        def speeds_fn(c, x):
            return certified_law(region, c, x, v_r_m_s, v_i_m_s, dt=dt_s)

        def patrol_fn(n):
            return certified_patrol_targets(region, n, v_r_m_s, v_i_m_s)

        def targets_fn(c, x):
            return certified_targets(region, len(c), x, v_r_m_s, v_i_m_s)
    else:
        raise ValueError(f"team.law: unknown law {kind!r} (certified | paper)")

    def team_fn(c, xs, ids, previous):
        if kind == "paper":
            plan = _assign.assign_paper22(region, c, xs, ids=ids)
        else:
            prev = previous if getattr(previous, "rule", None) == "ours" else None
            plan = _assign.assign_ours(region, c, xs, v_r_m_s, v_i_m_s, ids=ids, previous=prev)
        u = _assign.team_velocity(region, c, xs, v_r_m_s, v_i_m_s, plan, dt=dt_s, delta_m=delta_m,
                                  min_spacing_m=min_spacing_m)
        return u, plan.intruder, plan

    return LawFunctions(speeds_fn, patrol_fn, margin_fn, team_fn, targets_fn)
