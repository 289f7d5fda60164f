"""Intruder policies: the adversary suite a law is judged against (DESIGN sec. 3).

Every policy moves the intruder at most V_I, stays in R (it routes through
R's reflex vertices when the straight way leaves a non-convex R), and ends
its run on S. Policies are deterministic functions of their seed and of what
they observed (the intruder position and the boats' arc lengths at each
call); the only memory an attacker keeps is what it decided (its aim point,
its phase, its slide direction) and the previous boat positions (to see
which way a boat is heading).

``make_attacker(name, region, v_i, eps_m, rng_seed, v_r=..., dt_s=..., **params)``
returns an object with

- ``velocity(t_s, x, c_boats) -> (vx, vy)``: one scenario, one step (for an
  external actor such as the mock's intruder, called every simulated step);
- ``velocity_batch(t_s, X, C) -> V``: B scenarios at once (the batch
  simulator), X (B, 2), C (B, n), V (B, 2); ``rng_seed`` is then an array of B
  seeds.

Policies (DESIGN sec. 3):

straight
    At the first call aim at the worst point of S (argmax of g, eq. 10) and go
    straight to it at full speed: the necessity attacker. It escapes whenever
    W(t0) > eps, and with a known step it crosses S at the worst point itself
    (see ``Straight``).
greedy
    Re-aim at the current worst point at every call.
slide
    Drive to just inside S (``standoff_m``, default 0.05 m, above the foot),
    then run along S, away from the way the nearest boat is heading (if it
    is still: away from it; tie: toward the farther end), and cross as soon
    as W > eps while sliding (straight to the worst point then) or at an end
    of S. (W is not checked on the way down: that is the greedy policy.)
feint
    Aim at one end of S (``first`` = "p1" | "p2"; default: chosen by the
    seed), and switch to the other end at time ``switch_t_s`` after the
    first call, or (default) once the remaining distance to the first end
    is ``switch_fraction`` (default 0.5) of the initial one.
waypoints
    Visit ``waypoints`` [[x, y], ...] in order at V_I (the paper's a -> b -> c
    -> d), then cross at the last one (its projection on S when the last
    waypoint is not on S).
random
    A new heading every ``hold_s`` (default 1 s) drawn from the seed, plus a
    drift toward the nearest point of S of weight ``drift`` (default 0.7);
    a step that would leave R goes toward S instead.

The dynamics hunters (DESIGN sec. 3 "Real hulls": they look for the lag of
boats that cannot change speed at once; against the kinematic model they are
ordinary slides):

reverse
    Drive to just inside S ``start_m`` (default 0) from the end it will cross
    at (``end`` = "p1" | "p2"; default the one nearer its foot), slide away
    from that end until the boats' observed speed along S has stopped rising
    (a plateau: the formation is moving at full speed, ``settle_s``, default
    0.5 s, without a 1 % gain) plus ``hold_s`` (default 0), then turn back and
    run to the end: the boats, moving the wrong way at full speed, fall
    behind by the most their hull allows just as the intruder arrives (the
    way out took as long as the boats' answer to the reversal, give or take
    the turn). ``reversals`` (default 1) legs of that kind before the run home.
jink
    ``reverse`` with ``reversals`` = 3 by default: repeated reversals, each
    when the boats have answered the last one.
turn-slide
    Dive at ``dive_deg`` (default 45) to S toward the end it will cross at
    (``end``), entering the slide from a turn at full speed rather than from
    a stop, then slide to that end. With a turn-limited threat the turn is
    flown at the threat's own lateral limit (the simulators pass every
    velocity through ``guidance.hull.limit_intruder_velocity``).

Examples
--------
>>> from guidance.geometry import Region
>>> r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
>>> a = make_attacker("straight", r, 4.2, 0.0, 1, v_r=3.0, dt_s=0.1)
>>> vx, vy = a.velocity(0.0, (50.0, 50.0), [50.0])   # worst point: an end of S
>>> round(float(np.hypot(vx, vy)), 9)
4.2
>>> make_attacker("slide", r, 4.2, 0.0, 1, v_r=3.0, standof_m=1.0)
Traceback (most recent call last):
...
guidance.errors.GuidanceError: attacker 'slide': unknown parameter 'standof_m' (accepted: standoff_m)
"""

from __future__ import annotations

import math

import numpy as np

from ._kernels import u01
from .errors import GuidanceError, check_speeds
from .margin import escape_margin_batch

__all__ = ["ATTACKERS", "Attacker", "make_attacker", "attacker_parameters", "inward_normals"]

#: names of the policies, in the order the suite runs them
ATTACKERS = ("straight", "greedy", "slide", "feint", "waypoints", "random", "reverse", "jink", "turn-slide")

_STREAM_FEINT = 11
_STREAM_RANDOM = 12


def inward_normals(region) -> np.ndarray:
    """Unit normal of each edge of S pointing into R, shape (E, 2)."""
    bd = region.boundary
    left = np.column_stack([-bd.edge_units[:, 1], bd.edge_units[:, 0]])
    mids = 0.5 * (bd.vertices[:-1] + bd.vertices[1:])
    step = np.minimum(bd.edge_lengths_m, region.size_m) * 1e-4
    ok = region.contains(mids + step[:, None] * left) & ~region.contains(mids - step[:, None] * left)
    return np.where(ok[:, None], left, -left)


def _unit(D):
    d = np.hypot(D[:, 0], D[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        U = np.where(d[:, None] > 0, D / d[:, None], 0.0)
    return U, d


class Attacker:
    """A batch of B intruder policies of one kind (see the module docstring).

    Build it with :func:`make_attacker`. ``rng_seed`` is an int (B = 1) or an
    array of B seeds. The first call fixes t0 and the batch size.
    """

    name = "?"
    PARAMS: dict[str, object] = {}

    def __init__(self, region, v_i, eps_m, rng_seed, *, v_r, dt_s=None, **params):
        v_r, v_i = check_speeds(v_r, v_i, f"attacker {self.name!r}")
        if dt_s is not None and not float(dt_s) > 0:
            raise GuidanceError(f"attacker {self.name!r}: dt_s must be > 0 s (got {dt_s!r})")
        unknown = sorted(set(params) - set(self.PARAMS))
        if unknown:
            acc = ", ".join(sorted(self.PARAMS)) or "none"
            raise GuidanceError(
                f"attacker {self.name!r}: unknown parameter {unknown[0]!r} (accepted: {acc})"
            )
        self.region = region
        self.v_i = v_i
        self.v_r = v_r
        self.k = v_r / v_i
        self.eps_m = float(eps_m)
        self.dt_s = None if dt_s is None else float(dt_s)
        self.seeds = np.atleast_1d(np.asarray(rng_seed, dtype=np.int64))
        self.params = {**self.PARAMS, **params}
        self._normals = inward_normals(region)
        self._tol_m = 1e-9 * max(1.0, region.size_m)
        self._t0 = None
        self._t_last = None
        self._prev_c = None
        self._check_params()

    # -- to override -------------------------------------------------------
    def _check_params(self) -> None:
        pass

    def _start(self, t_s, X, C) -> None:
        pass

    def _target(self, t_s, X, C, dt) -> np.ndarray:
        raise NotImplementedError

    # -- public ------------------------------------------------------------
    def velocity_batch(self, t_s, X, C):
        """Velocities (B, 2) in m/s for intruders X (B, 2) against boats C (B, n) at time t_s."""
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        C = np.sort(np.asarray(C, dtype=float).reshape(X.shape[0], -1), axis=1)
        if X.shape[0] != self.seeds.size:
            if self.seeds.size == 1:
                self.seeds = np.repeat(self.seeds, X.shape[0])
            else:
                raise GuidanceError(
                    f"attacker {self.name!r}: {X.shape[0]} intruders but {self.seeds.size} seeds"
                )
        t_s = float(t_s)
        if self._t0 is None:
            self._t0 = t_s
            self._start(t_s, X, C)
        dt = self.dt_s
        if dt is None and self._t_last is not None and t_s > self._t_last:
            dt = t_s - self._t_last
        T = self._target(t_s, X, C, dt)
        self._t_last = t_s
        self._prev_c = C.copy()
        return self._toward(X, self._route(X, T), dt)

    def velocity(self, t_s, x, c_boats):
        """(vx, vy) in m/s for one intruder at x (2,) against boats at arc lengths c_boats (n,)."""
        V = self.velocity_batch(t_s, np.asarray(x, dtype=float).reshape(1, 2),
                                np.asarray(c_boats, dtype=float).reshape(1, -1))
        return float(V[0, 0]), float(V[0, 1])

    # -- helpers -----------------------------------------------------------
    def _toward(self, X, T, dt):
        """Full speed toward T; a point inside R is reached exactly within the step (speed
        capped), a point on S is driven through at full speed (the caller interpolates the
        crossing inside the step, so arriving late would hand the boats free time)."""
        U, d = _unit(T - X)
        speed = np.full(d.shape, self.v_i)
        if dt is not None:
            on_s = self.region.boundary.project(T)[1] <= self._tol_m
            speed = np.where(on_s, speed, np.minimum(speed, d / dt))
        return U * speed[:, None]

    def _worst(self, X, C):
        """(W, worst point (B, 2)); with no boats the nearest point of S."""
        bd = self.region.boundary
        if C.shape[1] == 0:
            s = bd.project(X)[0]
            return np.full(X.shape[0], np.inf), bd.point_at(s)
        W, s = escape_margin_batch(self.region, C, X, self.v_r, self.v_i)
        return W, bd.point_at(s)

    def _standoff_point(self, s_m, standoff_m):
        bd = self.region.boundary
        e = bd.edge_index(np.clip(s_m, 0.0, bd.length_m))
        return bd.point_at(s_m) + standoff_m * self._normals[e]

    def _reached(self, X, T):
        return np.hypot(*(T - X).T) <= self._tol_m

    def _route(self, X, T):
        """Next point to head for on the shortest path in R from X to T (T itself if visible)."""
        return self.region.first_turn(X, T, skip_within_m=self._tol_m)


class Straight(Attacker):
    """Straight at the worst point of t0, at full speed, crossing S at that point.

    A caller counts an intruder that ends a step within ``_tol_m`` of S as on
    S (``sim.crossing_fraction``). Coming in at a shallow angle, a full step
    can end inside that band just short of the aim, and the crossing would be
    taken there, a little early and beside the worst point. So a step that
    would end in the band short of the aim ends instead at the same distance
    but lifted clear of S (2 ``_tol_m``, along the inward normal); the next
    step drives through the aim. The detour adds (lift)^2 / (2 d) to the path,
    d the distance left to the aim; it is taken only where that is less than
    d, the error of stopping in the band.
    """

    name = "straight"

    def _start(self, t_s, X, C):
        self.aim = self._worst(X, C)[1]

    def _target(self, t_s, X, C, dt):
        return self.aim

    def _toward(self, X, T, dt):
        V = super()._toward(X, T, dt)
        if dt is None:
            return V
        step = V * dt
        P = X + step
        bd = self.region.boundary
        s_p, h_p = bd.project(P)
        left = np.hypot(*(T - X).T)
        run = np.hypot(*step.T)
        rows = np.flatnonzero((h_p <= 2.0 * self._tol_m) & (left > run)
                              & (bd.project(T)[1] <= self._tol_m))
        if rows.size == 0:
            return V
        lift = 2.0 * self._tol_m - h_p[rows]
        up = P[rows] + lift[:, None] * self._normals[bd.edge_index(s_p[rows])]
        U, _ = _unit(up - X[rows])
        Q = X[rows] + run[rows, None] * U                   # the same step length, clear of S
        detour = run[rows] + np.hypot(*(T[rows] - Q).T) - left[rows]
        ok = ((bd.project(Q)[1] > 1.5 * self._tol_m) & self.region.contains(Q)
              & (detour < left[rows] - run[rows]))
        V[rows[ok]] = (Q[ok] - X[rows[ok]]) / dt
        return V


class Greedy(Attacker):
    name = "greedy"

    def _target(self, t_s, X, C, dt):
        return self._worst(X, C)[1]


class Slide(Attacker):
    name = "slide"
    PARAMS = {"standoff_m": 0.05}

    def _check_params(self):
        so = float(self.params["standoff_m"])
        if not so > 0:
            raise GuidanceError(f"attacker 'slide': standoff_m must be > 0 m (got {so!r})")
        self.standoff_m = so

    def _start(self, t_s, X, C):
        B = X.shape[0]
        self.phase = np.zeros(B, dtype=int)        # 0 approach, 1 slide, 2 cross
        self.direction = np.zeros(B)
        self.aim = np.full((B, 2), np.nan)

    def _target(self, t_s, X, C, dt):
        bd = self.region.boundary
        L = bd.length_m
        s_here = bd.project(X)[0]
        T = self._standoff_point(s_here, self.standoff_m)
        arrived = (self.phase == 0) & self._reached(X, T)
        if arrived.any():
            self._choose_direction(np.flatnonzero(arrived), s_here, C, dt)
            self.phase[arrived] = 1
        sliding = self.phase == 1
        if sliding.any():
            W, worst = self._worst(X, C)
            go = sliding & (W > self.eps_m + 1e-9)
            self.aim[go] = worst[go]
            self.phase[go] = 2
            sliding = self.phase == 1
        if sliding.any():
            step = self.v_i * (dt if dt is not None else 1.0)
            s_next = s_here + self.direction * step
            at_end = sliding & ((s_next <= 0.0) | (s_next >= L))
            self.aim[at_end] = bd.point_at(np.where(s_next[at_end] <= 0.0, 0.0, L))
            self.phase[at_end] = 2
            sliding = self.phase == 1
            T[sliding] = self._standoff_point(s_next[sliding], self.standoff_m)
        crossing = self.phase == 2
        T[crossing] = self.aim[crossing]
        return T

    def _choose_direction(self, rows, s_here, C, dt):
        L = self.region.boundary.length_m
        for_rows = s_here[rows]
        if C.shape[1] == 0:
            self.direction[rows] = np.where(L - for_rows >= for_rows, 1.0, -1.0)
            return
        j = np.argmin(np.abs(C[rows] - for_rows[:, None]), axis=1)
        cj = C[rows, j]
        moving = np.zeros(rows.size)
        if self._prev_c is not None and self._prev_c.shape == C.shape:
            moving = C[rows, j] - self._prev_c[rows, j]
        still = np.abs(moving) <= 1e-12
        away = np.where(for_rows > cj, 1.0, np.where(for_rows < cj, -1.0,
                        np.where(L - for_rows >= for_rows, 1.0, -1.0)))
        self.direction[rows] = np.where(still, away, -np.sign(moving))


class Feint(Attacker):
    name = "feint"
    PARAMS = {"first": None, "switch_t_s": None, "switch_fraction": 0.5}

    def _check_params(self):
        first = self.params["first"]
        if first not in (None, "p1", "p2"):
            raise GuidanceError(f"attacker 'feint': first must be 'p1' or 'p2' (got {first!r})")
        st = self.params["switch_t_s"]
        if st is not None and not float(st) >= 0:
            raise GuidanceError(f"attacker 'feint': switch_t_s must be >= 0 s (got {st!r})")
        sf = float(self.params["switch_fraction"])
        if not 0.0 <= sf <= 1.0:
            raise GuidanceError(f"attacker 'feint': switch_fraction must be in [0, 1] (got {sf!r})")

    def _start(self, t_s, X, C):
        bd = self.region.boundary
        first = self.params["first"]
        if first is None:
            to_p2 = u01(self.seeds, _STREAM_FEINT, 0) >= 0.5
        else:
            to_p2 = np.full(X.shape[0], first == "p2")
        self.first = np.where(to_p2[:, None], bd.p2, bd.p1)
        self.other = np.where(to_p2[:, None], bd.p1, bd.p2)
        self.d0 = np.hypot(*(self.first - X).T)
        self.switched = np.zeros(X.shape[0], dtype=bool)

    def _target(self, t_s, X, C, dt):
        st = self.params["switch_t_s"]
        if st is not None:
            sw = np.full(X.shape[0], t_s - self._t0 >= float(st))
        else:
            sw = np.hypot(*(self.first - X).T) <= float(self.params["switch_fraction"]) * self.d0
        self.switched |= sw
        return np.where(self.switched[:, None], self.other, self.first)


class Waypoints(Attacker):
    name = "waypoints"
    PARAMS = {"waypoints": None}

    def _check_params(self):
        wp = self.params["waypoints"]
        if wp is None:
            raise GuidanceError("attacker 'waypoints': needs waypoints = [[x, y], ...]")
        try:
            pts = np.asarray(wp, dtype=float)
        except (TypeError, ValueError):
            raise GuidanceError(f"attacker 'waypoints': waypoints must be [[x, y], ...] (got {wp!r})") from None
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0 or not np.isfinite(pts).all():
            raise GuidanceError(f"attacker 'waypoints': waypoints must be [[x, y], ...] (got {wp!r})")
        inside = self.region.contains(pts)
        if not inside.all():
            i = int(np.flatnonzero(~inside)[0])
            raise GuidanceError(f"attacker 'waypoints': waypoint {i} {pts[i].tolist()} is outside R")
        bd = self.region.boundary
        s, d = bd.project(pts[-1:])
        if d[0] > self._tol_m:
            pts = np.concatenate([pts, bd.point_at(s)])
        self.path = pts

    def _start(self, t_s, X, C):
        self.index = np.zeros(X.shape[0], dtype=int)

    def _target(self, t_s, X, C, dt):
        last = self.path.shape[0] - 1
        for _ in range(self.path.shape[0]):
            T = self.path[self.index]
            adv = self._reached(X, T) & (self.index < last)
            if not adv.any():
                break
            self.index[adv] += 1
        return self.path[self.index]

    def times_at_waypoints(self):
        """Index of the waypoint each intruder is heading for (for figures)."""
        return self.index.copy()


class RandomWalk(Attacker):
    name = "random"
    PARAMS = {"hold_s": 1.0, "drift": 0.7}

    def _check_params(self):
        h = float(self.params["hold_s"])
        if not h > 0:
            raise GuidanceError(f"attacker 'random': hold_s must be > 0 s (got {h!r})")
        d = float(self.params["drift"])
        if not d > 0:
            raise GuidanceError(f"attacker 'random': drift must be > 0 (got {d!r})")

    def _target(self, t_s, X, C, dt):
        bd = self.region.boundary
        foot = bd.point_at(bd.project(X)[0])
        to_s, dist = _unit(foot - X)
        j = int(math.floor((t_s - self._t0) / float(self.params["hold_s"]) + 1e-9))
        theta = 2.0 * math.pi * u01(self.seeds, _STREAM_RANDOM, np.full(self.seeds.size, j))
        D, _ = _unit(np.column_stack([np.cos(theta), np.sin(theta)]) + float(self.params["drift"]) * to_s)
        look = self.v_i * (dt if dt is not None else 1.0)
        T = X + look * D
        bad = ~self.region.segments_inside(X, T)
        near = dist <= look
        T[bad | near] = foot[bad | near]
        return T


def _end_choice(name, end):
    if end not in (None, "p1", "p2"):
        raise GuidanceError(f"attacker {name!r}: end must be 'p1' or 'p2' (got {end!r})")
    return end


class Reverse(Attacker):
    """Slide away from the end, reverse when the boats are at full speed, run back to the end."""

    name = "reverse"
    PARAMS = {"end": None, "start_m": 0.0, "settle_s": 0.5, "hold_s": 0.0, "reversals": 1,
              "standoff_m": 0.05}

    def _check_params(self):
        p = self.params
        _end_choice(self.name, p["end"])
        for key, low in (("start_m", 0.0), ("settle_s", 0.0), ("hold_s", 0.0)):
            v = float(p[key])
            if not v >= low:
                raise GuidanceError(f"attacker {self.name!r}: {key} must be >= {low:g} (got {p[key]!r})")
        r = p["reversals"]
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 1:
            raise GuidanceError(f"attacker {self.name!r}: reversals must be an integer >= 1 (got {r!r})")
        if not float(p["standoff_m"]) > 0:
            raise GuidanceError(f"attacker {self.name!r}: standoff_m must be > 0 m (got {p['standoff_m']!r})")
        self.standoff_m = float(p["standoff_m"])

    def _start(self, t_s, X, C):
        bd = self.region.boundary
        L = bd.length_m
        B = X.shape[0]
        foot = bd.project(X)[0]
        end = self.params["end"]
        to_p1 = (foot <= 0.5 * L) if end is None else np.full(B, end == "p1")
        self.home = np.where(to_p1, 0.0, L)                      # the end it crosses at
        away = np.where(to_p1, 1.0, -1.0)                        # the first slide's direction
        self.direction = away.copy()
        s0 = np.clip(self.home + away * float(self.params["start_m"]), 0.0, L)
        self.aim_s = s0
        self.phase = np.zeros(B, dtype=int)                      # 0 approach, 1 legs, 2 home, 3 cross
        self.legs = np.zeros(B, dtype=int)
        self.best = np.zeros(B)                                  # best boat speed along the leg so far
        self.best_t = np.full(B, t_s)
        self.plateau_t = np.full(B, np.nan)

    def _boat_speed(self, C, dt):
        if self._prev_c is None or self._prev_c.shape != C.shape or not dt:
            return np.zeros(C.shape[0])
        return np.mean(C - self._prev_c, axis=1) / dt

    def _target(self, t_s, X, C, dt):
        bd = self.region.boundary
        L = bd.length_m
        s_here = bd.project(X)[0]
        T = self._standoff_point(np.where(self.phase == 0, self.aim_s, s_here), self.standoff_m)
        # at S when the next step would reach it (a turn-limited intruder never lands on a point)
        near = bd.project(X)[1] <= self.standoff_m + self.v_i * (dt or 0.0) + self._tol_m
        arrived = (self.phase == 0) & (self._reached(X, T) | near)
        self.phase[arrived] = 1
        self.best[arrived] = 0.0
        self.best_t[arrived] = t_s
        w = self._boat_speed(C, dt) * self.direction
        leg = self.phase == 1
        grew = leg & (w > 1.01 * self.best + 1e-9)
        self.best_t[grew] = t_s
        self.best = np.where(leg, np.maximum(self.best, w), self.best)
        settle = float(self.params["settle_s"])
        flat = leg & (w > 0) & (w >= 0.97 * self.best) & (t_s - self.best_t >= settle) & np.isnan(self.plateau_t)
        self.plateau_t[flat] = t_s
        turn = leg & np.isfinite(self.plateau_t) & (t_s - self.plateau_t >= float(self.params["hold_s"]) - 1e-12)
        if turn.any():
            self.direction[turn] *= -1.0
            self.legs[turn] += 1
            self.best[turn] = 0.0
            self.best_t[turn] = t_s
            self.plateau_t[turn] = np.nan
            home = turn & (self.legs >= int(self.params["reversals"]))
            self.direction[home] = np.where(self.home[home] == 0.0, -1.0, 1.0)
            self.phase[home] = 2
        moving = (self.phase == 1) | (self.phase == 2)
        step = self.v_i * (dt if dt is not None else 1.0)
        s_next = s_here + self.direction * step
        at_end = moving & ((s_next <= 0.0) | (s_next >= L))
        self.aim_s = np.where(at_end, np.where(s_next <= 0.0, 0.0, L), self.aim_s)
        self.phase[at_end] = 3
        moving = (self.phase == 1) | (self.phase == 2)
        T[moving] = self._standoff_point(s_next[moving], self.standoff_m)
        cross = self.phase == 3
        T[cross] = bd.point_at(self.aim_s[cross])
        return T


class Jink(Reverse):
    name = "jink"
    PARAMS = {**Reverse.PARAMS, "reversals": 3}


class TurnSlide(Attacker):
    """Dive to S at an angle toward the end, enter the slide at full speed, slide to the end."""

    name = "turn-slide"
    PARAMS = {"end": None, "dive_deg": 45.0, "standoff_m": 0.05}

    def _check_params(self):
        _end_choice(self.name, self.params["end"])
        d = float(self.params["dive_deg"])
        if not 0.0 < d <= 90.0:
            raise GuidanceError(f"attacker 'turn-slide': dive_deg must be in (0, 90] (got {d!r})")
        if not float(self.params["standoff_m"]) > 0:
            raise GuidanceError(f"attacker 'turn-slide': standoff_m must be > 0 m "
                                f"(got {self.params['standoff_m']!r})")
        self.standoff_m = float(self.params["standoff_m"])

    def _start(self, t_s, X, C):
        bd = self.region.boundary
        L = bd.length_m
        foot = bd.project(X)[0]
        end = self.params["end"]
        to_p1 = (foot <= 0.5 * L) if end is None else np.full(X.shape[0], end == "p1")
        self.home = np.where(to_p1, 0.0, L)
        self.direction = np.where(to_p1, -1.0, 1.0)
        self.sliding = np.zeros(X.shape[0], dtype=bool)

    def _target(self, t_s, X, C, dt):
        bd = self.region.boundary
        L = bd.length_m
        s_here, dist = bd.project(X)
        self.sliding |= dist <= self.standoff_m + self._tol_m + self.v_i * (dt or 0.0)
        ahead = dist / math.tan(math.radians(float(self.params["dive_deg"])))
        step = self.v_i * (dt if dt is not None else 1.0)
        s_aim = np.where(self.sliding, s_here + self.direction * step, s_here + self.direction * ahead)
        s_aim = np.clip(s_aim, 0.0, L)
        T = self._standoff_point(s_aim, self.standoff_m)
        home = (np.abs(s_aim - self.home) <= 1e-9) & self.sliding
        T[home] = bd.point_at(self.home[home])
        return T


_CLASSES = {c.name: c for c in (Straight, Greedy, Slide, Feint, Waypoints, RandomWalk, Reverse, Jink, TurnSlide)}


def attacker_parameters(name) -> dict:
    """The parameters policy ``name`` accepts, with their defaults (None: required or chosen by the seed)."""
    cls = _CLASSES.get(name)
    if cls is None:
        raise GuidanceError(f"attacker: unknown name {name!r} (choose from {', '.join(ATTACKERS)})")
    return dict(cls.PARAMS)


def make_attacker(name, region, v_i, eps_m=0.0, rng_seed=0, *, v_r, dt_s=None, **params):
    """Build an intruder policy by name (see the module docstring).

    Parameters
    ----------
    name : str
        One of :data:`ATTACKERS`.
    region : Region
    v_i : float
        Intruder maximum speed, m/s (the policy always moves at most this fast).
    eps_m : float
        The interception tolerance the intruder must beat (slide crosses when W > eps).
    rng_seed : int or array of int
        Seed (one scenario) or seeds (a batch, one per row).
    v_r : float
        The boats' maximum speed, m/s: the intruder's model of the team (g = beta - k alpha).
    dt_s : float, optional
        Step of the caller. Given, the intruder lands exactly on an aim point
        inside R within a step (aim points on S are driven through at full
        speed: the caller finds the crossing inside the step); omitted, it is
        inferred from successive call times.
    **params
        Policy parameters; an unknown one raises GuidanceError naming it.
    """
    cls = _CLASSES.get(name)
    if cls is None:
        raise GuidanceError(f"attacker: unknown name {name!r} (choose from {', '.join(ATTACKERS)})")
    return cls(region, v_i, eps_m, rng_seed, v_r=v_r, dt_s=dt_s, **params)
