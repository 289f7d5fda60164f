"""From an along-track speed to a velocity the hull can follow without leaving the water.

The decision step (:mod:`mav_bridge.daemon.decision`) gets an along-track speed u from the law;
this module turns it into a grid velocity at the boat (DESIGN sec. 4): u along S's tangent plus
a cross-track pull toward S moved ``standoff_m`` into the water (:func:`aim_point`), capped at
v_r, never past S's ends, never out of R, with its landward part bounded for a dead daemon
(:func:`make_setpoint`), and shaped for the hull's turning circle (:func:`shape_turn`). Pure
functions of the configuration and the boat's state.
"""

from __future__ import annotations

import functools
import math
import weakref

import numpy as np
import shapely
import shapely.ops

from ..config.team import DEFAULT_TURN_RATE_DEG_S, default_standoff_m
from .model import DecisionConfig, Fix

__all__ = ["DEFAULT_TURN_RATE_DEG_S", "TURN_SPEED_FLOOR_M_S", "LANDWARD_CONE_DEG", "default_standoff_m",
           "inward_normal", "aim_point", "make_setpoint", "own_heading_grid", "shape_turn"]


def _last_value(fn):
    """One-entry memo of a pure ``fn(cfg, s_m) -> array``: one decision step asks for the same
    (cfg, s) up to four times (the aim point, the dead-man bound, the hold point, the turn). The
    same configuration object and the same s give the value computed for them, as a copy."""
    last: list = [None, None, None]             # cfg, s_m, value

    @functools.wraps(fn)
    def wrapper(cfg, s_m):
        if last[0] is cfg and last[1] == s_m:
            return last[2].copy()
        value = fn(cfg, s_m)
        last[:] = [cfg, s_m, np.array(value, copy=True)]
        return value
    return wrapper


@_last_value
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


@_last_value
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
    targets = _clear_targets(cfg.region, cfg.margins.shore_clearance_m, cfg.margins.standoff_m)
    if targets is None:
        return q
    pt = shapely.Point(float(q[0]), float(q[1]))
    if targets[0].contains(pt):
        return q
    reach = 2.0 * (cfg.margins.shore_clearance_m + cfg.margins.standoff_m) + 1e-9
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
    d = cfg.margins.standoff_m
    if d <= 0:
        return foot
    n = inward_normal(cfg, s_m)
    if not n.any():
        return foot
    for _ in range(6):
        q = foot + d * n
        # q and the way to it in R: 8 points along it (an island or a breakwater thicker than d / 8
        # between F(s) and q is seen; much cheaper than an exact segment test)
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
    if cfg.hull.deadman_s is None:
        return v
    n = inward_normal(cfg, s_m)
    if not n.any():
        return v
    d = max(0.0, float(np.dot(p - cfg.region.boundary.point_at(s_m), n)) - cfg.margins.position_error_m)
    landward = -float(np.dot(v, n))
    if landward <= 0.0:
        return v
    horizon_s = cfg.hull.deadman_s + float(np.hypot(*v)) / (2.0 * cfg.hull.brake_accel_m_s2)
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
    dt = cfg.timing.period_s
    p = np.asarray(p_xy, dtype=float).reshape(2)
    L = b.length_m
    s = float(np.clip(s_m, 0.0, L))
    u = float(np.clip(u_m_s, -cfg.v_r_m_s, cfg.v_r_m_s))
    u = float(np.clip(u, -s / dt, (L - s) / dt))          # never past S's ends
    foot = aim_point(cfg, s)
    tangent = b.tangent_at(s)
    v = u * tangent + cfg.law.cross_track_gain_per_s * (foot - p)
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
    if speed < cfg.law.hold_speed_m_s or force_hold:
        if cfg.hull.hold_with_position:
            return "position", np.zeros(2), hold_xy, 0.0
        # PX4 holds on a zero velocity: keep only the pull toward the hold point
        pull = (hold_xy - p) / cfg.law.tau_s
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
    e, n = cfg.frame.true_to_grid_cell(own.lon_deg, own.lat_deg, vn, ve)
    norm = math.hypot(e, n)
    return np.array([e / norm, n / norm]) if norm > 0 else None


def _landward_sweep_m(cfg: DecisionConfig, h, n, turn_rad: float, speed_m_s: float) -> float:
    """How far toward the land (against n) a hull at ``speed_m_s`` swings while it turns by
    ``turn_rad`` (CCW positive) from heading h, on a circle of radius r = speed / omega.

    With gamma the angle from n to the heading, the position along n is
    y(theta) = sigma r (sin(gamma0 + sigma theta) - sin(gamma0)), sigma = sign(turn),
    theta in [0, |turn|]; the sweep is max(0, -min y).
    """
    r = max(speed_m_s, 0.0) / math.radians(cfg.hull.turn_rate_deg_s)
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
    if cfg.margins.standoff_m <= 0 or heading_grid is None or speed < 1e-9:
        return v
    b = cfg.region.boundary
    p = np.asarray(p_xy, dtype=float).reshape(2)
    in_r = bool(cfg.region.contains(p))
    dist = float(np.hypot(*(p - b.point_at(s_m)))) if in_r else 0.0
    if dist > 1.5 * cfg.margins.standoff_m:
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
    room = max(0.0, dist - cfg.margins.position_error_m)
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
            # the speed whose U-turn (2 r) still fits (a hull accelerates while it turns). Known gap:
            # once less than 90 deg is left, or the boat faces the land, this cap lapses
            v_fit = max(TURN_SPEED_FLOOR_M_S, math.radians(cfg.hull.turn_rate_deg_s) * room / 2.0)
            speed = min(speed, max(v_fit, speed_now_m_s))
    if float(h @ n) < 0 and dist < 0.5 * cfg.margins.standoff_m:
        speed = max(speed * max(math.cos(err), 0.0), min(speed, TURN_SPEED_FLOOR_M_S))
    return speed * w
