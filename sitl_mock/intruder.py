"""The intruder actor: moves intruders with guidance's attacker policies, broadcasts AIS, judges outcomes.

One module: the actor's jobs (policy step, AIS broadcast, outcome judging) share one per-intruder
state and one clock tick.

Each intruder runs one policy from ``guidance.attackers`` (``make_attacker``)
at a fixed simulated step, in the site's local metric frame. The policy is
fed the boats' arc lengths on S, from one of two sources:

``"radio"`` (default)
    the positions the daemons publish on the team radio (GLOBAL_POSITION_INT
    heard on the actor's hub link, through the radio's faults), as an
    adversary with a scanner would. Until the first boat is heard, the actor
    uses the TRUE positions (an attacker with prior intelligence), so a
    policy is never blind at the start.
``"true"``
    the mock's TRUE boat positions (the best-informed adversary).

Limits. With a ``threat`` (``guidance.hull.Threat``: the team file's ``[threat]`` turn and
speed-change limits) the velocity a policy wants goes through ``guidance.hull.limit_intruder_velocity``
each step, the one turning model the simulators use too: the intruder turns on a radius of at
least v^2 / lat_accel_m_s2 and changes speed at most at accel_m_s2. A kinematic threat (no limits,
the default) takes the policy's velocity as it is, capped at v_i.

Every ``ais_period_s`` (0.5 s: 2 Hz) each live intruder is broadcast on the
radio as AIS_VESSEL from system id 250, component 1. When the team link is
signed (the boats share one signing key: the daemons sign their team link with
their boat's key) the actor signs AIS_VESSEL with that key, as the team's AIS
gateway would, so a signed simulation needs no ``--accept-unsigned-ais``
(:func:`team_signing_key`).

When an intruder reaches S (its step touches or crosses the line) the actor
records the outcome from the TRUE boat positions, never from what the boats
report: crossing time and point, ``s_cross_m``, the miss (curvilinear
distance along S from the crossing point to the nearest boat's projection,
DESIGN sec. 2 beta(P)) and ``intercepted`` iff miss <= eps_m, else
``escaped``. Undecided intruders at ``t_max_s`` get ``timeout``.

Fault knobs (docs/INTERFACES.md "Fault campaign"), times in simulated seconds
after each intruder set off:

``AisFaults``
    a spoof (for ``jump_duration_s`` from ``jump_at_s`` the AIS position is
    ``jump_m`` away from the TRUE one, away from S or on a fixed bearing; the
    TRUE motion is unchanged) and a stale track (no AIS from ``stale_at_s``
    on; the intruder keeps going and is judged as usual). Each intruder's
    record lists the faults that applied (``ais_faults``).
``Respawn``
    a soak: after each outcome (before ``t_max_s``) a new intruder, next
    MMSI, same policy, appears at a seeded random point of R at least
    ``min_distance_m`` from S and sets off after a uniform delay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
import shapely.ops
from shapely.geometry import LineString

from guidance.attackers import make_attacker
from guidance.hull import Threat, limit_intruder_velocity

from .dynamics import LocalTangentFrame
from .mav import Codec, mavlink2 as ml

__all__ = ["IntruderSpec", "IntruderActor", "AIS_SYSID", "AisFaults", "Respawn", "sample_spawn",
           "team_signing_key", "AIS_LINK_ID"]

AIS_SYSID = 250
AIS_COMPID = 1
#: signing link id of the AIS gateway's stream (the daemons sign their team link as link 1)
AIS_LINK_ID = 1


def team_signing_key(keys) -> bytes | None:
    """The team link's signing key from the boats' keys, or None (AIS sent unsigned).

    The daemon signs its team link with its own boat's key, so the team link is
    signed exactly when every boat has a key, and only one key can verify on
    every boat: the team key is that key when all boats share it. Mixed (some
    boats unsigned) or different keys: None.

    Examples
    --------
    >>> team_signing_key([bytes(32), bytes(32)]) == bytes(32)
    True
    >>> team_signing_key([bytes(32), None]) is None
    True
    """
    ks = list(keys)
    if not ks or any(k is None for k in ks):
        return None
    distinct = {bytes(k) for k in ks}
    return distinct.pop() if len(distinct) == 1 else None


@dataclass
class IntruderSpec:
    """One intruder: identity, start (lon_deg, lat_deg), policy name and its parameters."""

    mmsi: int
    start_lonlat: tuple[float, float]
    attacker: str = "greedy"
    params: dict = field(default_factory=dict)
    seed: int = 0


@dataclass(frozen=True)
class AisFaults:
    """AIS faults of every intruder, in simulated seconds after that intruder set off (None: off).

    ``jump_bearing_deg`` None: the spoofed position is ``jump_m`` from the TRUE one, perpendicular to S
    and away from it (seeded direction if the intruder is on S); a number: that compass bearing.
    """

    jump_at_s: float | None = None
    jump_m: float = 0.0
    jump_duration_s: float = 1.0
    jump_bearing_deg: float | None = None
    stale_at_s: float | None = None

    def __post_init__(self):
        for name in ("jump_at_s", "jump_duration_s", "stale_at_s", "jump_m"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ais {name} must be a finite number >= 0 (got {v!r})")
        if self.jump_bearing_deg is not None and not math.isfinite(self.jump_bearing_deg):
            raise ValueError(f"ais jump_bearing_deg must be finite (got {self.jump_bearing_deg!r})")


@dataclass(frozen=True)
class Respawn:
    """Soak: a new intruder after each outcome, at a random point of R >= ``min_distance_m`` from S."""

    delay_s: tuple[float, float] = (10.0, 60.0)
    min_distance_m: float = 300.0
    seed: int = 0

    def __post_init__(self):
        lo, hi = (float(v) for v in self.delay_s)
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
            raise ValueError(f"soak delay_s must be [lo, hi] with 0 <= lo <= hi seconds (got {list(self.delay_s)})")
        object.__setattr__(self, "delay_s", (lo, hi))
        if not (math.isfinite(self.min_distance_m) and self.min_distance_m >= 0):
            raise ValueError(f"soak min_distance_m must be >= 0 m (got {self.min_distance_m!r})")


def sample_spawn(region, boundary, min_distance_m: float, rng, *, tries: int = 4000) -> np.ndarray:
    """A uniform random point of R (local metres) at least ``min_distance_m`` from S (rejection sampling).

    Raises ValueError when ``tries`` draws find none (R has no such point, or almost none).
    """
    minx, miny, maxx, maxy = region.polygon.bounds
    for _ in range(max(1, tries // 200)):
        pts = np.column_stack([rng.uniform(minx, maxx, 200), rng.uniform(miny, maxy, 200)])
        ok = np.asarray(region.contains(pts), dtype=bool)
        if ok.any():
            _, d = boundary.project(pts[ok])
            good = pts[ok][np.asarray(d) >= min_distance_m]
            # strictly inside R (not on its edge), so a policy step from there is well defined
            good = good[np.asarray(shapely.contains_xy(region.polygon, good[:, 0], good[:, 1]), dtype=bool)]
            if good.size:
                return good[0].copy()
    raise ValueError(f"no point of the water region is {min_distance_m:g} m or more from S "
                     f"(found none in {tries} random draws)")


@dataclass
class _Intruder:
    spec: IntruderSpec
    policy: object
    x: np.ndarray                      # local frame, m
    v: np.ndarray = field(default_factory=lambda: np.zeros(2))
    lon_deg: float = 0.0
    lat_deg: float = 0.0
    cog_deg: float = 0.0
    speed_m_s: float = 0.0
    outcome: dict | None = None
    go_s: float | None = None          # when it sets off (None: with the world's go)
    spawn_s: float = 0.0               # when it appeared
    decided_s: float | None = None     # actor time of the outcome
    ais_sent: int = 0
    ais_faults: list = field(default_factory=list)
    jump_unit: np.ndarray | None = None


class IntruderActor:
    """Intruders on the world's clock.

    Parameters
    ----------
    specs : list of IntruderSpec
    region, boundary : guidance.Region, guidance.Boundary
        The site in its local frame.
    to_local, to_lonlat : callables
        (lon_deg, lat_deg) -> (x_m, y_m) and back, the site's frame.
    v_i_m_s, v_r_m_s, eps_m : float
        Intruder speed, the boats' speed (the policy's model of the team),
        the interception tolerance.
    true_boats : callable() -> dict id -> (lon_deg, lat_deg)
        The mock's TRUE boat positions.
    boat_sysids : dict sysid -> boat id
        To recognise the boats' GLOBAL_POSITION_INT on the radio.
    knows : "radio" | "true"
    send : callable(bytes) or None
        Puts a datagram on the radio.
    on_event : callable(str) or None
    step_s : float
        Policy step (simulated seconds).
    ais : AisFaults or None
    respawn : Respawn or None
    signing_key : bytes or None
        The team link's key (:func:`team_signing_key`): AIS_VESSEL goes out signed with it, and
        boats' positions heard on the radio must be signed with it. None: unsigned.
    threat : guidance.hull.Threat or None
        The intruder's turn and speed-change limits (its ``v_i_m_s`` is ``v_i_m_s``'s); None: kinematic.
    """

    def __init__(self, specs, *, region, boundary, to_local, to_lonlat, v_i_m_s, v_r_m_s, eps_m,
                 true_boats, boat_sysids, knows="radio", send=None, on_event=None, step_s=0.05,
                 ais_period_s=0.5, t_max_s=math.inf, ais: AisFaults | None = None,
                 respawn: Respawn | None = None, signing_key: bytes | None = None,
                 threat: Threat | None = None, detection_range_m: float | None = None):
        if knows not in ("radio", "true"):
            raise ValueError(f"intruder knows must be 'radio' or 'true' (got {knows!r})")
        self.region, self.boundary = region, boundary
        self.to_local, self.to_lonlat = to_local, to_lonlat
        self.v_i_m_s, self.v_r_m_s, self.eps_m = float(v_i_m_s), float(v_r_m_s), float(eps_m)
        lat = math.inf if threat is None else threat.lat_accel_m_s2
        acc = math.inf if threat is None else threat.accel_m_s2
        self.threat = Threat(self.v_i_m_s, lat_accel_m_s2=lat, accel_m_s2=acc)
        self.true_boats = true_boats
        self.boat_sysids = dict(boat_sysids)
        self.knows = knows
        self.send = send
        self.on_event = on_event
        self.step_s = float(step_s)
        self.ais_period_s = float(ais_period_s)
        self.t_max_s = float(t_max_s)
        # signed: boats' signed GLOBAL_POSITION_INT is verified on the way in too (a third party's
        # unsigned positions cannot steer the adversary's picture either)
        self.codec = Codec(AIS_SYSID, AIS_COMPID, key=signing_key, link_id=AIS_LINK_ID)
        self.heard: dict[str, tuple[float, float, float]] = {}   # id -> (lon, lat, t_s)
        self._t_s = 0.0
        self._acc_s = 0.0
        self._next_ais_s = 0.0
        self._moving = False
        self.ais = ais if ais is not None else AisFaults()
        #: the AIS gateway's range: an intruder farther than this from S is not reported (None: everywhere)
        self.detection_range_m = None if detection_range_m is None else float(detection_range_m)
        self.respawn = respawn
        self._rng = np.random.default_rng([0 if respawn is None else respawn.seed, 0x5EED])
        self.intruders: list[_Intruder] = []
        for spec in specs:
            self.intruders.append(self._new_intruder(spec))
        self._line = boundary.line
        self._tol_m = 1e-6 * max(1.0, boundary.length_m)

    def _new_intruder(self, spec: IntruderSpec, *, go_s: float | None = None, spawn_s: float = 0.0) -> _Intruder:
        x = np.asarray(self.to_local(*spec.start_lonlat), dtype=float).reshape(2)
        pol = make_attacker(spec.attacker, self.region, self.v_i_m_s, self.eps_m, spec.seed,
                            v_r=self.v_r_m_s, dt_s=self.step_s, **spec.params)
        return _Intruder(spec, pol, x, lon_deg=float(spec.start_lonlat[0]), lat_deg=float(spec.start_lonlat[1]),
                         go_s=go_s, spawn_s=spawn_s)

    def _respawn(self, old: _Intruder) -> None:
        """Soak: a new intruder replaces ``old`` (next MMSI, same policy and parameters)."""
        r = self.respawn
        x = sample_spawn(self.region, self.boundary, r.min_distance_m, self._rng)
        lonlat = tuple(float(a) for a in self.to_lonlat(x[0], x[1]))
        mmsi = max(it.spec.mmsi for it in self.intruders) + 1
        spec = IntruderSpec(mmsi=mmsi, start_lonlat=lonlat, attacker=old.spec.attacker, params=dict(old.spec.params),
                            seed=old.spec.seed + 7919 * len(self.intruders))
        go = self._t_s + float(self._rng.uniform(*r.delay_s))
        self.intruders.append(self._new_intruder(spec, go_s=go, spawn_s=self._t_s))
        if self.on_event is not None:
            self.on_event(f"intruder {mmsi} appears at {lonlat[0]:.6f}, {lonlat[1]:.6f} (t={self._t_s:.2f} s); "
                          f"sets off at t={go:.2f} s ({spec.attacker})")

    # ------------------------------------------------------------------ radio in
    def on_radio(self, data: bytes) -> None:
        """A datagram heard on the radio: remember boats' published positions."""
        for m in self.codec.decode(data):
            if m.get_msgId() != ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                continue
            bid = self.boat_sysids.get(m.get_srcSystem())
            if bid is not None:
                self.heard[bid] = (m.lon / 1e7, m.lat / 1e7, self._t_s)

    # ------------------------------------------------------------------ stepping
    @property
    def done(self) -> bool:
        return all(it.outcome is not None for it in self.intruders)

    def _boat_arcs(self, source: dict) -> tuple[list[str], np.ndarray]:
        ids = sorted(source)
        if not ids:
            return [], np.zeros(0)
        ll = np.array([source[i][:2] for i in ids], dtype=float)
        xy = np.column_stack(self.to_local(ll[:, 0], ll[:, 1]))
        return ids, np.asarray(self.boundary.arclength_of(xy), dtype=float).reshape(-1)

    def update(self, t_s: float, dt_s: float, *, moving: bool = True, since_s: float | None = None) -> list[dict]:
        """Advance to simulated time ``t_s``; return the outcomes decided during this call.

        With ``moving=False`` the intruders wait where they are (still broadcast on AIS);
        ``since_s`` is when they set off (default: the start of this step).
        """
        decided = []
        if moving:
            if not self._moving:
                self._moving = True
                start = t_s - dt_s if since_s is None else min(max(since_s, t_s - dt_s), t_s)
                self._t_s = start
                self._acc_s = t_s - start - dt_s     # the += below brings it to t_s - start
                for it in self.intruders:
                    if it.go_s is None:
                        it.go_s = start
                if self.on_event is not None:
                    self.on_event(f"intruders set off ({len(self.intruders)}: "
                                  + ", ".join(f"{it.spec.mmsi} {it.spec.attacker}" for it in self.intruders) + ")")
            self._acc_s += dt_s
            while self._acc_s >= self.step_s - 1e-12 and self._t_s + self.step_s <= self.t_max_s + 1e-9:
                self._acc_s -= self.step_s
                self._t_s += self.step_s
                decided += self._step()
        self._t_s = max(self._t_s, t_s - self._acc_s)
        if t_s >= self.t_max_s:
            for it in self.intruders:
                if it.outcome is None:
                    it.outcome = self._record(it, "timeout", None)
                    decided.append(it.outcome)
        if t_s + 1e-9 >= self._next_ais_s:
            self._next_ais_s = max(self._next_ais_s + self.ais_period_s, t_s)
            self._broadcast(t_s)
        return decided

    def _step(self) -> list[dict]:
        live = [it for it in self.intruders
                if it.outcome is None and it.go_s is not None and it.go_s <= self._t_s + 1e-9]
        if not live:
            return []
        source = self.true_boats() if self.knows == "true" or not self.heard else {
            k: v for k, v in self.heard.items()}
        _, c = self._boat_arcs(source)
        out = []
        for it in live:
            vx, vy = it.policy.velocity(self._t_s, it.x, c)
            v = np.array([vx, vy], dtype=float)
            if self.threat.kinematic:
                sp = float(np.hypot(*v))
                if sp > self.v_i_m_s:
                    v *= self.v_i_m_s / sp
            else:       # the threat's turn and speed-change limits (guidance.hull, the simulators' model)
                v = np.asarray(limit_intruder_velocity(it.v, v, self.step_s, self.threat), dtype=float)
            x_old = it.x
            x_new = x_old + v * self.step_s
            lon0, lat0 = it.lon_deg, it.lat_deg
            it.x, it.v = x_new, v
            lon1, lat1 = (float(a) for a in self.to_lonlat(x_new[0], x_new[1]))
            it.lon_deg, it.lat_deg = lon1, lat1
            f = LocalTangentFrame(lat0, lon0)
            dn, de = f.to_ne(lat1, lon1)
            it.speed_m_s = math.hypot(dn, de) / self.step_s
            if it.speed_m_s > 1e-6:
                it.cog_deg = math.degrees(math.atan2(de, dn)) % 360.0
            cross = self._crossing(x_old, x_new)
            if cross is not None:
                it.x = cross
                lonc, latc = (float(a) for a in self.to_lonlat(cross[0], cross[1]))
                it.lon_deg, it.lat_deg = lonc, latc
                it.outcome = self._judge(it, cross)
                out.append(it.outcome)
                if self.respawn is not None and self._t_s < self.t_max_s:
                    self._respawn(it)
        return out

    def _crossing(self, a: np.ndarray, b: np.ndarray):
        """First point of the step a->b on S (within a tolerance of 1e-6 L), or None.

        A step that grazes an end of S (the corner where S meets R's boundary) counts: the
        intersection test alone misses it by rounding.
        """
        s_b, d_b = self.boundary.project(b.reshape(1, 2))
        if float(d_b[0]) <= self._tol_m:
            return b.copy()
        if np.allclose(a, b):
            return None
        seg = LineString([a, b])
        if seg.intersects(self._line):
            pts = np.asarray(shapely.get_coordinates(seg.intersection(self._line)), dtype=float)
            if pts.size:
                j = int(np.argmin(np.hypot(pts[:, 0] - a[0], pts[:, 1] - a[1])))
                return pts[j]
        if shapely.distance(seg, self._line) <= self._tol_m:
            p_seg, _ = shapely.ops.nearest_points(seg, self._line)
            return np.asarray(p_seg.coords[0], dtype=float)
        return None

    def _judge(self, it: _Intruder, cross: np.ndarray) -> dict:
        s_cross = float(np.asarray(self.boundary.arclength_of(cross.reshape(1, 2))).reshape(-1)[0])
        ids, c = self._boat_arcs(self.true_boats())
        if ids:
            j = int(np.argmin(np.abs(c - s_cross)))
            miss, nearest = float(abs(c[j] - s_cross)), ids[j]
        else:
            miss, nearest = math.inf, None
        outcome = "intercepted" if miss <= self.eps_m else "escaped"
        return self._record(it, outcome, (s_cross, miss, nearest))

    def _record(self, it: _Intruder, outcome: str, judged) -> dict:
        it.decided_s = self._t_s
        rec = {"mmsi": it.spec.mmsi, "attacker": it.spec.attacker, "outcome": outcome,
               "t_cross_s": None, "lon_deg": None, "lat_deg": None, "s_cross_m": None,
               "miss_m": None, "nearest_boat": None, "eps_m": self.eps_m}
        if judged is not None:
            s_cross, miss, nearest = judged
            rec.update(t_cross_s=round(self._t_s, 3), lon_deg=it.lon_deg, lat_deg=it.lat_deg,
                       s_cross_m=s_cross, miss_m=miss if math.isfinite(miss) else None, nearest_boat=nearest)
        else:
            rec["t_s"] = round(self._t_s, 3)
        if self.on_event is not None:
            if judged is not None:
                self.on_event(f"intruder {it.spec.mmsi} reached S at s={rec['s_cross_m']:.1f} m, t={self._t_s:.2f} s: "
                              f"{outcome}, miss {rec['miss_m'] if rec['miss_m'] is None else round(rec['miss_m'], 2)} m "
                              f"(nearest {nearest}, eps {self.eps_m:g} m)")
            else:
                self.on_event(f"intruder {it.spec.mmsi}: {outcome} at t={self._t_s:.2f} s (not at S)")
        return rec

    # ------------------------------------------------------------------ AIS out
    def _fault_entry(self, it: _Intruder, fault: str, **fields) -> dict:
        for e in it.ais_faults:
            if e["fault"] == fault:
                return e
        e = {"fault": fault, **fields}
        it.ais_faults.append(e)
        if self.on_event is not None:
            what = (f"AIS position spoofed {fields['jump_m']:g} m towards {fields['bearing_deg']:.0f} deg until "
                    f"t={fields['end_s']:.2f} s" if fault == "jump" else "AIS stops (the track goes stale)")
            self.on_event(f"intruder {it.spec.mmsi}: {what} (fault injection, t={fields['start_s']:.2f} s)")
        return e

    def _jump_unit(self, it: _Intruder) -> np.ndarray:
        """Unit vector (local x east, y north) of the spoof: a fixed bearing, or away from S."""
        if self.ais.jump_bearing_deg is not None:
            b = math.radians(self.ais.jump_bearing_deg)
            return np.array([math.sin(b), math.cos(b)])
        s, d = self.boundary.project(it.x.reshape(1, 2))
        foot = np.asarray(self.boundary.point_at(s), dtype=float).reshape(2)
        away = it.x - foot
        n = float(np.hypot(*away))
        if n < 1e-3:
            a = float(self._rng.uniform(0.0, 2 * math.pi))
            return np.array([math.cos(a), math.sin(a)])
        return away / n

    def _ais_position(self, it: _Intruder, t_s: float) -> tuple[float, float] | None:
        """(lon_deg, lat_deg) to broadcast for ``it`` at ``t_s``, or None (stale: nothing)."""
        f = self.ais
        if self.detection_range_m is not None and \
                float(self.boundary.project(it.x.reshape(1, 2))[1][0]) > self.detection_range_m:
            return None                     # beyond the gateway's range ([threat] detection_range_m)
        if it.go_s is None or t_s < it.go_s:
            return it.lon_deg, it.lat_deg
        rel = t_s - it.go_s
        if f.stale_at_s is not None and rel >= f.stale_at_s:
            self._fault_entry(it, "stale", start_s=round(it.go_s + f.stale_at_s, 3))
            return None
        if f.jump_at_s is not None and f.jump_m > 0 and f.jump_at_s <= rel < f.jump_at_s + f.jump_duration_s:
            if it.jump_unit is None:
                it.jump_unit = self._jump_unit(it)
            u = it.jump_unit
            e = self._fault_entry(it, "jump", start_s=round(it.go_s + f.jump_at_s, 3),
                                  end_s=round(it.go_s + f.jump_at_s + f.jump_duration_s, 3), jump_m=f.jump_m,
                                  bearing_deg=round(math.degrees(math.atan2(u[0], u[1])) % 360.0, 2), reports=0)
            e["reports"] += 1
            x = it.x + f.jump_m * u
            lon, lat = self.to_lonlat(x[0], x[1])
            return float(lon), float(lat)
        return it.lon_deg, it.lat_deg

    def _broadcast(self, t_s: float | None = None) -> None:
        if self.send is None:
            return
        t_s = self._t_s if t_s is None else t_s
        flags = (ml.AIS_FLAGS_POSITION_ACCURACY | ml.AIS_FLAGS_VALID_COG | ml.AIS_FLAGS_VALID_VELOCITY
                 | ml.AIS_FLAGS_VALID_NAME)
        for k, it in enumerate(self.intruders):
            if it.outcome is not None:
                continue
            pos = self._ais_position(it, t_s)
            if pos is None:
                continue
            lon, lat = pos
            it.ais_sent += 1
            cog = int(round(it.cog_deg * 100)) % 36000
            vel = int(min(max(round(it.speed_m_s * 100), 0), 65534))
            msg = ml.MAVLink_ais_vessel_message(
                it.spec.mmsi, int(round(lat * 1e7)), int(round(lon * 1e7)), cog, cog, vel, 0,
                0, 0, 0, 0, 0, 0,                      # under way; type and dimensions unknown
                b"", f"INTRUDER{k + 1}".encode(), 0, flags)
            self.send(self.codec.encode(msg))

    def snapshot(self, linger_s: float | None = None) -> dict[str, list[float]]:
        """TRUE (lon, lat) per MMSI; with ``linger_s``, intruders decided longer ago than that are left out."""
        return {str(it.spec.mmsi): [it.lon_deg, it.lat_deg] for it in self.intruders
                if linger_s is None or it.decided_s is None or self._t_s - it.decided_s <= linger_s}

    def results(self) -> list[dict]:
        out = []
        for it in self.intruders:
            rec = dict(it.outcome) if it.outcome is not None else {
                "mmsi": it.spec.mmsi, "attacker": it.spec.attacker, "outcome": None, "t_cross_s": None,
                "lon_deg": None, "lat_deg": None, "s_cross_m": None, "miss_m": None, "nearest_boat": None,
                "eps_m": self.eps_m}
            rec["t_spawn_s"] = round(it.spawn_s, 3)
            rec["t_go_s"] = None if it.go_s is None else round(it.go_s, 3)
            rec["start_lon_deg"], rec["start_lat_deg"] = (float(a) for a in it.spec.start_lonlat)
            rec["ais_sent"] = it.ais_sent
            rec["ais_faults"] = [dict(e) for e in it.ais_faults]
            out.append(rec)
        return out
