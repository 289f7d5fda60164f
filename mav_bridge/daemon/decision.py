"""The daemon's decision step: a pure function of (own fix, team-mates, tracks, config, now).

``decide(cfg, inputs, prev)`` is what the event loop calls once per setpoint
period. It never touches a socket or a clock: ``inputs.now_s`` is given, and
every input carries the time it arrived. It returns the command to stream,
the new decision state and the events (state changes) an operator should see.

One module for the step and the functions it takes, in order, so the step reads top to
bottom; what it needs from elsewhere has its own module: the value types
(``model``), the AIS gate (``gate``), the setpoint geometry (``setpoint``).

It takes these steps (DESIGN sec. 2-4), each a function of its own:

1. :func:`own_position`: freshness. Own fix older than ``timing.own_timeout_s``:
   command ``none`` (send nothing; the autopilot's own guided timeout stops the
   boat). Own and team-mate fixes are predicted forward by their age
   (``timing.predict_input_age``).
2. :func:`mate_positions`: team-mates silent for more than ``timing.mate_timeout_s``
   leave the ranking.
3. :func:`rank_boats`, :func:`rank_events`: own and fresh team-mate positions are
   projected onto S; rank = position in arc-length order (ties by system id),
   neighbours = the adjacent fresh boats.
4. :func:`fresh_tracks`: an intruder track is predicted at constant velocity for
   at most :func:`track_fresh_s` after its last report, then dropped
   (``track_lost``). :func:`most_threatening`: of more than ``MAX_ANSWERED_TRACKS``
   (3), the 3 nearest S are answered, and :func:`capped_events` says so
   (``tracks_capped``), so a step's cost stays bounded. Tracks reach the step through the AIS plausibility gate
   (:func:`mav_bridge.daemon.gate.gate_track`; the daemon calls it on arrival).
5. Guidance. :func:`intercept_speed`: with one fresh intruder track the law gives
   the along-track speed u_i of every ranked boat; with several, the assignment
   hook (``law.team_fn``: guidance.assign, the paper's eq. 22 for the paper law,
   our contiguous-group plan for the certified law, tracks ordered by MMSI so every
   boat computes the same plan) says which intruder each boat answers and its
   speed. :func:`blind_posture`, :func:`blind_speed`: without one, after a track
   was lost beyond its hold-over, the certified law's blind posture (from where
   the boats are to the static barrier, ``guidance.blind``; its guarantee, from
   the state at the loss, in the ``track_lost`` text). :func:`patrol_speed`:
   before any track, the law's patrol posture (the static barrier c_i = (2i - 1)
   L / (2n) for the paper law; for the certified law the formation about L/2, or
   with ``[threat] detection_range_m`` the posture chosen for it, sec. 3). A law that names target points (certified:
   c_i* = k a(x) + (1 - k) b_i; ours for several intruders; every patrol posture)
   is tracked by :func:`track_target`: feed-forward of the target's motion plus a
   braking-limited pull, so a real hull stops at its target instead of
   overshooting and turning round.
6. :func:`grid_setpoint`: u_i along S's tangent plus a cross-track term, or a hold
   (:mod:`mav_bridge.daemon.setpoint`: capped at v_r, never past S's ends, never out
   of R, the aim line ``margins.standoff_m`` into the water, turns shaped so the
   hull's turning circle stays in R). A boat that should hold still gets a position
   target at its point of S: ArduPilot turns a zero velocity into "stop and face north".
   On ArduPilot the hold keeps one point while the wanted one stays within
   ``law.hold_band_m`` of it, and is only sent to a boat slower than
   ``law.hold_entry_speed_m_s``; a faster boat first brakes along S (Rover's position
   controller keeps a turning speed toward a point behind it and loops round, sec. 7).
7. :func:`target_events`: the answered intruder changed (assigned, lost).
8. :func:`true_command`: the grid velocity converted to TRUE north/east (meridian
   convergence, the frame's cached transform) with its speed capped at v_r, or
   the hold point in lat/lon.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Mapping, NamedTuple

import numpy as np

from guidance.hull import track_speed

from .gate import GateVerdict, TrackGate, gate_track
from .model import (BlindState, Command, Decision, DecisionConfig, DecisionState, Event, Fix, GateConfig,
                    HullConfig, Inputs, LastSeen, LawConfig, MarginFn, MarginsConfig, PatrolFn, SpeedsFn,
                    TargetsFn, TeamFn, TimingConfig, Track)
from .setpoint import (DEFAULT_TURN_RATE_DEG_S, aim_point, default_standoff_m, inward_normal, make_setpoint,
                       own_heading_grid, shape_turn)

__all__ = [
    # the step and its steps
    "decide", "own_position", "mate_positions", "rank_boats", "rank_events", "fresh_tracks", "PlacedTrack",
    "most_threatening", "capped_events", "MAX_ANSWERED_TRACKS",
    "intercept_speed", "Answer", "patrol_speed", "seen_track", "blind_posture", "blind_speed", "track_target",
    "hold_point", "grid_setpoint", "brake_speed", "target_events",
    "true_command", "track_fresh_s",
    # the law as callables
    "law_functions", "LawFunctions",
    # re-exported from model, gate and setpoint: what the daemon and its callers use with decide
    "DecisionConfig", "LawConfig", "HullConfig", "MarginsConfig", "TimingConfig", "GateConfig",
    "Fix", "Track", "Inputs", "Command", "DecisionState", "Event", "Decision",
    "TrackGate", "GateVerdict", "gate_track", "make_setpoint", "inward_normal", "aim_point",
    "default_standoff_m", "shape_turn", "own_heading_grid", "DEFAULT_TURN_RATE_DEG_S",
]


def decide(cfg: DecisionConfig, inputs: Inputs, prev: DecisionState | None = None) -> Decision:
    """One decision step: the steps of the module docstring, in order. Pure: same inputs, same output."""
    prev = prev or DecisionState()
    p, events = own_position(cfg, inputs, prev)
    if p is None:
        return Decision(Command("none"), replace(prev, own_fresh=False, posture="stale"), tuple(events))
    positions = {cfg.own_sysid: p, **mate_positions(cfg, inputs)}
    order, c, rank = rank_boats(cfg.region.boundary, cfg.own_sysid, positions)
    events += rank_events(prev.ranked, order, rank)
    s_m = float(c[rank])
    tracks, left_out = most_threatening(cfg, fresh_tracks(cfg, inputs))
    events += capped_events(prev.left_out, left_out, tracks)
    margin_m = worst_s = math.nan
    last_seen, blind, lost_text = prev.last_seen, None, None
    if tracks:
        answer = intercept_speed(cfg, c, rank, tracks, prev.plan)
        posture, u, hold_s, plan = "intercept", answer.u_m_s, answer.hold_s_m, answer.plan
        target = tracks[answer.answered].mmsi if answer.answered >= 0 else None
        if cfg.law.margin_fn is not None and target is not None and inputs.want_margin:
            margin_m, worst_s = (float(v) for v in cfg.law.margin_fn(c, tracks[answer.answered].xy))
        last_seen = seen_track(cfg, tracks[max(answer.answered, 0)])
    else:
        plan, target = None, None
        blind, lost_text = blind_posture(cfg, inputs.now_s, c, prev)
        if blind is not None:
            posture, (u, hold_s) = "blind", blind_speed(cfg, c, rank, blind, inputs.now_s)
        else:
            posture, (u, hold_s) = "patrol", patrol_speed(cfg, c, rank)
    hold_s = hold_point(cfg, s_m, u, hold_s, prev.hold_s_m)
    kind, v, hold_xy, u = grid_setpoint(cfg, p, s_m, u, hold_s, inputs.own)
    events += target_events(prev.target_mmsi, target, lost_text=lost_text)
    cmd = replace(true_command(cfg, p, kind, v, hold_xy), posture=posture, s_m=s_m, u_m_s=u, rank=rank + 1,
                  n_boats=len(order), neighbours=_neighbours(order, rank), target_mmsi=target,
                  margin_m=margin_m, worst_s_m=worst_s)
    state = DecisionState(own_fresh=True, posture=posture, target_mmsi=target, ranked=order, rank=rank + 1,
                          plan=plan, left_out=left_out, last_seen=last_seen, blind=blind,
                          hold_s_m=hold_s if kind == "position" else None)
    return Decision(cmd, state, tuple(events))


# -- 1, 2. freshness and positions ---------------------------------------------------------

def own_position(cfg: DecisionConfig, inputs: Inputs, prev: DecisionState):
    """Step 1: the own boat's local (x, y) now, or None when its fix is stale or cannot be placed.

    The age counts from the sample (arrival less transit; the daemon passes none for own fixes);
    the position is dead-reckoned over it (when ``timing.predict_input_age``). Events: a
    ``failsafe`` WARNING when the position goes stale or unusable after being fresh, ``position``
    when it is fresh again.

    Returns
    -------
    (p_xy (2,) or None, events : list of Event)
    """
    own, now = inputs.own, inputs.now_s
    if own is None or now - own.t_s + own.transit_s > cfg.timing.own_timeout_s:
        if not prev.own_fresh:
            return None, []
        age = "never" if own is None else f"{now - own.t_s + own.transit_s:.1f} s old"
        return None, [Event("failsafe", f"own position stale ({age}): not commanding", 4)]
    p = _try_dead_reckon(own.lon_deg, own.lat_deg, own.vn_m_s, own.ve_m_s, now - own.t_s + own.transit_s, cfg,
                         _input_age_horizon(cfg))
    if p is None:
        if not prev.own_fresh:
            return None, []
        return None, [Event("failsafe", f"own position unusable ({own.lat_deg}, {own.lon_deg}): not commanding", 4)]
    return p, ([] if prev.own_fresh else [Event("position", "own position OK")])


def mate_positions(cfg: DecisionConfig, inputs: Inputs) -> dict:
    """Step 2: local (x, y) of every team-mate heard within ``timing.mate_timeout_s`` (silence counts
    from arrival), dead-reckoned over arrival age + transit; mates that cannot be placed are left out."""
    now = inputs.now_s
    live = [(sysid, m) for sysid, m in inputs.mates.items()
            if sysid != cfg.own_sysid and now - m.t_s <= cfg.timing.mate_timeout_s]
    xy0 = _project_all(cfg, live)
    out = {}
    for k, (sysid, m) in enumerate(live):
        xy = _try_dead_reckon(m.lon_deg, m.lat_deg, m.vn_m_s, m.ve_m_s, now - m.t_s + m.transit_s, cfg,
                              _input_age_horizon(cfg), xy0=None if xy0 is None else xy0[k])
        if xy is not None:
            out[sysid] = xy
    return out


def _project_all(cfg: DecisionConfig, live: list):
    """Local (x, y) (k, 2) of the fixes of ``live`` in one projection (the per-boat cost of a big
    team), or None when one cannot be placed (each is then placed, or left out, on its own)."""
    if len(live) < 2:
        return None
    try:
        x, y = cfg.frame.to_local([m.lon_deg for _, m in live], [m.lat_deg for _, m in live])
    except (ValueError, RuntimeError, ArithmeticError):    # pyproj ProjError is a RuntimeError
        return None
    return np.column_stack([x, y])


def _input_age_horizon(cfg: DecisionConfig):
    """How far own and mate fixes are dead-reckoned: the default horizon, or not at all (0)."""
    return None if cfg.timing.predict_input_age else 0.0


def _dead_reckon(lon_deg, lat_deg, vn, ve, age_s, cfg: DecisionConfig, horizon_s: float | None = None,
                 xy0=None) -> np.ndarray:
    """Local (x, y) of a report moved on by its own velocity for min(age, horizon)
    (default horizon: ``timing.max_extrapolation_s``); ``xy0``: the report's local (x, y), if known."""
    xy = np.asarray(cfg.frame.to_local(lon_deg, lat_deg) if xy0 is None else xy0, dtype=float).reshape(2)
    dt = min(max(age_s, 0.0), cfg.timing.max_extrapolation_s if horizon_s is None else horizon_s)
    if dt > 0 and (vn or ve):
        ve_g, vn_g = cfg.frame.true_to_grid_cell(lon_deg, lat_deg, vn, ve)
        xy = xy + dt * np.array([ve_g, vn_g])
    return xy


def _try_dead_reckon(lon_deg, lat_deg, vn, ve, age_s, cfg: DecisionConfig, horizon_s: float | None = None,
                     xy0=None):
    """``_dead_reckon``, or None when the report cannot be placed in the frame (out of range)."""
    try:
        xy = _dead_reckon(lon_deg, lat_deg, vn, ve, age_s, cfg, horizon_s, xy0)
    except (ValueError, RuntimeError, ArithmeticError):    # pyproj ProjError is a RuntimeError
        return None
    return xy if bool(np.all(np.isfinite(xy))) else None


# -- 3. ranking ----------------------------------------------------------------------------

def rank_boats(boundary, own_sysid: int, positions_xy: Mapping[int, np.ndarray]):
    """Step 3: rank the fresh boats along S.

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
    by_s = sorted(range(len(ids)), key=lambda j: (float(s[j]), ids[j]))
    order = tuple(ids[j] for j in by_s)
    return order, np.asarray([float(s[j]) for j in by_s]), order.index(own_sysid)


def rank_events(prev_ranked: tuple, order: tuple, rank: int) -> list:
    """Step 3: a ``rank`` event when the ranked boats changed (own rank, who joined, who was lost).

    >>> rank_events((1, 2, 3), (1, 3), 0)[0].text
    'rank 1/2 lost 2'
    >>> rank_events((1, 3), (1, 3), 0)
    []
    """
    if order == prev_ranked:
        return []
    joined = sorted(set(order) - set(prev_ranked))
    left = sorted(set(prev_ranked) - set(order))
    parts = [f"rank {rank + 1}/{len(order)}"]
    if joined and prev_ranked:
        parts.append("joined " + ",".join(map(str, joined)))
    if left:
        parts.append("lost " + ",".join(map(str, left)))
    return [Event("rank", " ".join(parts))]


def _neighbours(order: tuple, rank: int) -> tuple:
    """(lower sysid or None, upper sysid or None): the adjacent ranked boats."""
    return (order[rank - 1] if rank > 0 else None, order[rank + 1] if rank + 1 < len(order) else None)


# -- 4. tracks -----------------------------------------------------------------------------

class PlacedTrack(NamedTuple):
    """A fresh intruder track and its local (x, y), predicted to now."""

    mmsi: int
    track: Track
    xy: np.ndarray


def track_fresh_s(cfg: DecisionConfig) -> float:
    """How long after its last report a track is used (predicted): min(track_timeout_s, track_predict_s)."""
    return min(cfg.timing.track_timeout_s, cfg.timing.track_predict_s)


def fresh_tracks(cfg: DecisionConfig, inputs: Inputs) -> list:
    """Step 4: the tracks reported within :func:`track_fresh_s`, by MMSI, each predicted at constant
    velocity over its arrival age + transit (transit only with ``timing.predict_input_age``).
    A track that cannot be placed in the frame is left out, not fatal.

    Returns
    -------
    list of PlacedTrack
    """
    now = inputs.now_s
    fresh_s = track_fresh_s(cfg)
    out = []
    for mmsi, t in sorted(inputs.tracks.items()):
        if now - t.t_s <= fresh_s:
            transit_s = t.transit_s if cfg.timing.predict_input_age else 0.0
            xy = _try_dead_reckon(t.lon_deg, t.lat_deg, t.vn_m_s, t.ve_m_s, now - t.t_s + transit_s, cfg,
                                  fresh_s + transit_s)
            if xy is not None:
                out.append(PlacedTrack(mmsi, t, xy))
    return out


#: the daemon answers at most this many intruder tracks (the cost bound of a decide call, issue 17)
MAX_ANSWERED_TRACKS = 3


def most_threatening(cfg: DecisionConfig, tracks: list, limit: int = MAX_ANSWERED_TRACKS):
    """Step 4: at most ``limit`` of the fresh tracks, the nearest S (straight line; ties by MMSI), by MMSI.

    What a decide call costs grows with the tracks it answers (the several-intruder plan prices
    every split of the team among them), so the step answers the most threatening few and says
    which it leaves out; every boat, given the same tracks, keeps the same ones.

    Returns
    -------
    (kept : list of PlacedTrack, by MMSI; left_out : tuple of int, the MMSIs not answered, ascending)
    """
    if len(tracks) <= limit:
        return tracks, ()
    dist = cfg.region.boundary.project(np.array([t.xy for t in tracks]))[1]
    order = sorted(range(len(tracks)), key=lambda j: (float(dist[j]), tracks[j].mmsi))
    keep = sorted(order[:limit])
    return [tracks[j] for j in keep], tuple(sorted(tracks[j].mmsi for j in order[limit:]))


def capped_events(prev_left_out: tuple, left_out: tuple, kept: list) -> list:
    """Step 4: a ``tracks_capped`` WARNING when the set of tracks left out changes (and when none is any more).

    >>> capped_events((), (7,), [])[0].text
    'more than 3 intruder tracks: answering the 3 nearest S (), not 7'
    >>> capped_events((7,), (7,), [])
    []
    """
    if left_out == prev_left_out:
        return []
    if not left_out:
        return [Event("tracks_capped", "every intruder track answered again")]
    answered = ",".join(str(t.mmsi) for t in kept)
    return [Event("tracks_capped", f"more than {MAX_ANSWERED_TRACKS} intruder tracks: answering the "
                  f"{MAX_ANSWERED_TRACKS} nearest S ({answered}), not {','.join(map(str, left_out))}", 4)]


# -- 5. guidance ---------------------------------------------------------------------------

class Answer(NamedTuple):
    """What the law asks of the own boat against the fresh tracks."""

    u_m_s: float                        # along-track speed
    hold_s_m: float | None              # hold at this arc length (target tracking), or None
    answered: int                       # index of the answered track in the fresh list (-1: none)
    plan: object                        # the several-intruder plan (None with one intruder)


def intercept_speed(cfg: DecisionConfig, c: np.ndarray, rank: int, tracks: list, prev_plan=None) -> Answer:
    """Step 5 with intruders: the own boat's along-track speed (and hold point) against ``tracks``.

    One track, or no ``law.team_fn``: the first track (lowest MMSI) is answered; a law with
    targets (``law.targets_fn``) has its target c_i* tracked with feed-forward of its motion
    (the target at the track dead-reckoned ``law.lookahead_s`` ahead gives dc*/dt), any
    other law gives the speed directly. Several tracks: ``law.team_fn`` plans who answers
    whom (with hysteresis on ``prev_plan``); a plan with target points is tracked, else its
    speed is taken.
    """
    s_m = float(c[rank])
    if len(tracks) == 1 or cfg.law.team_fn is None:
        return _answer_first(cfg, c, rank, s_m, tracks[0])
    xs = np.array([t.xy for t in tracks])
    ids = np.array([t.mmsi for t in tracks], dtype=np.int64)
    u_all, which, plan = cfg.law.team_fn(c, xs, ids, prev_plan)
    answered = int(np.asarray(which).reshape(-1)[rank])
    tgt_all = getattr(plan, "target_s_m", None)
    tgt = float(np.asarray(tgt_all).reshape(-1)[rank]) if tgt_all is not None else math.nan
    if math.isfinite(tgt):
        u, hold_s = track_target(cfg, s_m, tgt)
    else:
        u, hold_s = float(np.asarray(u_all, dtype=float).reshape(-1)[rank]), None
    return Answer(u, hold_s, answered, plan)


def _answer_first(cfg: DecisionConfig, c: np.ndarray, rank: int, s_m: float, placed: PlacedTrack) -> Answer:
    if cfg.law.targets_fn is None:
        u = float(np.asarray(cfg.law.speeds_fn(c, placed.xy), dtype=float).reshape(-1)[rank])
        return Answer(u, None, 0, None)
    t = placed.track
    ve_g, vn_g = cfg.frame.true_to_grid_cell(t.lon_deg, t.lat_deg, t.vn_m_s, t.ve_m_s)
    tgt = float(np.asarray(cfg.law.targets_fn(c, placed.xy)).reshape(-1)[rank])
    ahead = placed.xy + cfg.law.lookahead_s * np.array([ve_g, vn_g])
    tgt_ahead = float(np.asarray(cfg.law.targets_fn(c, ahead)).reshape(-1)[rank])
    u, hold_s = track_target(cfg, s_m, tgt, (tgt_ahead - tgt) / cfg.law.lookahead_s)
    return Answer(u, hold_s, 0, None)


def patrol_speed(cfg: DecisionConfig, c: np.ndarray, rank: int):
    """Step 5 without intruders: (u_m_s, hold_s_m or None) toward the own boat's patrol target
    (``law.patrol_fn`` for the ranked boats), tracked by :func:`track_target`."""
    targets = np.asarray(cfg.law.patrol_fn(len(c)), dtype=float).reshape(-1)
    return track_target(cfg, float(c[rank]), float(targets[rank]))


def seen_track(cfg: DecisionConfig, placed: PlacedTrack) -> LastSeen:
    """Step 5: the answered track's last report as the blind posture needs it: where it was at its sample
    time (the report's position; sampled its transit before arrival)."""
    t = placed.track
    transit_s = t.transit_s if cfg.timing.predict_input_age else 0.0
    xy = np.asarray(cfg.frame.to_local(t.lon_deg, t.lat_deg), dtype=float).reshape(2)
    return LastSeen(t.mmsi, (float(xy[0]), float(xy[1])), float(t.t_s - transit_s))


def blind_posture(cfg: DecisionConfig, now_s: float, c: np.ndarray, prev: DecisionState):
    """Step 5 without a fresh track: the blind posture (DESIGN sec. 3 "Sensing"; ``guidance.blind``).

    Once a track seen before is dropped (its hold-over, :func:`track_fresh_s`, ran out) the boats
    go from where they are to the static barrier, all arriving together, along the plan with the
    best guarantee against an intruder last seen at its last report (``law.blind_fn``). The
    guarantee is computed once, from the state at the loss (the ranked boats' arc lengths, the
    last report and its age), and goes into the ``track_lost`` text (``guarantee_m=...``). The
    posture lasts until a track is fresh again; when the number of ranked boats changes it is
    planned again from where they are. No track seen yet, or a law without a blind posture
    (``law.blind_fn`` None): the patrol posture.

    Returns
    -------
    (BlindState or None, the track_lost text or None)
    """
    seen = prev.last_seen
    if prev.blind is not None and len(prev.blind.plan.c0_m) == len(c):
        return prev.blind, None
    if seen is None or cfg.law.blind_fn is None:
        return None, None
    elapsed = max(now_s - seen.t_s, 0.0)
    g = cfg.law.blind_fn(len(c), np.asarray(seen.xy, dtype=float), np.asarray(c, dtype=float), elapsed)
    what = "lost" if prev.blind is None else f"re-planned for {len(c)} boats"
    # the head fits a STATUSTEXT (50 characters with the boat id)
    text = (f"track {seen.mmsi} {what}: blind, guarantee_m={g.value_m:.1f} (blind posture {elapsed:.1f} s after "
            f"its last report; geometric {g.geometric_m:.1f}, lag {g.lag_m:.1f}, latency {g.latency_m:.1f}; static "
            f"barrier in {g.plan.duration_s:.0f} s at up to {g.plan.speed_m_s:.1f} m/s)")
    return BlindState(seen.mmsi, g.plan, float(now_s), float(g.value_m)), text


def blind_speed(cfg: DecisionConfig, c: np.ndarray, rank: int, blind: BlindState, now_s: float):
    """Step 5 in the blind posture: (u_m_s, hold_s_m or None) toward the own boat's blind target
    (``guidance.blind.blind_targets``), its motion fed forward, tracked by :func:`track_target`."""
    from guidance.blind import blind_targets, blind_velocities

    t = now_s - blind.t_start_s
    tgt = float(np.asarray(blind_targets(blind.plan, t)).reshape(-1)[rank])
    ff = float(np.asarray(blind_velocities(blind.plan, t)).reshape(-1)[rank])
    return track_target(cfg, float(c[rank]), tgt, ff)


def track_target(cfg: DecisionConfig, s_m: float, target_s_m: float, feedforward_m_s: float = 0.0):
    """Step 5: the along-track speed that brings a boat at ``s_m`` to a (moving) target on S without overshoot.

    u = clip(u_ff + sign(e) min(|e| / tau, sqrt(2 a |e|)), -v_r, v_r), e = target - s
    (``guidance.hull.track_speed``, the rule the simulators and the dynamic certificate
    assume): feed-forward of the target's own speed, a proportional term with the
    tracking response time tau, limited by the braking profile of a hull that
    decelerates at ``hull.brake_accel_m_s2`` (so it stops at the target instead of
    overshooting by v^2 / 2a and turning round).

    Returns
    -------
    (u_m_s, hold_s_m or None)
        ``hold_s_m`` is the target when the boat should hold there (within
        ``law.hold_band_m`` of a target that moves slower than ``law.hold_speed_m_s``).
    """
    e = float(target_s_m) - float(s_m)
    u = float(track_speed(e, feedforward_m_s, cfg.v_r_m_s, cfg.hull.brake_accel_m_s2, cfg.law.tau_s))
    if abs(e) < cfg.law.hold_band_m and abs(feedforward_m_s) < cfg.law.hold_speed_m_s * 4:
        return u, float(target_s_m)
    return u, None


# -- 6. the setpoint in the grid -------------------------------------------------------------

def hold_point(cfg: DecisionConfig, s_m: float, u_m_s: float, hold_s_m=None, prev_hold_s_m=None):
    """Step 6: the arc length to hold at, or None to move.

    The hold point target tracking gave (``hold_s_m``, a target within ``law.hold_band_m`` of
    the boat): while the boat held at ``prev_hold_s_m`` last step and that point is within
    ``law.hold_band_m`` of the target, it keeps that point, so the autopilot is sent one
    position target and not a new one every period (ArduPilot Rover restarts its approach to
    every new position target and circles a creeping one, DESIGN sec. 7). The held point is
    then within the band of the target, as the hold itself is. Without a hold point from
    tracking (the paper law's speeds): F(s + u tau) when that point is within
    ``law.hold_band_m`` of s (that point moves with the boat: no hysteresis).
    """
    if hold_s_m is not None:
        if prev_hold_s_m is not None and abs(hold_s_m - prev_hold_s_m) < cfg.law.hold_band_m:
            return float(prev_hold_s_m)
        return hold_s_m
    goal = float(np.clip(s_m + u_m_s * cfg.law.tau_s, 0.0, cfg.region.boundary.length_m))
    return goal if abs(goal - s_m) < cfg.law.hold_band_m else None


def grid_setpoint(cfg: DecisionConfig, p, s_m: float, u_m_s: float, hold_s_m=None, own: Fix | None = None):
    """Step 6: the command in the local grid for along-track speed ``u_m_s`` at ``s_m``.

    A hold (position target at the aim point of ``hold_s_m``, or of :func:`hold_point`'s
    point when none is given) or a velocity (:func:`~mav_bridge.daemon.setpoint.make_setpoint`).
    A velocity is shaped for the turn (:func:`~mav_bridge.daemon.setpoint.shape_turn`) with
    the own fix's heading and speed.

    A position target goes only to a boat slower than ``law.hold_entry_speed_m_s`` (when the
    autopilot holds with one, ``hull.hold_with_position``): Rover's position controller
    keeps at least a turning speed toward a target it has not reached, so a fast boat given a
    point behind it loops round on a circle of radius v / omega, which near S reaches the
    land (measured on the SITL, DESIGN sec. 7). A faster boat is told to slow down along S
    in the direction it is moving (:func:`brake_speed`) and holds once it is slow.

    Returns
    -------
    (kind, v_grid (2,), hold_xy (2,) or None, u_m_s)
    """
    hold_s_m = hold_point(cfg, s_m, u_m_s, hold_s_m)
    if hold_s_m is not None:
        kind, v, hold_xy, _ = make_setpoint(cfg, p, s_m, 0.0, hold_s_m=hold_s_m, force_hold=True)
        u = 0.0
    else:
        kind, v, hold_xy, u = make_setpoint(cfg, p, s_m, u_m_s)
    if kind == "position" and own is not None and cfg.hull.hold_with_position:
        u_b = brake_speed(cfg, p, s_m, own)
        if u_b is not None:
            kind, v, hold_xy, u = make_setpoint(cfg, p, s_m, u_b)
    if kind == "velocity" and own is not None:
        v = shape_turn(cfg, p, s_m, v, own_heading_grid(cfg, own), math.hypot(own.vn_m_s, own.ve_m_s))
    return kind, v, hold_xy, u


def brake_speed(cfg: DecisionConfig, p, s_m: float, own: Fix):
    """Step 6: the along-track speed that slows a boat too fast to be given a position target, or None.

    None when the own speed is at most ``law.hold_entry_speed_m_s``. Otherwise half that
    speed, along S in the direction the boat moves along it (forward when it moves across
    S): the autopilot brakes at its own limit without turning, and the cross-track term of
    :func:`~mav_bridge.daemon.setpoint.make_setpoint` keeps it on the aim line.
    """
    speed = math.hypot(own.vn_m_s, own.ve_m_s)
    if not speed > cfg.law.hold_entry_speed_m_s:
        return None
    e, n = cfg.frame.true_to_grid_cell(own.lon_deg, own.lat_deg, own.vn_m_s, own.ve_m_s)
    along = float(np.dot(cfg.region.boundary.tangent_at(float(np.clip(s_m, 0.0, cfg.region.boundary.length_m))),
                         (e, n)))
    return math.copysign(0.5 * cfg.law.hold_entry_speed_m_s, along if along != 0.0 else 1.0)


# -- 7. events on the answered intruder -------------------------------------------------------

def target_events(prev_target: int | None, target: int | None, *, lost_text: str | None = None) -> list:
    """Step 7: ``assigned`` when the answered intruder changed to another, ``track_lost`` when none is left
    (its text ``lost_text`` when the blind posture took over, else "...: patrol").

    >>> [e.kind for e in target_events(None, 7)], target_events(7, 7)
    (['assigned'], [])
    """
    if target == prev_target:
        return []
    if target is not None:
        return [Event("assigned", f"intruder {target} assigned", 4)]
    return [Event("track_lost", lost_text or f"track {prev_target} lost: patrol", 4)]


# -- 8. TRUE north ----------------------------------------------------------------------------

def true_command(cfg: DecisionConfig, p, kind: str, v_grid, hold_xy) -> Command:
    """Step 8: a grid command at the own position ``p`` as the autopilot takes it.

    A hold: the hold point in lat/lon. A velocity: converted from the grid to TRUE north/east
    at the boat (the frame's cached transform), its TRUE speed capped at v_r (the grid scale
    factor differs from 1, so a grid cap is not enough)."""
    if kind == "position":
        hlon, hlat = cfg.frame.to_lonlat(hold_xy[0], hold_xy[1])
        return Command("position", 0.0, 0.0, float(hlat), float(hlon))
    lon, lat = cfg.frame.to_lonlat(p[0], p[1])
    vn, ve = cfg.frame.grid_to_true_cell(lon, lat, v_grid[0], v_grid[1])
    true_speed = math.hypot(vn, ve)
    if true_speed > cfg.v_r_m_s:
        vn, ve = vn * cfg.v_r_m_s / true_speed, ve * cfg.v_r_m_s / true_speed
    return Command("velocity", vn, ve)


# -- the law as callables ---------------------------------------------------------------------

class LawFunctions(NamedTuple):
    speeds_fn: SpeedsFn
    patrol_fn: PatrolFn
    margin_fn: MarginFn
    team_fn: TeamFn
    targets_fn: TargetsFn | None
    blind_fn: object = None
    gain_fn: object = None


def law_functions(kind: str, region, v_r_m_s: float, v_i_m_s: float, *, delta_m: float = 0.0,
                  min_spacing_m: float = 0.0, dt_s: float = 0.1, hull=None, threat=None, n_max: int = 1,
                  detection_range_m: float | None = None):
    """(speeds_fn, patrol_fn, margin_fn) for the law named in the team file.

    ``paper``: eq. 7/17 with the boundary layer ``delta_m``; patrol at the static
    barrier c_i = (2i - 1) L / (2n) (sec. 4.3). ``certified``: DESIGN sec. 3,
    ``dt_s`` its control step, tuned to the hull: c_i* = k' a(x) + (1 - k') b_i with
    k' the gain the dynamic certificate chooses for ``hull`` and ``threat``
    (``guidance.certified.gains_by_team_size``, for every team size up to ``n_max``,
    so a team that loses a boat keeps the gain for the boats left; a kinematic hull
    gives k' = k = min(v_r / v_i, 1), the untuned law); patrol in the formation about
    L/2, c_i* = k' L/2 + (1 - k') b_i, or with ``detection_range_m`` (the team file's
    ``[threat] detection_range_m``) the posture between it and the static barrier with the
    best guarantee at first detection (``guidance.blind.patrol_plan``); a track lost beyond
    its hold-over: the blind posture (``blind_fn``, ``guidance.blind.blind_guarantee``, its
    lag table computed here, once). The margin is the escape margin W (eq. 10)
    and its worst point. Several intruders: guidance.assign, ``assign_paper22``
    (eq. 21-22) for the paper law, ``assign_ours`` (with its hysteresis on the
    previous plan) for the certified law.

    Returns
    -------
    LawFunctions
        ``(speeds_fn, patrol_fn, margin_fn, team_fn, targets_fn)``; pass as
        ``LawConfig(**law._asdict(), ...)``.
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

        targets_fn = blind_fn = gain_for = None
    elif kind == "certified":
        from guidance.certified import (certified_law, certified_patrol_targets, certified_targets,
                                        gains_by_team_size, tabulated_lag_m)

        gains = gains_by_team_size(region, max(int(n_max), 1), v_r_m_s, v_i_m_s, hull, threat)
        lags = {float(g): tabulated_lag_m(region, v_r_m_s, v_i_m_s, hull, threat, float(g)) for g in np.unique(gains)}

        def gain_for(n):
            return float(gains[min(max(int(n), 1), gains.size) - 1])

        def speeds_fn(c, x):
            return certified_law(region, c, x, v_r_m_s, v_i_m_s, dt=dt_s)

        from guidance import blind as _blind
        from guidance.team import static_barrier

        patrol_gains: dict = {}

        def patrol_gain(n):
            if n not in patrol_gains:       # one dynamic certificate per team size, on first use
                patrol_gains[n] = _blind.patrol_plan(region, n, v_r_m_s, v_i_m_s, hull, threat,
                                                     detection_range_m=detection_range_m).gain
            return patrol_gains[n]

        def patrol_fn(n):
            if detection_range_m is None:
                return certified_patrol_targets(region, n, v_r_m_s, v_i_m_s, gain=gain_for(n))
            return _blind.patrol_targets(region.boundary.length_m, n, patrol_gain(min(max(int(n), 1), gains.size)))

        def targets_fn(c, x):
            return certified_targets(region, len(c), x, v_r_m_s, v_i_m_s, gain=gain_for(len(c)))

        def blind_fn(n, x0, c0, elapsed_s):
            return _blind.blind_guarantee(region, n, v_r_m_s, v_i_m_s, hull, c0_m=c0, x0=x0, elapsed_s=elapsed_s)

        if detection_range_m is not None:
            patrol_gain(gains.size)
        _blind.blind_guarantee(region, gains.size, v_r_m_s, v_i_m_s, hull,      # its lag table, now
                               c0_m=static_barrier(region.boundary.length_m, gains.size),
                               x0=region.boundary.point_at(0.0))
    else:
        raise ValueError(f"team.law: unknown law {kind!r} (certified | paper)")

    def team_fn(c, xs, ids, previous):
        if kind == "paper":
            plan = _assign.assign_paper22(region, c, xs, ids=ids)
        else:
            prev = previous if getattr(previous, "rule", None) == "ours" else None
            g = gain_for(len(c))
            plan = _assign.assign_ours(region, c, xs, v_r_m_s, v_i_m_s, ids=ids, previous=prev, gain=g,
                                       lag_m=lags[g])
        u = _assign.team_velocity(region, c, xs, v_r_m_s, v_i_m_s, plan, dt=dt_s, delta_m=delta_m,
                                  min_spacing_m=min_spacing_m)
        return u, plan.intruder, plan

    return LawFunctions(speeds_fn, patrol_fn, margin_fn, team_fn, targets_fn, blind_fn, gain_for)
