"""What the boats and the intruder can physically do: the hull envelope and the threat model.

Both are plain values. ``Hull()`` and ``Threat(v_i_m_s)`` with no limits are
the kinematic model of DESIGN sec. 2-3 (speed changes and turns are instant),
and every computation that takes them reduces to the kinematic one exactly
there. The configuration (``mav_bridge.config``) holds the defaults a team
file gets when it names nothing; this module keeps none beyond "kinematic".

Hull (one boat; a team is as good as its worst boat, :func:`worst_hull`):

- ``accel_m_s2``: how fast the boat gains speed;
- ``brake_m_s2``: how fast it sheds speed (None: as ``accel_m_s2``);
- ``turn_rate_deg_s``: how fast its heading turns (a turn of radius v / omega
  at speed v); a boat reverses along S either by braking through zero or by
  turning round at speed, whichever is cheaper and has room;
- ``latency_s``: the command latency the guidance assumes (from the intruder
  report to the hull answering the setpoint).

Threat (the intruder):

- ``v_i_m_s``: its top speed;
- ``lat_accel_m_s2``: its turn limit (radius v^2 / a_lat at speed v);
- ``accel_m_s2``: how fast it changes speed (both ways).

:func:`limit_intruder_velocity` is the one turning model for an intruder with
limits: the simulators and the mock's intruder actor both pass the velocity an
attack policy wants through it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import GuidanceError

__all__ = ["Hull", "Threat", "worst_hull", "limit_intruder_velocity", "KINEMATIC", "track_speed", "along_step",
           "TRACK_TAU_S"]


def _limit(value, name: str, owner: str, *, allow_zero: bool = False) -> float:
    """A positive limit (inf allowed: no limit); a clear error otherwise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GuidanceError(f"{owner}.{name}: must be a number (got {value!r})") from None
    if math.isnan(v) or v < 0 or (v == 0 and not allow_zero):
        raise GuidanceError(f"{owner}.{name}: must be {'>= 0' if allow_zero else '> 0'} (got {value!r})")
    return v


@dataclass(frozen=True)
class Hull:
    """A boat's envelope along S; every limit defaults to none (the kinematic model)."""

    accel_m_s2: float = math.inf
    brake_m_s2: float | None = None
    turn_rate_deg_s: float = math.inf
    latency_s: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "accel_m_s2", _limit(self.accel_m_s2, "accel_m_s2", "hull"))
        brake = self.accel_m_s2 if self.brake_m_s2 is None else _limit(self.brake_m_s2, "brake_m_s2", "hull")
        object.__setattr__(self, "brake_m_s2", brake)
        object.__setattr__(self, "turn_rate_deg_s", _limit(self.turn_rate_deg_s, "turn_rate_deg_s", "hull"))
        lat = _limit(self.latency_s, "latency_s", "hull", allow_zero=True)
        if math.isinf(lat):
            raise GuidanceError(f"hull.latency_s: must be finite (got {self.latency_s!r})")
        object.__setattr__(self, "latency_s", lat)

    @property
    def kinematic(self) -> bool:
        """True when nothing limits the boat (the kinematic model of DESIGN sec. 2)."""
        return math.isinf(self.accel_m_s2) and math.isinf(self.brake_m_s2) and self.latency_s == 0.0

    @property
    def turn_rate_rad_s(self) -> float:
        return math.radians(self.turn_rate_deg_s)

    def as_dict(self) -> dict:
        def num(v):
            return None if math.isinf(v) else float(v)
        return {"accel_m_s2": num(self.accel_m_s2), "brake_m_s2": num(self.brake_m_s2),
                "turn_rate_deg_s": num(self.turn_rate_deg_s), "latency_s": float(self.latency_s)}


#: the kinematic hull (no limits)
KINEMATIC = Hull()


def worst_hull(hulls) -> Hull:
    """The envelope every boat of a team meets: the smallest of each limit, the largest latency."""
    hulls = list(hulls)
    if not hulls:
        raise GuidanceError("worst_hull: no hulls")
    return Hull(accel_m_s2=min(h.accel_m_s2 for h in hulls), brake_m_s2=min(h.brake_m_s2 for h in hulls),
                turn_rate_deg_s=min(h.turn_rate_deg_s for h in hulls),
                latency_s=max(h.latency_s for h in hulls))


@dataclass(frozen=True)
class Threat:
    """The intruder: top speed and, optionally, its turn and speed-change limits (none: kinematic)."""

    v_i_m_s: float
    lat_accel_m_s2: float = math.inf
    accel_m_s2: float = math.inf

    def __post_init__(self):
        v = _limit(self.v_i_m_s, "v_i_m_s", "threat")
        if math.isinf(v):
            raise GuidanceError(f"threat.v_i_m_s: must be finite (got {self.v_i_m_s!r})")
        object.__setattr__(self, "v_i_m_s", v)
        object.__setattr__(self, "lat_accel_m_s2", _limit(self.lat_accel_m_s2, "lat_accel_m_s2", "threat"))
        object.__setattr__(self, "accel_m_s2", _limit(self.accel_m_s2, "accel_m_s2", "threat"))

    @property
    def kinematic(self) -> bool:
        return math.isinf(self.lat_accel_m_s2) and math.isinf(self.accel_m_s2)

    @property
    def max_accel_m_s2(self) -> float:
        """The largest acceleration the intruder's velocity can have (turn and speed change at once)."""
        return math.hypot(self.lat_accel_m_s2, self.accel_m_s2) if not self.kinematic else math.inf

    def as_dict(self) -> dict:
        def num(v):
            return None if math.isinf(v) else float(v)
        return {"v_i_m_s": self.v_i_m_s, "lat_accel_m_s2": num(self.lat_accel_m_s2),
                "accel_m_s2": num(self.accel_m_s2)}


def limit_intruder_velocity(v_now, v_want, dt_s: float, threat: Threat):
    """The velocity an intruder with ``threat``'s limits reaches in ``dt_s`` toward ``v_want``.

    Vectorised over leading axes (..., 2). The speed moves toward |v_want|
    (capped at v_i) by at most ``accel_m_s2 * dt``; the heading turns toward
    v_want's by at most ``lat_accel_m_s2 / speed * dt`` (the turn of radius
    v^2 / a_lat), the shorter way round. An intruder at rest may point
    anywhere (its turn radius is zero). A kinematic threat returns v_want
    (capped at v_i) unchanged.
    """
    want = np.asarray(v_want, dtype=float)
    sp_want = np.hypot(want[..., 0], want[..., 1])
    cap = np.minimum(1.0, threat.v_i_m_s / np.maximum(sp_want, 1e-300))
    want = want * cap[..., None]
    sp_want = np.minimum(sp_want, threat.v_i_m_s)
    if threat.kinematic:
        return want
    now = np.asarray(v_now, dtype=float)
    sp_now = np.hypot(now[..., 0], now[..., 1])
    dv = threat.accel_m_s2 * dt_s
    sp = np.clip(sp_want, sp_now - dv, sp_now + dv)
    h_now = np.arctan2(now[..., 1], now[..., 0])
    h_want = np.arctan2(want[..., 1], want[..., 0])
    err = (h_want - h_now + math.pi) % (2.0 * math.pi) - math.pi
    with np.errstate(divide="ignore", invalid="ignore"):
        # turn by the mean speed over the step so that a boat gathering way can still turn
        max_turn = threat.lat_accel_m_s2 * dt_s / np.maximum(0.5 * (sp_now + sp), 1e-9)
    at_rest = sp_now < 1e-9
    turn = np.where(at_rest, err, np.clip(err, -max_turn, max_turn))
    h = np.where(at_rest & (sp_want > 0), h_want, h_now + turn)
    out = np.stack([sp * np.cos(h), sp * np.sin(h)], axis=-1)
    return out


# ----------------------------------------------------------------------------
# a boat along S: the hull's 1-D model (the simulators' and the certificate's)
# ----------------------------------------------------------------------------
#: the tracking response time of :func:`track_speed` (s), the daemon's ``law.tau_s``
TRACK_TAU_S = 0.5


def track_speed(error_m, feedforward_m_s, v_r_m_s: float, brake_m_s2: float, tau_s: float = TRACK_TAU_S):
    """The along-track speed that brings a boat onto a moving target without overshoot.

    u = clip(u_ff + sign(e) min(|e| / tau, sqrt(2 b |e|)), -v_r, v_r), e = target - boat:
    the target's own speed fed forward, plus a correction that closes the
    gap in about ``tau_s`` and never faster than the hull can brake out of
    (``brake_m_s2``: the boat arrives at the target at the target's speed).
    With an infinite braking limit the correction is e / tau. Vectorised.
    The daemon (``mav_bridge.daemon.decision.track_target``) and the
    simulators use this one rule.
    """
    e = np.asarray(error_m, dtype=float)
    mag = np.abs(e) / float(tau_s)
    if math.isfinite(brake_m_s2):
        mag = np.minimum(mag, np.sqrt(2.0 * float(brake_m_s2) * np.abs(e)))
    return np.clip(np.asarray(feedforward_m_s, dtype=float) + np.sign(e) * mag, -v_r_m_s, v_r_m_s)


def along_step(speed_m_s, heading_rad, want_m_s, dt_s: float, hull: Hull, v_max_m_s: float,
               room_m: float = math.inf):
    """One step of the hull along S: ``(speed, heading, ds)`` after ``dt_s`` toward velocity ``want_m_s``.

    The state is the boat's speed v >= 0 and its heading relative to S,
    theta in [0, pi] (0: toward P2, pi: toward P1); its velocity along S is
    v cos(theta). The cross-track part of the turn is not modelled, only the
    room it needs. Per step, as the mock's unicycle hull does:

    - theta turns toward the wanted direction (0 or pi; kept when the wanted
      speed is 0) by at most omega dt (``turn_rate_deg_s``; instantly when
      unlimited): a reversal along S is a turn at speed, its along-S velocity
      swinging through v cos(theta);
    - v moves toward |want| by at most ``accel_m_s2`` dt up and
      ``brake_m_s2`` dt down, and stays in [0, v_max];
    - a turn needs room 2 v / omega on the water side (``room_m``): with less,
      the boat brakes to omega room / 2 before it turns (with no room at all
      it brakes to rest and turns on the spot: braking through zero).

    ``ds`` is the distance along S (trapezoid of the along-S velocities).
    Vectorised over the arrays' common shape.
    """
    v = np.asarray(speed_m_s, dtype=float)
    th = np.asarray(heading_rad, dtype=float)
    want = np.asarray(want_m_s, dtype=float)
    th_want = np.where(want > 0, 0.0, np.where(want < 0, math.pi, th))
    sp_want = np.minimum(np.abs(want), v_max_m_s)
    omega = hull.turn_rate_rad_s
    turning = np.abs(th_want - th) > 1e-12
    if math.isinf(omega):
        th_new = th_want
    else:
        v_fit = omega * max(float(room_m), 0.0) / 2.0
        too_fast = turning & (v > v_fit + 1e-12)
        sp_want = np.where(too_fast, np.minimum(sp_want, v_fit), sp_want)
        step = np.clip(th_want - th, -omega * dt_s, omega * dt_s)
        th_new = np.where(too_fast, th, th + step)
    up = hull.accel_m_s2 * dt_s
    down = hull.brake_m_s2 * dt_s
    v_new = np.clip(v + np.clip(sp_want - v, -down, up), 0.0, v_max_m_s)
    ds = 0.5 * (v * np.cos(th) + v_new * np.cos(th_new)) * dt_s
    return v_new, th_new, ds
