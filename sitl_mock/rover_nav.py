"""ArduPilot Rover's GUIDED position target and boat loiter, as pure functions for the mock.

What the mock copies (read in ArduPilot Rover 4.7-dev; behaviour, not code):

Position target (``Rover/mode_guided.cpp`` ``set_desired_location`` with GUID_OPTIONS 0 ->
``AR_WPNav::set_desired_location_expect_fast_update`` and ``update_psc_input_shaping``;
``AR_PosControl::input_pos_target`` and ``update``)
    A *carrot* (the position controller's shaped target) starts at the boat's stopping point with
    the boat's velocity when the navigator was not running (``set_origin_and_destination_to_stopping_point``,
    ``AR_PosControl::init``), else it carries on. Each step it is moved toward the destination by
    a square-root controller on its distance (gain ``0.5 * jerk / accel``, limit ``0.5 * accel``,
    speed at most WP_SPEED, ``shape_pos_vel_accel_xy``) whose velocity it follows with an acceleration
    of at most ``a = min(ATC_ACCEL_MAX, ATC_DECEL_MAX or ATC_ACCEL_MAX, ATC_TURN_MAX_G g)``
    (``shape_vel_accel_xy``: square-root controller on the velocity error, gain ``jerk / a``; when the
    part along the wanted velocity dominates, the part across it is held to ``a / sqrt 2`` and the along
    part to what is left of ``a``). That acceleration is itself *jerk-limited* (``shape_accel_xy``): it
    moves toward the wanted one at most ``jerk`` per second, jerk = WP_JERK or, 0 as here,
    ``min(ATC_ACCEL_MAX, ATC_DECEL_MAX)``. So a fast boat given a point behind starts braking only
    gradually (a second to reach 1 m/s^2) and runs on as far as SITL's: 40-42 m from 8 m/s where the
    mock without the jerk limit ran 33-37 m (``bench_sitl.py loop``). The boat follows the carrot: velocity target
    = square-root controller on the carrot's offset (PSC_POS_P 0.2) + the carrot's velocity, at most
    WP_SPEED; the acceleration target = PSC_VEL_P (1.0) x velocity error + the carrot's acceleration.
    Its forward part gives the speed and its lateral part the turn rate (lateral accel / speed, the
    speed at least 1 m/s, ``AR_AttitudeControl::get_turn_rate_from_lat_accel``, both limited by
    ATC_TURN_MAX_G). While the carrot moves, the speed is at least the *turn speed*
    ``min(|velocity target|, sqrt(ATC_TURN_MAX_G g * 0.5 * TURN_RADIUS))`` forward: a boat given a
    point behind it does not stop and turn on the spot but loops round at that speed. The target is
    reached when the carrot is within 1 cm of it and the boat within WP_RADIUS of the carrot.
Loiter, boats (``Rover/mode_loiter.cpp`` ``_enter`` / ``update``, LOIT_TYPE 0)
    The destination is the stopping point when the loiter starts (``AR_WPNav::get_stopping_location``:
    ``v^2 / (2 decel)`` ahead along the ground velocity), the desired heading the boat's heading.
    Within LOIT_RADIUS of it the speed goes to 0 and the heading is kept (the water current then
    moves the boat); outside, speed ``min((d - LOIT_RADIUS) * LOIT_SPEED_GAIN, WP_SPEED)`` on the
    bearing to it, in reverse (heading + 180 deg) when that bearing is more than 90 deg off the bow
    (LOIT_TYPE 0; 2: always in reverse), scaled by ``1 - 0.5 * min(|heading error| / 90 deg, 1)``.
    Rover's GUIDED uses this loiter for boats on entry, once a position target is reached, and when
    a velocity target is not renewed for 3 s (``ModeGuided::update``: ``start_loiter``).

Positions are metres north/east of the boat's tangent frame, velocities m/s true north/east, the
heading radians clockwise from north; nothing here reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .dynamics import Command, wrap_pi

__all__ = ["GRAVITY_M_S2", "NavParams", "Carrot", "sqrt_controller", "start_carrot", "approach",
           "stopping_point", "Loiter", "start_loiter", "loiter_command", "turn_speed_min_m_s"]

GRAVITY_M_S2 = 9.80665
#: ArduPilot Rover's defaults for what the mock's ArduPilot flavour adds as parameters
POS_P = 0.2                 # PSC_POS_P
VEL_P = 1.0                 # PSC_VEL_P
STEER_SPEED_MIN_M_S = 1.0   # get_turn_rate_from_lat_accel: speeds below this count as this
REACHED_CARROT_M = 0.01     # update_psc_input_shaping: the carrot is at the destination
CORNER_ACCEL_RATIO = 1.0 / math.sqrt(2.0)   # shape_vel_accel_xy: the share of accel_max kept across the velocity


@dataclass(frozen=True, slots=True)
class NavParams:
    """The Rover parameters the approach and the loiter read (ArduPilot names in the comments)."""

    wp_speed_m_s: float                 # WP_SPEED
    accel_m_s2: float                   # min(ATC_ACCEL_MAX, ATC_DECEL_MAX or ATC_ACCEL_MAX)
    turn_max_g: float = 0.6             # ATC_TURN_MAX_G
    turn_radius_m: float = 0.9          # TURN_RADIUS
    wp_radius_m: float = 2.0            # WP_RADIUS
    loit_radius_m: float = 2.0          # LOIT_RADIUS
    loit_speed_gain: float = 0.5        # LOIT_SPEED_GAIN
    loit_type: int = 0                  # LOIT_TYPE: 0 forward or reverse, 1 bow, 2 stern toward the point
    decel_m_s2: float | None = None     # stopping distance's deceleration (None: accel_m_s2)

    @property
    def lat_accel_max_m_s2(self) -> float:
        """ATC_TURN_MAX_G in m/s^2 (at least 0.1 g, as ``get_turn_lat_accel_max``)."""
        return max(self.turn_max_g, 0.1) * GRAVITY_M_S2

    @property
    def carrot_accel_m_s2(self) -> float:
        return max(1e-3, min(self.accel_m_s2, self.lat_accel_max_m_s2))


def turn_speed_min_m_s(p: NavParams) -> float:
    """The least forward speed while the carrot moves: ``sqrt(lat_accel_max * 0.5 * TURN_RADIUS)``.

    >>> round(turn_speed_min_m_s(NavParams(wp_speed_m_s=8.0, accel_m_s2=1.0)), 3)   # Rover's defaults
    1.627
    """
    return math.sqrt(max(p.lat_accel_max_m_s2 * 0.5 * p.turn_radius_m, 0.0))


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt_s: float) -> float:
    """The square-root controller of ArduPilot's ``AP_Math/control.cpp``: ``p * error`` near zero,
    ``sqrt(2 lim (|e| - lim / (2 p^2)))`` beyond ``lim / p^2``, and never more than ``|error| / dt``.

    >>> sqrt_controller(1.0, 0.5, 0.5, 0.05), round(sqrt_controller(10.0, 0.5, 0.5, 0.05), 4)
    (0.5, 3.0)
    """
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error)
    else:
        linear = second_ord_lim / (p * p)
        if abs(error) > linear:
            rate = math.copysign(math.sqrt(2.0 * second_ord_lim * (abs(error) - linear / 2.0)), error)
        else:
            rate = error * p
    if dt_s > 0.0:
        lim = abs(error) / dt_s
        rate = min(max(rate, -lim), lim)
    return rate


def _sqrt2(en: float, ee: float, p: float, lim: float, dt_s: float) -> tuple[float, float]:
    d = math.hypot(en, ee)
    if d <= 0.0:
        return 0.0, 0.0
    k = sqrt_controller(d, p, lim, dt_s) / d
    return en * k, ee * k


def _limit(vn: float, ve: float, cap: float) -> tuple[float, float]:
    n = math.hypot(vn, ve)
    if n > cap > 0.0:
        return vn * cap / n, ve * cap / n
    return vn, ve


@dataclass(frozen=True, slots=True)
class Carrot:
    """The position controller's shaped target: where it is, how fast it moves, its acceleration."""

    north_m: float
    east_m: float
    vn_m_s: float = 0.0
    ve_m_s: float = 0.0
    an_m_s2: float = 0.0
    ae_m_s2: float = 0.0


def stopping_point(north_m: float, east_m: float, vn_m_s: float, ve_m_s: float, decel_m_s2: float) -> tuple[float, float]:
    """Where a boat moving over ground at (vn, ve) stops at ``decel_m_s2``: ``v^2 / (2 decel)`` ahead.

    >>> stopping_point(0.0, 0.0, 4.0, 0.0, 1.0)
    (8.0, 0.0)
    """
    v = math.hypot(vn_m_s, ve_m_s)
    if v <= 0.0 or decel_m_s2 <= 0.0:
        return north_m, east_m
    d = 0.5 * v * v / decel_m_s2
    return north_m + vn_m_s / v * d, east_m + ve_m_s / v * d


def start_carrot(north_m: float, east_m: float, vn_m_s: float, ve_m_s: float) -> Carrot:
    """The carrot of a navigator that was not running: at the boat, with its ground velocity
    (``AR_PosControl::init``; the destination's origin is the stopping point, which the carrot's
    own deceleration reaches)."""
    return Carrot(north_m, east_m, vn_m_s, ve_m_s)


def _shape_carrot(c: Carrot, dest: tuple[float, float], p: NavParams, dt_s: float) -> Carrot:
    """One step of ``input_pos_target``: move the carrot with its velocity and acceleration, then
    choose its new acceleration toward the square-root velocity to the destination."""
    n = c.north_m + c.vn_m_s * dt_s + 0.5 * c.an_m_s2 * dt_s * dt_s
    e = c.east_m + c.ve_m_s * dt_s + 0.5 * c.ae_m_s2 * dt_s * dt_s
    vn, ve = c.vn_m_s + c.an_m_s2 * dt_s, c.ve_m_s + c.ae_m_s2 * dt_s
    a = p.carrot_accel_m_s2
    jerk = max(p.accel_m_s2, 1e-3)                  # WP_JERK 0: the jerk limit is min(ATC_ACCEL_MAX, ATC_DECEL_MAX)
    kpv, kpa = 0.5 * jerk / a, jerk / a
    wn, we = _sqrt2(dest[0] - n, dest[1] - e, kpv, 0.5 * a, dt_s)
    wn, we = _limit(wn, we, p.wp_speed_m_s)
    an, ae = _sqrt2(wn - vn, we - ve, kpa, jerk, dt_s)
    w = math.hypot(wn, we)
    if w <= 0.0:
        an, ae = _limit(an, ae, a)
    else:
        un, ue = wn / w, we / w                     # along the wanted velocity, and across it
        along = an * un + ae * ue
        cn, ce = an - along * un, ae - along * ue
        if along * along <= cn * cn + ce * ce:
            an, ae = _limit(an, ae, a)
        else:
            cn, ce = _limit(cn, ce, CORNER_ACCEL_RATIO * a)
            along_max = math.sqrt(max(a * a - cn * cn - ce * ce, 0.0))
            along = min(max(along, -along_max), along_max)
            an, ae = cn + along * un, ce + along * ue
    # the acceleration itself moves toward that at most ``jerk`` per second (``shape_accel_xy``)
    dn, de = _limit(an - c.an_m_s2, ae - c.ae_m_s2, jerk * dt_s)
    return Carrot(n, e, vn, ve, c.an_m_s2 + dn, c.ae_m_s2 + de)


def approach(carrot: Carrot, dest: tuple[float, float], north_m: float, east_m: float, heading_rad: float,
             speed_m_s: float, vn_m_s: float, ve_m_s: float, p: NavParams, dt_s: float) -> tuple[Carrot, Command, bool]:
    """One step of the GUIDED position-target approach (module docstring).

    ``(north_m, east_m, heading_rad, speed_m_s)`` is the boat (its signed speed through the water),
    ``(vn_m_s, ve_m_s)`` its velocity over ground. Returns the new carrot, the hull command (speed and
    turn rate) and whether the target is reached.

    A boat at 8 m/s heading north given a point 30 m behind it keeps moving forward at the turn speed
    or more and turns, rather than stopping on the spot:

    >>> p = NavParams(wp_speed_m_s=8.0, accel_m_s2=1.0)
    >>> c = start_carrot(0.0, 0.0, 8.0, 0.0)
    >>> c, cmd, reached = approach(c, (-30.0, 0.0), 0.0, 0.0, 0.0, 8.0, 8.0, 0.0, p, 0.05)
    >>> cmd.speed_m_s >= turn_speed_min_m_s(p), reached
    (True, False)
    """
    c = _shape_carrot(carrot, dest, p, dt_s)
    en, ee = c.north_m - north_m, c.east_m - east_m
    cap = p.wp_speed_m_s
    tn, te = _sqrt2(en, ee, POS_P, p.carrot_accel_m_s2, dt_s)
    tn, te = _limit(tn, te, cap)
    tn, te = _limit(tn + c.vn_m_s, te + c.ve_m_s, cap)
    stopping = c.vn_m_s == 0.0 and c.ve_m_s == 0.0
    an = VEL_P * (tn - vn_m_s) + c.an_m_s2
    ae = VEL_P * (te - ve_m_s) + c.ae_m_s2
    ch, sh = math.cos(heading_rad), math.sin(heading_rad)
    fwd = tn * ch + te * sh
    if not stopping:
        fwd = max(min(math.hypot(tn, te), turn_speed_min_m_s(p)), fwd)
    lat_max = p.lat_accel_max_m_s2
    lat = 0.0 if stopping else min(max(-an * sh + ae * ch, -lat_max), lat_max)
    v = speed_m_s if abs(speed_m_s) >= STEER_SPEED_MIN_M_S else math.copysign(STEER_SPEED_MIN_M_S, speed_m_s or 1.0)
    rate = lat / v
    rate_max = max(lat_max / max(abs(speed_m_s), STEER_SPEED_MIN_M_S), math.radians(1.0))
    rate = min(max(rate, -rate_max), rate_max)
    reached = (math.hypot(dest[0] - c.north_m, dest[1] - c.east_m) < REACHED_CARROT_M
               and math.hypot(en, ee) < p.wp_radius_m)
    return c, Command(speed_m_s=min(fwd, cap), turn_rate_rad_s=rate), reached


@dataclass(frozen=True, slots=True)
class Loiter:
    """A boat's loiter: the point it keeps to and its desired heading."""

    north_m: float
    east_m: float
    heading_rad: float


def start_loiter(north_m: float, east_m: float, heading_rad: float, vn_m_s: float, ve_m_s: float,
                 p: NavParams) -> Loiter:
    """Loiter at the stopping point, heading kept (``ModeLoiter::_enter``)."""
    decel = p.decel_m_s2 if p.decel_m_s2 and p.decel_m_s2 > 0 else p.accel_m_s2
    n, e = stopping_point(north_m, east_m, vn_m_s, ve_m_s, decel)
    return Loiter(n, e, heading_rad)


def loiter_command(lo: Loiter, north_m: float, east_m: float, heading_rad: float, p: NavParams) -> tuple[Loiter, Command]:
    """One step of a boat's loiter (``ModeLoiter::update``, no sail): returns the loiter (its desired
    heading updated) and the hull command.

    >>> p = NavParams(wp_speed_m_s=8.0, accel_m_s2=1.0)
    >>> lo = Loiter(0.0, 0.0, 0.0)
    >>> loiter_command(lo, 1.0, 1.0, 0.0, p)[1].speed_m_s                 # within LOIT_RADIUS: stop
    0.0
    >>> round(loiter_command(lo, 6.0, 0.0, 0.0, p)[1].speed_m_s, 3)       # 6 m ahead of it: point behind
    -2.0
    """
    dn, de = lo.north_m - north_m, lo.east_m - east_m
    d = math.hypot(dn, de)
    if d <= p.loit_radius_m:
        return lo, Command(speed_m_s=0.0, heading_rad=lo.heading_rad)
    speed = min((d - p.loit_radius_m) * p.loit_speed_gain, p.wp_speed_m_s)
    yaw = math.atan2(de, dn)
    err = wrap_pi(yaw - heading_rad)
    if (abs(err) > math.pi / 2 and p.loit_type == 0) or p.loit_type == 2:
        yaw = wrap_pi(yaw + math.pi)
        err = wrap_pi(yaw - heading_rad)
        speed = -speed
    speed *= 1.0 - min(abs(err) / (math.pi / 2), 1.0) * 0.5
    lo = Loiter(lo.north_m, lo.east_m, yaw)
    return lo, Command(speed_m_s=speed, heading_rad=yaw)
