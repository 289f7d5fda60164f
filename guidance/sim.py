"""A fast kinematic simulator for laws against intruder policies (DESIGN sec. 2-3).

One module, a little over 500 lines, because its two entry points share the
result types, the input checks, the law dispatch, the starting postures and
the bounds; the step they both take is ``guidance.kinematics.step``.

Model (``guidance.kinematics``, shared with ``guidance.multisim``): fixed step
dt; boats along S at most V_R, intruders in R at most V_I, both acting on the
state at the start of the step; an intruder stops where its straight path
within the step reaches S, and the boats are interpolated to that instant.

Outcome per intruder: ``intercepted`` if some boat is within eps of the
crossing point along S at that instant (Definition 1: |c(x) - c_i| <= eps),
``escaped`` otherwise, ``timeout`` if it has not reached S by t_max. The miss
is the curvilinear distance from the crossing point to the nearest boat.

Discretisation. Against a continuous-time guarantee G (the certificate) the
simulated miss can exceed G by at most (V_I + V_R) dt: within one step the
intruder moves at most V_I dt and each boat lags its target by at most V_R dt.

Two entry points:

- :func:`simulate`: one scenario, one or more intruders, full trajectories;
  the laws are the single-scenario references (``paper_law``,
  ``certified_law``, the static barrier).
- :func:`simulate_batch`: B scenarios (seeds) with one intruder each, every
  step vectorised over the batch with numpy (no Python loop over scenarios);
  outcomes only. The tests check that both agree seed by seed.

Randomness. A seed drives (a) the intruder start when it is drawn at random
(uniform in R, :func:`random_start`) and (b) the policies' own choices (feint
end, random headings), through counter-based random numbers: scenario ``seed``
gets the same numbers alone or in any batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .assign import team_velocity
from .attackers import ATTACKERS, make_attacker
from .certified import certificate, dynamic_certificate, formation_targets, threat_point
from .errors import GuidanceError
from .hull import along_step, limit_intruder_velocity, track_speed
from .kinematics import (check_run, crossing_fraction, crossings_at_start, random_start, step,
                         step_count)
from .team import static_barrier

__all__ = [
    "LAWS",
    "IntruderOutcome",
    "SimResult",
    "BatchResult",
    "simulate",
    "simulate_batch",
    "random_start",
    "crossing_fraction",
    "initial_boats",
]

#: laws the simulator knows
LAWS = ("paper", "certified", "static")


# ----------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class IntruderOutcome:
    """What happened to one intruder (all lengths in metres, times in seconds).

    ``margin_t0_m`` is W at t0 (eq. 10) against the whole team;
    ``certificate_m`` the certified law's eps* for this team (DESIGN sec. 3,
    from formation); ``bound_m`` the bound that applies to this run's law from
    this run's start: certificate + initial formation error for ``certified``,
    L / (2n) + initial error for ``static``, None for ``paper`` (no guarantee).
    """

    outcome: str                 #: intercepted | escaped | timeout
    miss_m: float | None         #: curvilinear distance crossing point -> nearest boat
    t_cross_s: float | None
    s_cross_m: float | None
    x_cross_m: tuple | None      #: crossing point (x, y)
    nearest_boat: int | None     #: 0-based rank of the nearest boat at the crossing
    margin_t0_m: float
    certificate_m: float
    bound_m: float | None
    #: the dynamic certificate for the run's hull and threat (== certificate_m for a kinematic hull)
    certificate_dynamic_m: float | None = None

    def as_dict(self) -> dict:
        return {
            "outcome": self.outcome,
            "miss_m": self.miss_m,
            "t_cross_s": self.t_cross_s,
            "s_cross_m": self.s_cross_m,
            "margin_t0_m": self.margin_t0_m,
            "certificate_m": self.certificate_m,
            "certificate_dynamic_m": self.certificate_dynamic_m,
            "bound_m": self.bound_m,
            "nearest_boat": self.nearest_boat,
        }


@dataclass(frozen=True)
class SimResult:
    """One simulated scenario: per-intruder outcomes and the trajectories.

    Trajectories are sampled every step: ``t_s`` (T,), ``boats_s_m`` (T, n)
    arc lengths, ``boats_u_m_s`` (T, n) commands applied from that sample,
    ``intruders_xy_m`` (T, m, 2) (an intruder stays at its crossing point
    once it has crossed).
    """

    law: str
    attackers: tuple
    dt_s: float
    eps_m: float
    outcomes: tuple
    t_s: np.ndarray
    boats_s_m: np.ndarray
    boats_u_m_s: np.ndarray
    intruders_xy_m: np.ndarray
    policies: tuple = field(default=(), repr=False)


@dataclass(frozen=True)
class BatchResult:
    """B scenarios, one intruder each: arrays of shape (B,) (NaN where not applicable)."""

    law: str
    attacker: str
    seeds: np.ndarray
    outcome: np.ndarray          #: str array: intercepted | escaped | timeout
    miss_m: np.ndarray
    t_cross_s: np.ndarray
    s_cross_m: np.ndarray
    margin_t0_m: np.ndarray
    bound_m: np.ndarray
    certificate_m: float
    start_xy_m: np.ndarray       #: (B, 2)
    steps: int                   #: steps run (the batch stops when every row is done)
    certificate_dynamic_m: float | None = None   #: for the run's hull and threat (see simulate)
    gain: float | None = None    #: the certified law's k' (None for the other laws)

    def records(self) -> list[dict]:
        """One JSON-ready dict per seed."""
        out = []
        for i in range(self.seeds.size):
            def num(a):
                v = float(a[i])
                return None if math.isnan(v) else v
            out.append({
                "seed": int(self.seeds[i]),
                "outcome": str(self.outcome[i]),
                "miss_m": num(self.miss_m),
                "t_cross_s": num(self.t_cross_s),
                "s_cross_m": num(self.s_cross_m),
                "margin_t0_m": num(self.margin_t0_m),
                "certificate_m": self.certificate_m,
                "certificate_dynamic_m": self.certificate_dynamic_m,
                "bound_m": num(self.bound_m),
                "start_m": [float(self.start_xy_m[i, 0]), float(self.start_xy_m[i, 1])],
            })
        return out


# ----------------------------------------------------------------------------
# laws: single-scenario and batch versions
# ----------------------------------------------------------------------------
def _check_common(law, v_r, v_i, dt_s, t_max_s, eps_m):
    """The law's name, then (v_r, v_i, dt_s, t_max_s, eps_m) as checked floats."""
    if law not in LAWS:
        raise GuidanceError(f"law: unknown {law!r} (choose from {', '.join(LAWS)})")
    return check_run(v_r, v_i, dt_s, t_max_s, eps_m)


def initial_boats(region, n, boats_start, v_r, v_i, x0, gain=None):
    """The boats' arc lengths (n,) at t0 for a named posture or given arc lengths (see ``simulate``)."""
    return _boats_start(region, n, boats_start, v_r, v_i, np.asarray(x0, dtype=float).reshape(1, 2), gain)[0]


def _boats_start(region, n, boats_start, v_r, v_i, X0, gain=None):
    """Initial arc lengths (B, n) for intruders X0 (B, 2); the formations use the gain k' (None: k)."""
    L = region.boundary.length_m
    B = X0.shape[0]
    k = min(v_r / v_i, 1.0) if gain is None else float(gain)
    if isinstance(boats_start, str):
        if n is None:
            raise GuidanceError("team: n is needed when boats start at a named posture")
        if boats_start == "static":
            return np.broadcast_to(static_barrier(L, n), (B, n)).copy()
        if boats_start == "patrol":
            return np.broadcast_to(formation_targets(L, n, k, 0.5 * L), (B, n)).copy()
        if boats_start == "formation":
            return formation_targets(L, n, k, _threat_batch(region, X0))
        raise GuidanceError(f"team.start: unknown posture {boats_start!r} "
                            "(choose static, patrol, formation or give arc lengths)")
    c = np.asarray(boats_start, dtype=float).reshape(-1)
    if n is not None and c.size != n:
        raise GuidanceError(f"team.start: {c.size} arc lengths for n = {n} boats")
    if c.size == 0 or not np.isfinite(c).all():
        raise GuidanceError(f"team.start: needs finite arc lengths (got {c.tolist()})")
    if np.any(np.diff(c) < 0):
        raise GuidanceError(f"team.start: arc lengths must be sorted from P1 (got {c.tolist()})")
    if c[0] < 0 or c[-1] > L:
        raise GuidanceError(f"team.start: arc lengths must lie in [0, {L:.6g}] m (got {c.tolist()})")
    return np.broadcast_to(c, (B, c.size)).copy()


def _threat_batch(region, X):
    return threat_point(region, X)            # vectorised over rows, any R


class _Law:
    """Law dispatch: ``single(c, x)`` for one team/intruder, ``batch(C, X)`` vectorised."""

    def __init__(self, region, law, v_r, v_i, dt_s, delta_m, min_spacing_m, gain=None):
        self.region = region
        self.law = law
        self.v_r = float(v_r)
        self.v_i = float(v_i)
        self.dt = float(dt_s)
        self.delta_m = float(delta_m)
        self.min_spacing_m = float(min_spacing_m)
        self.L = region.boundary.length_m
        self.k = min(self.v_r / self.v_i, 1.0)
        self.gain = self.k if gain is None else float(gain)

    def _toward(self, target, c):
        return np.clip((target - c) / self.dt, -self.v_r, self.v_r)

    def single(self, c, x):
        if self.law == "static":
            return self._toward(static_barrier(self.L, c.size), c)
        if self.law == "certified":
            if self.gain != self.k:
                return self.batch(c[None], np.asarray(x, dtype=float).reshape(1, 2))[0]
            from .certified import certified_law
            return certified_law(self.region, c, x, self.v_r, self.v_i, dt=self.dt)
        from .paper_law import paper_law
        return np.asarray(paper_law(self.region, c, x, self.v_r, self.v_i,
                                    delta_m=self.delta_m, min_spacing_m=self.min_spacing_m), dtype=float)

    def batch(self, C, X):
        n = C.shape[1]
        if self.law == "static":
            return self._toward(static_barrier(self.L, n)[None], C)
        if self.law == "certified":
            target = formation_targets(self.L, n, self.gain, _threat_batch(self.region, X))
            return self._toward(target, C)
        from .paper_law import paper_law_batch
        return np.asarray(paper_law_batch(self.region, C, X, self.v_r, self.v_i,
                                          delta_m=self.delta_m, min_spacing_m=self.min_spacing_m), dtype=float)


class _Motion:
    """How the boats move in a step: the kinematic model, or through the hull (DESIGN sec. 3 "Real hulls").

    Kinematic hull (None or no limits): the law's speeds are the boats' speeds
    (``guidance.kinematics.step``), exactly as without a hull. Otherwise every
    boat has a speed and a heading along S (``guidance.hull.along_step``); the
    certified and static laws give target points, tracked with
    ``guidance.hull.track_speed`` (feed-forward of the target's motion, from the
    intruder's velocity), the paper law gives the wanted speed directly; the
    law sees the intruder ``hull.latency_s`` late (rounded to whole steps).
    ``commands`` returns the boats' mean along-S velocity over the step, which
    ``step`` integrates.
    """

    def __init__(self, region, lawf, hull, n, B, dt_s, heading_rad, room_m):
        self.region, self.lawf, self.hull = region, lawf, hull
        self.kinematic = hull is None or hull.kinematic
        self.dt = float(dt_s)
        self.L = region.boundary.length_m
        self.room_m = float(room_m)
        if not self.kinematic:
            h = np.asarray(heading_rad, dtype=float)
            if not np.all(np.isfinite(h)):
                raise GuidanceError(f"team.heading: must be finite (got {h.tolist()})")
            self.speed = np.zeros((B, n))
            self.heading = np.broadcast_to(np.clip(h, 0.0, math.pi), (B, n)).copy()
            self.delay = int(round(hull.latency_s / self.dt))
            self.seen = []

    def commands(self, C, X, V):
        """Along-S velocities (B, n) for boats C (B, n) against intruders X (B, 2) moving at V (B, 2)."""
        lawf = self.lawf
        if self.kinematic:
            return lawf.batch(C, X)
        self.seen.append((X.copy(), V.copy()))
        if len(self.seen) > self.delay + 1:
            self.seen.pop(0)
        Xs, Vs = self.seen[0]
        n = C.shape[1]
        if lawf.law == "paper":
            want = lawf.batch(C, Xs)
        else:
            if lawf.law == "certified":
                g = lawf.gain
                a0 = _threat_batch(self.region, Xs)
                a1 = _threat_batch(self.region, Xs + Vs * self.dt)
                target = formation_targets(self.L, n, g, a0)
                ff = (g * (a1 - a0) / self.dt)[:, None]
            else:
                target = np.broadcast_to(static_barrier(self.L, n)[None], C.shape)
                ff = 0.0
            want = track_speed(target - C, ff, lawf.v_r, self.hull.brake_m_s2)
        self.speed, self.heading, ds = along_step(self.speed, self.heading, want, self.dt, self.hull,
                                                  lawf.v_r, self.room_m)
        return ds / self.dt


def _limit_threat(threat, V_prev, V_want, dt_s):
    """The intruders' velocities after their own limits (the policy's wish when kinematic)."""
    if threat is None or threat.kinematic:
        return V_want
    return limit_intruder_velocity(V_prev, V_want, dt_s, threat)


def _resolve_dynamics(region, law, n, v_r, v_i, hull, threat, gain, room_m):
    """(certificate_dynamic_m, gain) for a run: the dynamic certificate and the law's k'."""
    if threat is not None and abs(threat.v_i_m_s - v_i) > 1e-9:
        raise GuidanceError(f"threat.v_i_m_s: {threat.v_i_m_s} differs from v_i = {v_i}")
    dyn = dynamic_certificate(region, n, v_r, v_i, hull, threat, gain=gain, room_m=room_m)
    return dyn.value_m, dyn.gain


def _margin_single(region, c, x, v_r, v_i):
    from .margin import escape_margin
    return escape_margin(region, c, x, v_r, v_i)[0]


def _margin_batch(region, C, X, v_r, v_i):
    from .margin import escape_margin_batch
    return escape_margin_batch(region, C, X, v_r, v_i)[0]


def _bounds(law, region, C0, X0, v_r, v_i, cert, gain=None):
    """The bound that applies to each row's run (see IntruderOutcome.bound_m).

    ``cert`` is the certificate in formation (the dynamic one with a hull) and
    ``gain`` the law's k' (None: k)."""
    L = region.boundary.length_m
    n = C0.shape[1]
    if law == "certified":
        k = min(v_r / v_i, 1.0) if gain is None else gain
        err = np.max(np.abs(C0 - formation_targets(L, n, k, _threat_batch(region, X0))), axis=1)
        return cert + err
    if law == "static":
        err = np.max(np.abs(C0 - static_barrier(L, n)[None]), axis=1)
        return L / (2.0 * n) + err
    return np.full(C0.shape[0], np.nan)


def _attacker_list(attacker, attacker_params, m):
    names = [attacker] * m if isinstance(attacker, str) else list(attacker)
    if len(names) != m:
        raise GuidanceError(f"intruder.attacker: {len(names)} attackers for {m} intruders")
    for a in names:
        if a not in ATTACKERS:
            raise GuidanceError(f"intruder.attacker: unknown {a!r} (choose from {', '.join(ATTACKERS)})")
    if attacker_params is None:
        params = [{}] * m
    elif isinstance(attacker_params, dict):
        params = [dict(attacker_params)] * m
    else:
        params = [dict(p) for p in attacker_params]
    if len(params) != m:
        raise GuidanceError(f"intruder: {len(params)} parameter sets for {m} intruders")
    return names, params


# ----------------------------------------------------------------------------
# single scenario
# ----------------------------------------------------------------------------
def simulate(region, *, v_r, v_i, intruder_start=None, attacker="greedy", attacker_params=None,
             law="certified", n=None, boats_start="static", eps_m=0.0, dt_s=0.01, t_max_s=200.0,
             seed=1, delta_m=0.0, min_spacing_m=0.0, assign=None, hull=None, threat=None, gain=None,
             room_m=math.inf, boats_heading_rad=0.0, progress=None) -> SimResult:
    """Simulate one scenario with one or more intruders.

    Parameters
    ----------
    region : Region
    v_r, v_i : float
        Maximum speeds of the boats and of the intruders, m/s.
    intruder_start : array_like (2,) or (m, 2), optional
        Start point(s) in R; None draws one start from ``seed`` (:func:`random_start`).
    attacker : str or sequence of str
        Policy name (see ``guidance.attackers``), one for all or one per intruder.
    attacker_params : dict or sequence of dict, optional
        Policy parameters (e.g. ``{"waypoints": [[20, 40], [70, 20]]}``).
    law : {"paper", "certified", "static"}
    n : int, optional
        Team size (needed with a named ``boats_start``).
    boats_start : {"static", "patrol", "formation"} or array_like (n,)
        Static barrier points, the certified patrol posture (formation about
        L / 2), the certified formation for the intruder's start, or arc lengths.
    eps_m : float
        Interception tolerance eps (m).
    dt_s, t_max_s : float
        Step and horizon (s).
    seed : int
        Seeds the start (when drawn) and the policies; intruder j > 0 uses seed + 7919 j.
    delta_m, min_spacing_m : float
        Paper-law boundary layer and minimum spacing (``paper_law``).
    assign : callable, optional
        With several intruders: ``assign(region, c, X_active[, previous=plan])``
        returning either ``(n,) int`` (for each boat the index into X_active
        of the intruder it answers; ``law`` is then applied to each intruder's
        sub-team: its boats, their ranks and count) or a
        ``guidance.assign.Assignment`` (its own per-boat law through
        ``guidance.assign.team_velocity``: ours holds targets on each group's
        stretch of S). If it takes ``previous``, it gets what it returned last
        step (None at the start and whenever the set of live intruders
        changes), for hysteresis. With one intruder every boat answers it.
    hull : guidance.hull.Hull, optional
        The boats' envelope (one intruder only). None or no limits: the
        kinematic model, exactly as without it. Otherwise each boat moves
        through ``guidance.hull.along_step`` and the certified and static laws
        track their targets (see ``_Motion``).
    threat : guidance.hull.Threat, optional
        The intruder's limits: its policy's velocity goes through
        ``guidance.hull.limit_intruder_velocity``. None: kinematic.
    gain : float, optional
        The certified law's k'; None: the one the dynamic certificate chooses
        for the hull and threat (k for a kinematic hull).
    room_m : float
        Water-side room for a boat's U-turn (``guidance.hull.along_step``).
    boats_heading_rad : float or array_like (n,)
        With a hull: the boats' headings along S at t0 (0: toward P2, pi: toward P1).
    progress : callable, optional
        ``progress(fraction)`` called now and then with the fraction of t_max done.

    Returns
    -------
    SimResult
    """
    v_r, v_i, dt_s, t_max_s, eps_m = _check_common(law, v_r, v_i, dt_s, t_max_s, eps_m)
    X = _starts(region, intruder_start, [seed])
    if X.ndim == 2:
        X = X[None]
    X = X[0].copy()                                                     # (m, 2)
    m = X.shape[0]
    names, params = _attacker_list(attacker, attacker_params, m)
    if m > 1 and assign is None:
        raise GuidanceError(f"simulate: {m} intruders need an assign callable "
                            "(which intruder each boat answers; see guidance/assign.py)")
    n_team = n if n is not None else np.asarray(boats_start, dtype=float).reshape(-1).size
    cert_dyn, g = _resolve_dynamics(region, law, n_team, v_r, v_i, hull, threat, gain, room_m)
    C = _boats_start(region, n, boats_start, v_r, v_i, X[:1], g)[0].copy()
    n = C.size
    lawf = _Law(region, law, v_r, v_i, dt_s, delta_m, min_spacing_m, g)
    motion = _Motion(region, lawf, hull, n, 1, dt_s, boats_heading_rad, room_m)
    if m > 1 and not motion.kinematic:
        raise GuidanceError("simulate: a hull with limits takes one intruder (several: kinematic only)")
    pols = [make_attacker(names[j], region, v_i, eps_m, seed + 7919 * j, v_r=v_r, dt_s=dt_s, **params[j])
            for j in range(m)]
    cert = certificate(region, n, v_r, v_i)
    w0 = [_margin_single(region, C, X[j], v_r, v_i) for j in range(m)]
    bound0 = [_bounds(law, region, C[None], X[j:j + 1], v_r, v_i, cert_dyn, g)[0] for j in range(m)]
    active = np.ones(m, dtype=bool)
    result = [None] * m
    team = _TeamCommand(region, lawf, assign, v_r, v_i, dt_s, delta_m, min_spacing_m)

    def score(cross):
        for i, j in enumerate(cross.col):
            result[j] = _outcome(cross, i, eps_m, w0[j], cert, bound0[j], cert_dyn)
            active[j] = False

    steps = step_count(t_max_s, dt_s)
    V_prev = np.zeros((m, 2))
    ts, cs, us, xs = [], [], [], []
    score(crossings_at_start(region, C[None], X[None], active[None]))     # an intruder placed on S
    for k_step in range(steps + 1):
        t = k_step * dt_s
        if not active.any() or k_step == steps:
            ts.append(t); cs.append(C.copy()); us.append(np.zeros(n)); xs.append(X.copy())
            break
        act = np.flatnonzero(active)
        V = np.zeros((m, 2))
        for j in act:
            V[j] = pols[j].velocity(t, X[j], C)
        V = _limit_threat(threat, V_prev, V, dt_s)
        V_prev = V
        U = team(C, X, act) if motion.kinematic else motion.commands(C[None], X[:1], V[:1])[0]
        ts.append(t); cs.append(C.copy()); us.append(U.copy()); xs.append(X.copy())
        Cn, Xn, cross = step(region, C[None], U[None], X[None], V[None], active[None], t, dt_s)
        C, X = Cn[0], Xn[0]
        score(cross)
        if progress is not None and k_step % 200 == 0:
            progress(k_step / steps)
    for j in range(m):
        if result[j] is None:
            result[j] = IntruderOutcome("timeout", None, None, None, None, None,
                                        float(w0[j]), float(cert), _num(bound0[j]), float(cert_dyn))
    if progress is not None:
        progress(1.0)
    return SimResult(law=law, attackers=tuple(names), dt_s=float(dt_s), eps_m=float(eps_m),
                     outcomes=tuple(result), t_s=np.array(ts), boats_s_m=np.array(cs),
                     boats_u_m_s=np.array(us), intruders_xy_m=np.array(xs), policies=tuple(pols))


class _TeamCommand:
    """The boats' commands (n,) in one scenario: the law against one intruder, or per assignment.

    With several active intruders ``assign`` says who answers whom (see
    ``simulate``); the plan it returned is handed back as ``previous`` while
    the set of active intruders stays the same.
    """

    def __init__(self, region, lawf, assign, v_r, v_i, dt_s, delta_m, min_spacing_m):
        self.region, self.lawf, self.assign = region, lawf, assign
        self.v_r, self.v_i, self.dt_s = v_r, v_i, dt_s
        self.delta_m, self.min_spacing_m = delta_m, min_spacing_m
        self.takes_previous = assign is not None and _accepts_previous(assign)
        self.plan = None
        self.act_prev = None

    def __call__(self, C, X, act):
        if act.size == 1:
            return self.lawf.single(C, X[act[0]])
        if self.act_prev is None or not np.array_equal(self.act_prev, act):
            self.plan = None                       # the active set changed: no plan to hold
        self.act_prev = act
        Xa = X[act]
        got = (self.assign(self.region, C.copy(), Xa.copy(), previous=self.plan) if self.takes_previous
               else self.assign(self.region, C.copy(), Xa.copy()))
        self.plan = got
        if hasattr(got, "intruder") and hasattr(got, "rule"):
            # a guidance.assign.Assignment: its own per-boat law (ours: targets on stretches)
            return team_velocity(self.region, C, Xa, self.v_r, self.v_i, got, dt=self.dt_s,
                                 delta_m=self.delta_m, min_spacing_m=self.min_spacing_m)
        n = C.size
        who = np.asarray(got, dtype=int).reshape(-1)
        if who.shape != (n,) or who.min() < 0 or who.max() >= act.size:
            raise GuidanceError(f"assign: must return {n} indices in [0, {act.size}) (got {who.tolist()})")
        self.plan = who
        U = np.zeros(n)
        for jj, j in enumerate(act):
            boats = np.flatnonzero(who == jj)
            if boats.size:
                U[boats] = self.lawf.single(C[boats], X[j])
        return U


def _num(v):
    v = float(v)
    return None if math.isnan(v) else v


def _outcome(cross, i, eps_m, w0, cert, bound, cert_dyn):
    """The IntruderOutcome of crossing i of a ``guidance.kinematics.Crossings``."""
    miss = float(cross.miss_m[i])
    out = "intercepted" if miss <= eps_m else "escaped"
    xy = cross.xy_m[i]
    return IntruderOutcome(out, miss, float(cross.t_s[i]), float(cross.s_m[i]), (float(xy[0]), float(xy[1])),
                           int(cross.nearest[i]), float(w0), float(cert), _num(bound), float(cert_dyn))


def _starts(region, intruder_start, seeds):
    """(B, m, 2) or (B, 2) starts; validated inside R."""
    if intruder_start is None:
        return random_start(region, seeds)
    X = np.asarray(intruder_start, dtype=float)
    if X.ndim == 1:
        X = X[None]
    if X.ndim != 2 or X.shape[1] != 2 or not np.isfinite(X).all():
        raise GuidanceError(f"intruder.start: expected [x, y] or [[x, y], ...] (got {np.asarray(intruder_start).tolist()})")
    inside = region.contains(X)
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        raise GuidanceError(f"intruder.start: {X[i].tolist()} is outside R")
    return X


# ----------------------------------------------------------------------------
# batch
# ----------------------------------------------------------------------------
def simulate_batch(region, *, seeds, v_r, v_i, intruder_start=None, attacker="greedy",
                   attacker_params=None, law="certified", n=None, boats_start="static", eps_m=0.0,
                   dt_s=0.01, t_max_s=200.0, delta_m=0.0, min_spacing_m=0.0, hull=None, threat=None,
                   gain=None, room_m=math.inf, boats_heading_rad=0.0, progress=None) -> BatchResult:
    """Simulate B scenarios (one intruder each), vectorised over the batch.

    Parameters are those of :func:`simulate`, except: ``seeds`` (B,) ints,
    one scenario each; ``intruder_start`` None (drawn per seed), (2,) shared
    or (B, 2) per seed; one attacker name for all rows. Row b gives the same
    outcome as ``simulate(..., seed=seeds[b], intruder_start=<its start>)``.

    Returns
    -------
    BatchResult
    """
    v_r, v_i, dt_s, t_max_s, eps_m = _check_common(law, v_r, v_i, dt_s, t_max_s, eps_m)
    seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
    B = seeds.size
    if intruder_start is None:
        X = random_start(region, seeds)
    else:
        X = _starts(region, intruder_start, seeds)
        if X.shape[0] == 1:
            X = np.repeat(X, B, axis=0)
        elif X.shape[0] != B:
            raise GuidanceError(f"intruder.start: {X.shape[0]} starts for {B} seeds")
    X = X.copy()
    if not isinstance(attacker, str):
        raise GuidanceError("simulate_batch: one attacker name for the whole batch")
    names, params = _attacker_list(attacker, attacker_params, 1)
    n_team = n if n is not None else np.asarray(boats_start, dtype=float).reshape(-1).size
    cert_dyn, g = _resolve_dynamics(region, law, n_team, v_r, v_i, hull, threat, gain, room_m)
    C = _boats_start(region, n, boats_start, v_r, v_i, X, g)
    n = C.shape[1]
    lawf = _Law(region, law, v_r, v_i, dt_s, delta_m, min_spacing_m, g)
    motion = _Motion(region, lawf, hull, n, B, dt_s, boats_heading_rad, room_m)
    pol = make_attacker(names[0], region, v_i, eps_m, seeds, v_r=v_r, dt_s=dt_s, **params[0])
    cert = certificate(region, n, v_r, v_i)
    start = X.copy()
    w0 = np.asarray(_margin_batch(region, C, X, v_r, v_i), dtype=float)
    bound = _bounds(law, region, C, X, v_r, v_i, cert_dyn, g)
    V_prev = np.zeros((B, 2))
    miss = np.full(B, np.nan)
    t_cross = np.full(B, np.nan)
    s_cross = np.full(B, np.nan)
    done = np.zeros(B, dtype=bool)

    def score(cross):
        miss[cross.row] = cross.miss_m
        t_cross[cross.row] = cross.t_s
        s_cross[cross.row] = cross.s_m
        done[cross.row] = True

    steps = step_count(t_max_s, dt_s)
    score(crossings_at_start(region, C, X[:, None], ~done[:, None]))    # an intruder placed on S
    k_step = 0
    for k_step in range(steps):
        if done.all():
            break
        t = k_step * dt_s
        V = _limit_threat(threat, V_prev, pol.velocity_batch(t, X, C), dt_s)
        V_prev = V
        U = motion.commands(C, X, V)
        U[done] = 0.0
        C, Xn, cross = step(region, C, U, X[:, None], V[:, None], ~done[:, None], t, dt_s)
        X = Xn[:, 0]
        score(cross)
        if progress is not None and k_step % 200 == 0:
            progress(k_step / steps)
    if progress is not None:
        progress(1.0)
    outcome = np.where(~done, "timeout", np.where(miss <= eps_m, "intercepted", "escaped"))
    return BatchResult(law=law, attacker=names[0], seeds=seeds, outcome=outcome.astype(str),
                       miss_m=miss, t_cross_s=t_cross, s_cross_m=s_cross, margin_t0_m=w0,
                       bound_m=bound, certificate_m=float(cert), start_xy_m=start, steps=k_step + 1,
                       certificate_dynamic_m=float(cert_dyn), gain=g if law == "certified" else None)


def _accepts_previous(fn) -> bool:
    import inspect

    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return "previous" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())
