"""Boat dynamics for the mock autopilot: a unicycle with speed, acceleration and turn-rate limits.

``step(state, command, dt_s, params) -> state`` is pure: no clock, no
randomness, no I/O (STYLE: one abstract step on simulated time). Positions
are kept as metres north/east of a local tangent frame and exposed as WGS 84
latitude/longitude through it; velocities are true north/east in m/s.

Model (per step of length ``dt_s``):

- the heading turns toward the commanded heading by at most
  ``omega * dt_s`` (shortest way round), where ``omega`` is
  ``max_turn_rate_deg_s``, or with a lateral-acceleration limit
  ``min(max_turn_rate_deg_s, lat_accel_max_m_s2 / |v|)`` at the speed ``v``
  the step starts from (the turn a hull with a g limit makes: ArduPilot
  Rover's ATC_TURN_MAX_G, ``AR_AttitudeControl::get_turn_rate_from_lat_accel``);
  a boat may turn at any speed, including zero (a simplification: the
  ArduPilot boat does turn on the spot to face north when told to stop,
  DESIGN sec. 7);
- the signed speed along the heading moves toward the commanded speed at
  most at the acceleration ``a(|v|)`` while its magnitude grows and at most
  at the braking ``b(|v|)`` while it shrinks (through zero: braking to zero,
  then accelerating), and stays in ``[-max_reverse_speed_m_s, max_speed_m_s]``.
  ``a`` is ``max_accel_m_s2`` at rest and falls (or rises) linearly to
  ``accel_at_top_speed_m_s2`` at ``max_speed_m_s`` (constant when that is
  None); ``b`` likewise from ``max_brake_m_s2`` to ``brake_at_top_speed_m_s2``.
  With a profile the ramp is integrated exactly within the step
  (``dm/dt = r0 + c m``: exponential), so the result does not depend on
  how a time span is cut into steps;
- the position moves with the mean of the old and new water velocity plus
  the water current ``(current_north_m_s, current_east_m_s)``.

GPS noise is not in ``step``: ``GpsNoise`` (seeded) perturbs what the
autopilot reports, never the true state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["LocalTangentFrame", "BoatParams", "BoatState", "Command", "step", "GpsNoise",
           "wrap_pi"]

# WGS 84
_A_M = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _ecef(lat_deg: float, lon_deg: float, h_m: float = 0.0) -> tuple[float, float, float]:
    la, lo = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl = math.sin(la), math.cos(la)
    n = _A_M / math.sqrt(1.0 - _E2 * sl * sl)
    return ((n + h_m) * cl * math.cos(lo), (n + h_m) * cl * math.sin(lo), (n * (1.0 - _E2) + h_m) * sl)


def _geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """ECEF -> (lat_deg, lon_deg, h_m); fixed-point iteration, converged to < 1e-12 rad near the surface."""
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - _E2))
    h = 0.0
    for _ in range(6):
        sl = math.sin(lat)
        n = _A_M / math.sqrt(1.0 - _E2 * sl * sl)
        h = p / math.cos(lat) - n if abs(lat) < 1.4 else z / sl - n * (1.0 - _E2)
        lat = math.atan2(z, p * (1.0 - _E2 * n / (n + h)))
    return math.degrees(lat), math.degrees(lon), h


@dataclass(frozen=True, slots=True)
class LocalTangentFrame:
    """The local tangent plane (north/east) at (``lat0_deg``, ``lon0_deg``) on the WGS 84 ellipsoid.

    A point of the ellipsoid maps to the north/east components of its ECEF
    offset from the origin (the ENU frame, up dropped); the inverse puts the
    plane point back on the ellipsoid along the local vertical. Distances in
    the plane agree with the geodesic to better than 1e-6 relative within
    5 km of the origin, at any latitude.

    Examples
    --------
    >>> f = LocalTangentFrame(-33.83, 151.30)
    >>> lat, lon = f.to_latlon(1000.0, -250.0)
    >>> n, e = f.to_ne(lat, lon)
    >>> round(n, 6), round(e, 6)
    (1000.0, -250.0)
    """

    lat0_deg: float
    lon0_deg: float

    def _basis(self):
        la, lo = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        sla, cla, slo, clo = math.sin(la), math.cos(la), math.sin(lo), math.cos(lo)
        east = (-slo, clo, 0.0)
        north = (-sla * clo, -sla * slo, cla)
        up = (cla * clo, cla * slo, sla)
        return _ecef(self.lat0_deg, self.lon0_deg), east, north, up

    def to_ne(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north_m, east_m) of a WGS 84 point (on the ellipsoid)."""
        o, east, north, _ = self._basis()
        x, y, z = _ecef(lat_deg, lon_deg)
        d = (x - o[0], y - o[1], z - o[2])
        return (d[0] * north[0] + d[1] * north[1] + d[2] * north[2],
                d[0] * east[0] + d[1] * east[1] + d[2] * east[2])

    def to_latlon(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of the ellipsoid point whose tangent-plane position is (north_m, east_m)."""
        o, east, north, up = self._basis()
        u = 0.0
        for _ in range(4):
            p = [o[i] + north_m * north[i] + east_m * east[i] + u * up[i] for i in range(3)]
            lat, lon, h = _geodetic(*p)
            if abs(h) < 1e-9:
                break
            u -= h
        return lat, (lon + 180.0) % 360.0 - 180.0


@dataclass(frozen=True, slots=True)
class BoatParams:
    """Limits of one mock hull. The hull's own numbers have no defaults here: the world builds them
    from the team file (``sitl_mock.teamfile.boat_params``: the boat's ``[[boat]]`` / ``[team]`` hull,
    ``mav_bridge.config.boat_hull``), so the mock's boats are the boats the guidance assumes."""

    max_speed_m_s: float                  # hull top speed, forward
    max_accel_m_s2: float                 # how fast the speed grows in magnitude, m/s^2
    max_turn_rate_deg_s: float            # |d heading / dt|
    max_brake_m_s2: float | None = None   # how fast the speed shrinks in magnitude, m/s^2 (None: max_accel_m_s2)
    max_reverse_speed_m_s: float = 1.0    # only used when a setpoint with yaw asks for reverse
    arrive_radius_m: float = 1.0          # a position target closer than this is reached
    current_north_m_s: float = 0.0        # water current, true north
    current_east_m_s: float = 0.0         # water current, true east
    #: turn limit from a lateral acceleration, m/s^2: |turn rate| <= lat_accel_max_m_s2 / |v| (None: no limit)
    lat_accel_max_m_s2: float | None = None
    #: acceleration at max_speed_m_s, m/s^2 (linear in |v| from max_accel_m_s2 at rest; None: constant)
    accel_at_top_speed_m_s2: float | None = None
    #: braking at max_speed_m_s, m/s^2 (linear in |v| from max_brake_m_s2 at rest; None: constant)
    brake_at_top_speed_m_s2: float | None = None

    def __post_init__(self):
        for name in ("max_speed_m_s", "max_accel_m_s2", "max_turn_rate_deg_s", "arrive_radius_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"BoatParams.{name} must be a finite number > 0 (got {v!r})")
        if self.max_brake_m_s2 is None:
            object.__setattr__(self, "max_brake_m_s2", self.max_accel_m_s2)
        elif not (math.isfinite(self.max_brake_m_s2) and self.max_brake_m_s2 > 0):
            raise ValueError(f"BoatParams.max_brake_m_s2 must be a finite number > 0 (got {self.max_brake_m_s2!r})")
        if not (math.isfinite(self.max_reverse_speed_m_s) and self.max_reverse_speed_m_s >= 0):
            raise ValueError(f"BoatParams.max_reverse_speed_m_s must be >= 0 (got {self.max_reverse_speed_m_s!r})")
        for name in ("lat_accel_max_m_s2", "accel_at_top_speed_m_s2", "brake_at_top_speed_m_s2"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"BoatParams.{name} must be None or a finite number > 0 (got {v!r})")

    def accel_at(self, speed_m_s: float) -> float:
        """The acceleration limit a(|v|), m/s^2, at the speed ``speed_m_s`` (either sign)."""
        return _profile(self.max_accel_m_s2, self.accel_at_top_speed_m_s2, self.max_speed_m_s, speed_m_s)

    def brake_at(self, speed_m_s: float) -> float:
        """The braking limit b(|v|), m/s^2, at the speed ``speed_m_s`` (either sign)."""
        return _profile(self.max_brake_m_s2, self.brake_at_top_speed_m_s2, self.max_speed_m_s, speed_m_s)

    def turn_rate_limit_deg_s(self, speed_m_s: float) -> float:
        """The turn-rate limit at the speed ``speed_m_s``, deg/s: ``max_turn_rate_deg_s``, or with a
        lateral-acceleration limit ``min(max_turn_rate_deg_s, degrees(lat_accel_max_m_s2 / |v|))``.

        >>> p = BoatParams(max_speed_m_s=10.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=53.0,
        ...                lat_accel_max_m_s2=5.1)
        >>> round(p.turn_rate_limit_deg_s(2.0), 1), round(p.turn_rate_limit_deg_s(10.0), 1)
        (53.0, 29.2)
        """
        v = abs(speed_m_s)
        if self.lat_accel_max_m_s2 is None or v * math.radians(self.max_turn_rate_deg_s) <= self.lat_accel_max_m_s2:
            return self.max_turn_rate_deg_s
        return math.degrees(self.lat_accel_max_m_s2 / v)


def _profile(at_rest: float, at_top: float | None, top_speed_m_s: float, speed_m_s: float) -> float:
    """A limit linear in |v| from ``at_rest`` (v = 0) to ``at_top`` (|v| >= ``top_speed_m_s``)."""
    if at_top is None:
        return at_rest
    return at_rest + (at_top - at_rest) * min(abs(speed_m_s) / top_speed_m_s, 1.0)


@dataclass(frozen=True, slots=True)
class BoatState:
    """True state of a boat."""

    frame: LocalTangentFrame
    north_m: float = 0.0          # m north of the frame origin
    east_m: float = 0.0           # m east of the frame origin
    heading_rad: float = 0.0      # true heading, clockwise from north, in [-pi, pi)
    speed_m_s: float = 0.0        # signed speed through the water along the heading (< 0: reverse)
    turn_rate_rad_s: float = 0.0  # heading rate of the last step
    t_s: float = 0.0              # simulated time of this state

    @property
    def lat_deg(self) -> float:
        return self.frame.to_latlon(self.north_m, self.east_m)[0]

    @property
    def lon_deg(self) -> float:
        return self.frame.to_latlon(self.north_m, self.east_m)[1]

    def velocity_ne(self, params: BoatParams | None = None) -> tuple[float, float]:
        """Velocity over ground (north_m_s, east_m_s), including the water current."""
        cn = params.current_north_m_s if params else 0.0
        ce = params.current_east_m_s if params else 0.0
        return (self.speed_m_s * math.cos(self.heading_rad) + cn,
                self.speed_m_s * math.sin(self.heading_rad) + ce)

    @classmethod
    def at(cls, lat_deg: float, lon_deg: float, heading_deg: float = 0.0,
           frame: LocalTangentFrame | None = None) -> "BoatState":
        """A boat at rest at a WGS 84 point (its own frame unless one is given)."""
        frame = frame or LocalTangentFrame(lat_deg, lon_deg)
        n, e = frame.to_ne(lat_deg, lon_deg)
        return cls(frame=frame, north_m=n, east_m=e, heading_rad=wrap_pi(math.radians(heading_deg)))


@dataclass(frozen=True, slots=True)
class Command:
    """What the autopilot asks of the hull.

    ``speed_m_s`` is the signed speed wanted along ``heading_rad`` (None:
    keep the current heading, or turn at ``turn_rate_rad_s`` if given). With a target (``target_north_m``,
    ``target_east_m``), the boat steers to it at up to ``speed_m_s`` (or the
    hull's maximum when that is 0), slows so it can stop at the arrival
    radius, and holds there.
    """

    speed_m_s: float = 0.0
    heading_rad: float | None = None
    turn_rate_rad_s: float | None = None      # instead of a heading: turn at this rate (limited)
    target_north_m: float | None = None
    target_east_m: float | None = None

    @property
    def has_target(self) -> bool:
        return self.target_north_m is not None and self.target_east_m is not None


STOP = Command()


def _toward(value: float, goal: float, max_delta: float) -> float:
    d = goal - value
    if d > max_delta:
        return value + max_delta
    if d < -max_delta:
        return value - max_delta
    return goal


def _speed_toward(speed: float, goal: float, accel_m_s2: float, brake_m_s2: float, dt_s: float) -> float:
    """The signed speed after ``dt_s`` toward ``goal``: its magnitude shrinks at most at the brake
    limit and grows at most at the acceleration limit (a reversal brakes to zero first)."""
    if accel_m_s2 == brake_m_s2:
        return _toward(speed, goal, accel_m_s2 * dt_s)
    if goal == speed:
        return goal
    if speed != 0.0 and (goal * speed <= 0.0 or abs(goal) < abs(speed)):      # shedding speed
        slowed = _toward(speed, 0.0 if goal * speed <= 0.0 else goal, brake_m_s2 * dt_s)
        if slowed != 0.0 or goal == 0.0:
            return slowed
        used_s = abs(speed) / brake_m_s2              # reached zero within the step: gather way the rest
        return _toward(0.0, goal, accel_m_s2 * (dt_s - used_s))
    return _toward(speed, goal, accel_m_s2 * dt_s)


def _ramp(m0: float, goal: float, at_rest: float, at_top: float, top_speed_m_s: float,
          dt_s: float) -> tuple[float, float]:
    """Move the speed magnitude ``m0`` toward ``goal`` for at most ``dt_s`` at the rate
    ``r(m) = at_rest + c * min(m, top)`` (``c = (at_top - at_rest) / top``), integrated exactly:
    below the top speed ``dr/dt = +-c r``, so ``r`` (and ``m``) move exponentially; above it the rate
    is constant. Returns (new magnitude, seconds used; less than ``dt_s`` when ``goal`` was reached).
    """
    c = (at_top - at_rest) / top_speed_m_s
    m, left = m0, dt_s

    def rate(x):
        return at_rest + c * min(x, top_speed_m_s)

    if goal > m:                                    # speeding up
        if m < top_speed_m_s:
            x = min(goal, top_speed_m_s)
            t = (x - m) / at_rest if c == 0.0 else math.log1p(c * (x - m) / rate(m)) / c
            if t >= left:
                m += rate(m) * (left * (1.0 if c == 0.0 else math.expm1(c * left) / (c * left)))
                return min(m, x), dt_s
            m, left = x, left - t
        if m < goal:                                # above the profile's top speed: constant rate
            t = (goal - m) / at_top
            if t >= left:
                return m + at_top * left, dt_s
            m, left = goal, left - t
        return m, dt_s - left
    if m > top_speed_m_s:                           # slowing down, above the top speed first
        x = max(goal, top_speed_m_s)
        t = (m - x) / at_top
        if t >= left:
            return m - at_top * left, dt_s
        m, left = x, left - t
    if m > goal:
        t = (m - goal) / at_rest if c == 0.0 else -math.log1p(-c * (m - goal) / rate(m)) / c
        if t >= left:
            m -= rate(m) * (left * (1.0 if c == 0.0 else -math.expm1(-c * left) / (c * left)))
            return max(m, goal), dt_s
        m, left = goal, left - t
    return m, dt_s - left


def _speed_toward_profile(speed: float, goal: float, params: BoatParams, dt_s: float) -> float:
    """``_speed_toward`` with the speed-dependent limits of ``params`` (``accel_at`` / ``brake_at``)."""
    if goal == speed:
        return goal
    top = params.max_speed_m_s
    a0, a1 = params.max_accel_m_s2, params.accel_at_top_speed_m_s2 or params.max_accel_m_s2
    b0, b1 = params.max_brake_m_s2, params.brake_at_top_speed_m_s2 or params.max_brake_m_s2
    left = dt_s
    if speed != 0.0 and (goal * speed <= 0.0 or abs(goal) < abs(speed)):      # shedding speed
        keep = 0.0 if goal * speed <= 0.0 else abs(goal)
        m, used = _ramp(abs(speed), keep, b0, b1, top, left)
        if m > keep or keep > 0.0 or goal == 0.0:
            return math.copysign(m, speed)
        left -= used                                # reached zero within the step: gather way the rest
        speed = 0.0
    m, _ = _ramp(abs(speed), abs(goal), a0, a1, top, left)
    return math.copysign(m, goal)


def step(state: BoatState, command: Command, dt_s: float, params: BoatParams) -> BoatState:
    """Advance the boat by ``dt_s`` seconds under ``command``; pure.

    Parameters
    ----------
    state : BoatState
    command : Command
    dt_s : float
        Step length in seconds (>= 0; 0 returns the state unchanged). Steps
        of 0.05 s or less keep the integration error below a centimetre per
        second of motion.
    params : BoatParams

    Returns
    -------
    BoatState
        The new state, ``t_s`` advanced by ``dt_s``.

    Examples
    --------
    >>> p = BoatParams(max_speed_m_s=10.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0)
    >>> s = BoatState.at(-33.83, 151.30)
    >>> for _ in range(100):
    ...     s = step(s, Command(speed_m_s=3.0, heading_rad=0.0), 0.1, p)
    >>> round(s.speed_m_s, 6), round(s.north_m, 3)     # 3 s to reach 3 m/s at 1 m/s^2
    (3.0, 25.5)
    """
    if dt_s <= 0.0:
        return state
    want_speed = command.speed_m_s
    want_heading = state.heading_rad if command.heading_rad is None else command.heading_rad
    if command.has_target:
        dn = command.target_north_m - state.north_m
        de = command.target_east_m - state.east_m
        dist = math.hypot(dn, de)
        cap = command.speed_m_s if command.speed_m_s > 0 else params.max_speed_m_s
        if dist <= params.arrive_radius_m:
            want_speed = 0.0
        else:
            want_heading = math.atan2(de, dn)
            # slow so the boat can stop at the arrival radius
            stop_speed = math.sqrt(2.0 * params.max_brake_m_s2 * (dist - params.arrive_radius_m))
            want_speed = min(cap, stop_speed)
            # do not drive at full speed while pointing away from the target
            err = abs(wrap_pi(want_heading - state.heading_rad))
            want_speed *= max(0.0, math.cos(err))
    want_speed = min(max(want_speed, -params.max_reverse_speed_m_s), params.max_speed_m_s)
    max_turn = math.radians(params.turn_rate_limit_deg_s(state.speed_m_s)) * dt_s
    if command.turn_rate_rad_s is not None and command.heading_rad is None and not command.has_target:
        err = command.turn_rate_rad_s * dt_s
    else:
        err = wrap_pi(want_heading - state.heading_rad)
    turn = min(max(err, -max_turn), max_turn)
    heading = wrap_pi(state.heading_rad + turn)
    if params.accel_at_top_speed_m_s2 is None and params.brake_at_top_speed_m_s2 is None:
        speed = _speed_toward(state.speed_m_s, want_speed, params.max_accel_m_s2, params.max_brake_m_s2, dt_s)
    else:
        speed = _speed_toward_profile(state.speed_m_s, want_speed, params, dt_s)
    vn0, ve0 = state.speed_m_s * math.cos(state.heading_rad), state.speed_m_s * math.sin(state.heading_rad)
    vn1, ve1 = speed * math.cos(heading), speed * math.sin(heading)
    north = state.north_m + (0.5 * (vn0 + vn1) + params.current_north_m_s) * dt_s
    east = state.east_m + (0.5 * (ve0 + ve1) + params.current_east_m_s) * dt_s
    return replace(state, north_m=north, east_m=east, heading_rad=heading, speed_m_s=speed,
                   turn_rate_rad_s=turn / dt_s, t_s=state.t_s + dt_s)


class GpsNoise:
    """Seeded GPS error: a first-order Gauss-Markov process per axis.

    The error has standard deviation ``sigma_m`` per axis and correlation
    time ``tau_s`` (real receivers wander slowly rather than jump). With
    ``sigma_m = 0`` it is always zero. The same seed and the same sequence
    of ``sample`` calls give the same errors.

    Examples
    --------
    >>> a, b = GpsNoise(2.0, seed=7), GpsNoise(2.0, seed=7)
    >>> [a.sample(0.1) for _ in range(3)] == [b.sample(0.1) for _ in range(3)]
    True
    """

    def __init__(self, sigma_m: float = 0.0, *, seed: int = 0, tau_s: float = 10.0):
        if not (math.isfinite(sigma_m) and sigma_m >= 0):
            raise ValueError(f"GPS noise sigma_m must be >= 0 (got {sigma_m!r})")
        if not tau_s > 0:
            raise ValueError(f"GPS noise tau_s must be > 0 (got {tau_s!r})")
        self.sigma_m = float(sigma_m)
        self.tau_s = float(tau_s)
        self._rng = np.random.default_rng(seed)
        self._err = self._rng.normal(0.0, self.sigma_m, 2) if self.sigma_m > 0 else np.zeros(2)

    def sample(self, dt_s: float) -> tuple[float, float]:
        """Advance the error by ``dt_s`` and return (north_err_m, east_err_m)."""
        if self.sigma_m > 0 and dt_s > 0:
            phi = math.exp(-dt_s / self.tau_s)
            self._err = phi * self._err + self._rng.normal(0.0, self.sigma_m * math.sqrt(1 - phi * phi), 2)
        return float(self._err[0]), float(self._err[1])
