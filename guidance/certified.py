"""The certified law, its certificate and team sizes (DESIGN sec. 3).

The paper's Theorem 1 claims that W(t0) <= eps suffices for law (7) to
intercept; that is false when k = V_R / V_I < 1 (DESIGN sec. 3). The law here
gives a guarantee instead. Let a(x) be a point of S (its arc length) with

    |c(P) - a(x)| <= alpha(x, P)   for every P in S,          (*)

moving at most as fast as the intruder. Boat i (rank i of n, 1-based) holds

    c_i* = k a(x) + (1 - k) b_i,    b_i = (2 i - 1) L / (2 n),

moving toward it at most V_R. Then beta(P) <= (1 - k) L / (2 n) + k alpha(x, P)
for every P, so W stays at or below eps* = (1 - k) L / (2 n) for every
intruder motion, and no strategy can guarantee less on a straight S.

The threat point. Because alpha(x, F(s)) is 1-Lipschitz in s (the arc of S
is a path in R), c(P) - alpha(x, P) is non-decreasing and c(P) + alpha(x, P)
non-decreasing along S, so

    lo(x) = max_P (c(P) - alpha(x, P)) = L - alpha(x, P2),
    hi(x) = min_P (c(P) + alpha(x, P)) = alpha(x, P1),

and (*) holds exactly for a in [lo, hi]. On a straight S the foot of the
intruder (its clamped projection) is in [lo, hi]; in general we take the
middle of [lo, hi] clamped to [0, L]. Both are 1-Lipschitz in x.

When lo > hi (a strongly curved S: alpha(x, P1) + alpha(x, P2) < L) the
middle is off by (lo - hi) / 2, and the certificate grows by k times the
largest such half-gap over R. For any R, min over x of alpha(x, P1) +
alpha(x, P2) is the length D12 of the shortest path from P1 to P2 inside R
(attained on that path), so the curvature term is exactly
k * max(L - D12, 0) / 2. ``curvature_term`` also evaluates it on a grid of
R, with a stated error bound, as an independent check of that closed form.

With k >= 1, k is taken as 1: every boat shadows a(x) and eps* = 0 in the
kinematic model.

The b_i are the static barrier, ``guidance.team.static_barrier`` (also
``barrier_points`` here); speeds and team sizes are checked by
``guidance.errors.speed_ratio`` and ``guidance.team.team_size``.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from ._kernels import alpha_ends
from .errors import GuidanceError, check_positive, speed_ratio
from .team import static_barrier, team_size

__all__ = [
    "threat_point",
    "threat_interval",
    "formation_targets",
    "certified_targets",
    "certified_patrol_targets",
    "certified_law",
    "certificate",
    "curvature_term",
    "team_size_static",
    "team_size_paper_claim",
    "team_size_certified",
    "barrier_points",
    "DynamicCertificate",
    "dynamic_certificate",
    "tracking_lag",
    "team_size_certified_dynamic",
    "gains_by_team_size",
    "tabulated_lag_m",
    "check_gain",
]


def _k(v_r, v_i) -> float:
    """k = min(V_R / V_I, 1) after checking both speeds."""
    return min(speed_ratio(v_r, v_i), 1.0)


def check_gain(v_r, v_i, gain) -> float:
    """k' of the tuned family: ``gain`` checked against [0, k], or k when None."""
    k = _k(v_r, v_i)
    if gain is None:
        return k
    g = float(gain)
    if not (0.0 <= g <= k + 1e-12):
        raise GuidanceError(f"gain: must lie in [0, k = {k:.6g}] (got {gain!r})")
    return min(g, k)


def _n(n) -> int:
    return team_size(n, "team")


#: b_i = (2 i - 1) L / (2 n), i = 1..n: the static barrier (paper sec. 4.3), under its
#: name in DESIGN sec. 3
barrier_points = static_barrier


def threat_interval(region, x):
    """(lo, hi) of DESIGN sec. 3 at intruder position(s) x: lo = L - alpha(x, P2), hi = alpha(x, P1).

    Vectorised over x of shape (..., 2). Exact for any R (uses ``Region``'s
    shortest-path alpha).
    """
    X = np.asarray(x, dtype=float)
    flat = X.reshape(-1, 2)
    L = region.boundary.length_m
    a1, a2 = alpha_ends(region, flat)          # vectorised; exact shortest paths for a non-convex R
    shape = X.shape[:-1]
    return (L - a2).reshape(shape), a1.reshape(shape)


def threat_point(region, x):
    """a(x): the arc length the formation is centred on (DESIGN sec. 3).

    On a straight S, the foot of the intruder (its projection clamped to
    [0, L]); otherwise the middle of [lo(x), hi(x)] clamped to [0, L]. Either
    way |c(P) - a(x)| <= alpha(x, P) + max(lo - hi, 0) / 2 for every P of S,
    and a is 1-Lipschitz in x. Vectorised over x (..., 2).

    Examples
    --------
    >>> from guidance.geometry import Region
    >>> r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
    >>> float(threat_point(r, [30.0, 40.0]))
    30.0
    >>> float(threat_point(r, [-0.0, 5.0]))    # on the side of R: clamped foot
    0.0
    """
    X = np.asarray(x, dtype=float)
    bd = region.boundary
    if bd.is_straight:
        return bd.project(X)[0]
    lo, hi = threat_interval(region, X)
    return np.clip(0.5 * (lo + hi), 0.0, bd.length_m)


def formation_targets(length_m, n, k, a_m):
    """c_i* = k a + (1 - k) b_i for rank i = 1..n; vectorised over a (...,) -> (..., n)."""
    b = barrier_points(length_m, n)
    a = np.asarray(a_m, dtype=float)
    k = min(float(k), 1.0)
    return k * a[..., None] + (1.0 - k) * b


def certified_targets(region, n, x, v_r, v_i, gain=None):
    """The certified formation c_i* (i = 1..n) for intruder position x (2,) -> (n,).

    ``gain`` is k' of the tuned family (0 <= k' <= k; None: k, the kinematic law).
    """
    k = check_gain(v_r, v_i, gain)
    return formation_targets(region.boundary.length_m, _n(n), k, threat_point(region, x))


def certified_patrol_targets(region, n, v_r, v_i, gain=None):
    """Patrol posture before any intruder is seen: the formation about a = L / 2 (DESIGN sec. 3).

    From this posture the formation error at detection is at most k L / 2,
    never more than from the static barrier.

    >>> from guidance.geometry import Region
    >>> r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
    >>> certified_patrol_targets(r, 2, 1.0, 2.0).round(6).tolist()
    [37.5, 62.5]
    """
    k = check_gain(v_r, v_i, gain)
    L = region.boundary.length_m
    return formation_targets(L, _n(n), k, 0.5 * L)


def certified_law(region, c, x, v_r, v_i, *, dt):
    """Along-track commands u_i (m/s) of the certified law (DESIGN sec. 3).

    Each boat moves toward its target c_i* = k a(x) + (1 - k) b_i at most
    V_R, reaching it exactly within the step when it can:
    u_i = clip((c_i* - c_i) / dt, -V_R, V_R). Boat i's command depends only on
    the intruder, its rank i (the order of ``c``) and the count n. The map
    preserves the boats' order (targets are ordered and the step is monotone).

    Parameters
    ----------
    region : Region
    c : array_like (n,)
        Boat arc lengths in metres, in rank order (c_1 <= ... <= c_n).
    x : array_like (2,)
        Intruder position, local metres.
    v_r, v_i : float
        Maximum speeds in m/s (k = min(v_r / v_i, 1)).
    dt : float
        The control step in seconds (> 0).

    Returns
    -------
    ndarray (n,)
        u_i in m/s, |u_i| <= v_r.

    Examples
    --------
    >>> from guidance.geometry import Region
    >>> r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
    >>> certified_law(r, [50.0], [50.0, 50.0], 3.0, 4.2, dt=0.1).tolist()   # already on target
    [0.0]
    """
    c = np.asarray(c, dtype=float).reshape(-1)
    dt = check_positive(dt, "dt", "certified_law")
    target = certified_targets(region, c.size, x, v_r, v_i)
    return np.clip((target - c) / dt, -float(v_r), float(v_r))


def curvature_term(region, k, *, grid_m=None):
    """k * max over x in R of (lo(x) - hi(x))^+ / 2: the certificate's curvature term.

    Parameters
    ----------
    region : Region
    k : float
        V_R / V_I (values above 1 are taken as 1).
    grid_m : float, optional
        None (default): exact, k * max(L - D12, 0) / 2 with D12 the shortest
        path from P1 to P2 inside R (see the module docstring). A positive
        spacing: the maximum of lo - hi over the points of a square grid of
        that spacing that lie in R (a check of the closed form). lo - hi is
        2-Lipschitz in x, and its maximum is attained all along the shortest
        P1-P2 path; so the grid value never exceeds the exact one and falls
        short of it by at most k * grid_m / sqrt(2) whenever a grid point of R
        lies within grid_m / sqrt(2) of that path in a straight line inside R
        (true for any convex R whose grid cells along the chord P1P2 are in R).

    Returns
    -------
    float, metres. 0 for a straight S.
    """
    k = min(float(k), 1.0)
    bd = region.boundary
    L = bd.length_m
    if grid_m is None:
        if bd.is_straight:
            return 0.0
        d12 = float(region.path_length(bd.p1, bd.p2[None])[0])
        return k * max(L - d12, 0.0) / 2.0
    grid_m = float(grid_m)
    if not grid_m > 0:
        raise GuidanceError(f"grid_m: must be > 0 (got {grid_m!r})")
    minx, miny, maxx, maxy = region.polygon.bounds
    xs = np.arange(minx, maxx + grid_m, grid_m)
    ys = np.arange(miny, maxy + grid_m, grid_m)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    pts = pts[region.contains(pts)]
    if pts.shape[0] == 0:
        raise GuidanceError(f"grid_m: no grid point of spacing {grid_m} m falls in R")
    lo, hi = threat_interval(region, pts)
    return k * max(float(np.max(lo - hi)), 0.0) / 2.0


def certificate(region, n, v_r, v_i):
    """eps*: the miss the certified law guarantees from formation (DESIGN sec. 3).

    eps* = (1 - k) L / (2 n) + k * max_R (lo - hi)^+ / 2, k = min(V_R / V_I, 1).
    The curvature term is exact (``curvature_term``; 0 on a straight S). The
    guarantee holds from the moment the boats are in formation; from any
    other start add the formation error max_i |c_i - c_i*| at detection.

    Examples
    --------
    >>> from guidance.geometry import Region
    >>> r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
    >>> round(certificate(r, 5, 3.0, 4.2), 6)      # (1 - 3/4.2) * 100 / 10
    2.857143
    >>> certificate(r, 5, 5.0, 4.2)                # k >= 1: the boats shadow a(x)
    0.0
    """
    k = _k(v_r, v_i)
    n = _n(n)
    L = region.boundary.length_m
    return (1.0 - k) * L / (2.0 * n) + curvature_term(region, k)


def team_size_static(length_m, eps_m):
    """Boats a static barrier needs: ceil(L / (2 eps)); None if eps <= 0 (no finite team).

    >>> team_size_static(100.0, 10.0), team_size_static(100.0, 0.0)
    (5, None)
    """
    eps_m = float(eps_m)
    if eps_m <= 0:
        return None
    return max(1, math.ceil(float(length_m) / (2.0 * eps_m) - 1e-12))


def team_size_paper_claim(length_m, eps_m, d_m, v_r, v_i):
    """The team size the paper's eq. 20 claims suffices: smallest n with L / (2n) <= eps + d k.

    d is the detection distance (the intruder's distance to S at t0). This is
    the paper's CLAIM, derived from its (false) sufficiency theorem: it is not
    a guarantee (DESIGN sec. 3). None if eps + d k <= 0.
    """
    k = speed_ratio(v_r, v_i)
    rhs = float(eps_m) + float(d_m) * k
    if rhs <= 0:
        return None
    return max(1, math.ceil(float(length_m) / (2.0 * rhs) - 1e-12))


def team_size_certified(region, eps_m, v_r, v_i, *, n_max=100_000):
    """Smallest n whose certificate is <= eps; None if no team size reaches it.

    None when eps is below the curvature term (or eps <= 0 with k < 1): the
    certified law cannot promise that miss with any number of boats.
    """
    k = _k(v_r, v_i)
    eps_m = float(eps_m)
    curv = curvature_term(region, k)
    L = region.boundary.length_m
    if curv > eps_m + 1e-12:
        return None
    if k >= 1.0:
        return 1
    room = eps_m - curv
    if room <= 0:
        return None
    # certificate(n) = (1 - k) L / (2 n) + curv, and curv does not depend on n: solve for n,
    # then correct the float rounding of the ceiling by at most a step either way
    n = max(1, math.ceil((1.0 - k) * L / (2.0 * room)))
    if n > n_max:
        return None

    def bound(m):
        return (1.0 - k) * L / (2.0 * m) + curv

    if n > 1 and bound(n - 1) <= eps_m:
        n -= 1
    if bound(n) > eps_m:
        n += 1
    return n if n <= n_max else None


# ----------------------------------------------------------------------------
# the dynamic certificate: the bound with real hulls (DESIGN sec. 3 "Real hulls")
# ----------------------------------------------------------------------------
#: the step of the certificate's tracking computation (s)
LAG_DT_S = 0.02
#: gains tried when k' is chosen (the grid over [0, k]; the best is then refined)
GAIN_GRID = 121


class DynamicCertificate(NamedTuple):
    """The dynamic certificate and its terms (metres); ``gain`` is the k' it holds for.

    value_m = coverage_m + curvature_m + lag_m + latency_m, with
    coverage (1 - k') L / (2n), curvature k' max(L - D12, 0) / 2, lag the worst
    tracking error of the hull behind a target that moves at k' V_I, latency
    k' V_I tau. ``kinematic_m`` is today's eps* (the kinematic certificate, k' = k).
    """

    value_m: float
    kinematic_m: float
    gain: float
    lag_m: float
    latency_m: float
    coverage_m: float
    curvature_m: float

    def as_dict(self) -> dict:
        return {"certificate_dynamic_m": self.value_m, "certificate_kinematic_m": self.kinematic_m,
                "gain": self.gain, "lag_m": self.lag_m, "latency_m": self.latency_m,
                "coverage_m": self.coverage_m, "curvature_m": self.curvature_m}


def _reference_family(u, jinks: bool, settle_s: float):
    """The target motions the lag is the worst of: (levels (R, P), switch times (R, P), v0, heading0, u).

    Each row is a target whose along-S velocity steps through ``levels`` at
    ``times`` (ramped by the caller at the reference's acceleration limit),
    from an initial boat speed v0 and heading theta0 with the boat on target:

    - start: boat at rest facing the target's way (theta 0) or away (pi), target to +u;
    - stop: boat tracking +u, target stops;
    - reversal: boat tracking +u, target to -u;
    - with ``jinks``: reversal then back to +u after T1, and a periodic jink
      train (half-period T1), T1 on a grid up to ``settle_s``; start facing
      away then reversal after T1.
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    rows = []
    inf = math.inf
    for ui in u:
        rows.append(([ui, ui, ui, ui], [0.0, inf, inf, inf], 0.0, 0.0, ui))
        rows.append(([ui, ui, ui, ui], [0.0, inf, inf, inf], 0.0, math.pi, ui))
        rows.append(([0.0, 0.0, 0.0, 0.0], [0.0, inf, inf, inf], ui, 0.0, ui))
        rows.append(([-ui, -ui, -ui, -ui], [0.0, inf, inf, inf], ui, 0.0, ui))
        if jinks:
            for t1 in np.linspace(0.25, settle_s, 24):
                rows.append(([-ui, ui, ui, ui], [0.0, t1, inf, inf], ui, 0.0, ui))
                rows.append(([-ui, ui, -ui, ui], [0.0, t1, 2 * t1, 3 * t1], ui, 0.0, ui))
                rows.append(([ui, -ui, -ui, -ui], [0.0, t1, inf, inf], 0.0, math.pi, ui))
    levels = np.array([r[0] for r in rows])
    times = np.array([r[1] for r in rows])
    v0 = np.array([r[2] for r in rows])
    th0 = np.array([r[3] for r in rows])
    ref0 = np.where(v0 > 0, np.array([r[4] for r in rows]), 0.0)
    return levels, times, v0, th0, ref0


def _settle_s(hull, v_r) -> float:
    """A time by which the hull has answered any change of its target's speed (s)."""
    a = min(hull.accel_m_s2, hull.brake_m_s2)
    t = 2.0 * v_r / a if math.isfinite(a) else 0.0
    if math.isfinite(hull.turn_rate_rad_s):
        t += math.pi / hull.turn_rate_rad_s
    return t + 2.0


def tracking_lag(u_m_s, hull, v_r_m_s, *, ref_accel_m_s2=math.inf, room_m=math.inf, jinks=False,
                 dt_s=LAG_DT_S):
    """The worst tracking error of the hull behind a target moving at most ``u_m_s`` (metres, per u).

    The boat follows the target with the daemon's rule (``guidance.hull.
    track_speed``: feed-forward of the target's speed plus a no-overshoot
    correction) through the hull's along-S model (``guidance.hull.along_step``:
    acceleration and braking limits, reversal by turning at the turn rate when
    the room allows, by braking through zero when it does not). The error is
    the largest |target - boat| over the reference family of
    :func:`_reference_family` (start from rest facing either way, stop,
    reversal, and with ``jinks`` repeated reversals on a grid of timings),
    each target velocity ramped at ``ref_accel_m_s2`` (the threat's limit
    times k'; infinite: steps). Vectorised over ``u_m_s``; 0 for a kinematic
    hull. Computed, not closed-form: the step is ``dt_s`` and a reference
    outside the family is covered by the argument in docs/certificate.md
    and tested by the adversaries, not by this function.
    """
    from .hull import along_step, track_speed

    u = np.atleast_1d(np.asarray(u_m_s, dtype=float))
    if hull.kinematic or not np.any(u > 0):
        return np.zeros(u.shape)
    ref_accel = np.broadcast_to(np.asarray(ref_accel_m_s2, dtype=float), u.shape)
    out = np.zeros(u.shape)
    settle = _settle_s(hull, v_r_m_s)
    # one batch per distinct reference acceleration (usually one, or one per gain)
    for j in np.unique(ref_accel):
        sel = np.flatnonzero(ref_accel == j)
        levels, times, v0, th0, ref_v = _reference_family(u[sel], jinks, settle)
        per = levels.shape[0] // sel.size
        horizon = float(np.nanmax(np.where(np.isfinite(times), times, 0.0))) + 2.0 * settle + 10.0
        if math.isfinite(j):
            horizon += 2.0 * float(np.max(u[sel])) / max(j, 1e-9)
        steps = int(math.ceil(horizon / dt_s))
        R = levels.shape[0]
        v, th = v0.copy(), th0.copy()
        e = np.zeros(R)
        worst = np.zeros(R)
        rv = ref_v.copy()
        for s in range(steps):
            t = s * dt_s
            idx = np.sum(times <= t + 1e-12, axis=1) - 1
            want_ref = np.where(idx >= 0, levels[np.arange(R), np.maximum(idx, 0)], rv)
            rv_new = want_ref if not math.isfinite(j) else rv + np.clip(want_ref - rv, -j * dt_s, j * dt_s)
            w = track_speed(e, rv_new, v_r_m_s, hull.brake_m_s2)
            v, th, ds = along_step(v, th, w, dt_s, hull, v_r_m_s, room_m)
            e = e + 0.5 * (rv + rv_new) * dt_s - ds
            rv = rv_new
            np.maximum(worst, np.abs(e), out=worst)
        out[sel] = np.maximum.reduceat(worst, np.arange(0, R, per))
    return out


def _ref_accel_per_gain(region, threat, gains):
    """The target's acceleration limit k' a_I for each gain (infinite for a curved S or a kinematic threat)."""
    g = np.asarray(gains, dtype=float)
    if threat is None or threat.kinematic or not region.boundary.is_straight:
        return np.full(g.shape, math.inf)
    with np.errstate(invalid="ignore"):
        return np.where(g > 0, g * threat.max_accel_m_s2, math.inf)


def _dynamic_terms(region, n, v_r, v_i, hull, threat, gains, room_m, jinks):
    """(value, lag, latency, coverage, curvature) arrays over ``gains``."""
    L = region.boundary.length_m
    g = np.asarray(gains, dtype=float)
    curv1 = curvature_term(region, 1.0)
    u = g * v_i
    lag = tracking_lag(u, hull, v_r, ref_accel_m_s2=_ref_accel_per_gain(region, threat, g), room_m=room_m,
                       jinks=jinks)
    latency = u * hull.latency_s
    coverage = (1.0 - g) * L / (2.0 * n)
    curvature = g * curv1
    return coverage + curvature + lag + latency, lag, latency, coverage, curvature


@functools.lru_cache(maxsize=64)
def _lag_table(region, v_r, v_i, hull, threat, room_m):
    """(gains, lag + latency) over a grid of k' in [0, k], from the start / stop / reversal family."""
    k = _k(v_r, v_i)
    grid = np.linspace(0.0, k, GAIN_GRID)
    _, lag, latency, _, _ = _dynamic_terms(region, 1, v_r, v_i, hull, threat, grid, room_m, False)
    grid.flags.writeable = False
    cost = lag + latency
    cost.flags.writeable = False
    return grid, cost


def _best_gain(region, n, v_r, v_i, hull, threat, room_m) -> float:
    """The k' that minimises coverage + curvature + lag + latency for n boats (on the table's grid)."""
    grid, cost = _lag_table(region, v_r, v_i, hull, threat, room_m)
    L = region.boundary.length_m
    value = (1.0 - grid) * L / (2.0 * n) + grid * curvature_term(region, 1.0) + cost
    return float(grid[int(np.argmin(value))])


@functools.lru_cache(maxsize=256)
def _dynamic_cached(region, n, v_r, v_i, hull, threat, gain, room_m):
    k = _k(v_r, v_i)
    kin = certificate(region, n, v_r, v_i)
    L = region.boundary.length_m
    if hull.kinematic and (gain is None or gain == k):
        return DynamicCertificate(kin, kin, k, 0.0, 0.0, (1.0 - k) * L / (2.0 * n), curvature_term(region, k))
    g = _best_gain(region, n, v_r, v_i, hull, threat, room_m) if gain is None else check_gain(v_r, v_i, gain)
    # the value at the chosen gain is the worst over the full reference family (jinks included)
    terms = [float(t[0]) for t in _dynamic_terms(region, n, v_r, v_i, hull, threat, [g], room_m, True)]
    if gain is None and terms[0] > L / (2.0 * n):
        # the static barrier (k' = 0: no motion, no lag) is always available
        g = 0.0
        terms = [float(t[0]) for t in _dynamic_terms(region, n, v_r, v_i, hull, threat, [g], room_m, True)]
    value, lag, latency, coverage, curvature = terms
    return DynamicCertificate(value, kin, g, lag, latency, coverage, curvature)


def gains_by_team_size(region, n_max, v_r, v_i, hull=None, threat=None, *, room_m=math.inf):
    """k' for every team size 1..n_max (index n - 1), as :func:`dynamic_certificate` chooses it.

    One tabulation of the lag over the gains serves every n (the lag does not
    depend on n), so a daemon can hold the gain for whatever number of boats
    is live without computing anything in its loop.
    """
    from .hull import KINEMATIC

    hull = KINEMATIC if hull is None else hull
    return np.array([dynamic_certificate(region, n, v_r, v_i, hull, threat, room_m=room_m).gain
                     if n == n_max else _gain_only(region, n, float(v_r), float(v_i), hull, threat, room_m)
                     for n in range(1, _n(n_max) + 1)])


def tabulated_lag_m(region, v_r, v_i, hull=None, threat=None, gain=None, *, room_m=math.inf) -> float:
    """lag + latency at ``gain`` from the gain table (start / stop / reversal family, no jinks).

    What a several-intruder plan adds to each group's bound (``guidance.assign.assign_ours``,
    ``lag_m``) without computing anything per tick; 0 for a kinematic hull. The single-intruder
    certificate (``dynamic_certificate``) also checks the jinks at its gain.
    """
    from .hull import KINEMATIC

    hull = KINEMATIC if hull is None else hull
    if hull.kinematic:
        return 0.0
    g = check_gain(v_r, v_i, gain)
    grid, cost = _lag_table(region, float(v_r), float(v_i), hull, threat, float(room_m))
    return float(np.interp(g, grid, cost))


def _gain_only(region, n, v_r, v_i, hull, threat, room_m) -> float:
    if hull.kinematic:
        return _k(v_r, v_i)
    return _best_gain(region, n, v_r, v_i, hull, threat, room_m)


def dynamic_certificate(region, n, v_r, v_i, hull=None, threat=None, *, gain=None, room_m=math.inf):
    """The dynamic certificate: a bound on the certified law's miss with real hulls (DESIGN sec. 3).

    The tuned family holds c_i* = k' a(x) + (1 - k') b_i, 0 <= k' <= k, and
    each boat tracks its target with ``guidance.hull.track_speed`` through its
    hull. At any instant the nearest boat to a point p of S is within
    (1 - k') L / (2n) + k' |p - a| + E of it, E the formation's tracking
    error; at the crossing p = a's foot and the curvature slack adds
    k' max(L - D12, 0) / 2, so

        miss <= (1 - k') L / (2n) + k' max(L - D12, 0) / 2 + E.

    E <= lag(k' V_I) + k' V_I tau: the worst error of the hull behind a target
    moving at most u = k' V_I (``tracking_lag``; with a turn- or speed-limited
    threat on a straight S the target also accelerates at most k' a_I), plus
    what the target moves within the latency tau. With ``gain`` None, k' is
    chosen to minimise the bound (a grid over [0, k], refined, checked against
    the full reference family); k' = 0 is the static barrier (L / (2n), no
    motion, no lag), so the bound never exceeds it. A kinematic hull keeps
    k' = k and gives today's certificate exactly. Like the kinematic one it
    holds from formation; from any other start add the formation error at
    detection. The (V_I + V_R) dt term of a simulation with step dt comes on top.

    Parameters
    ----------
    region : Region
    n : int
    v_r, v_i : float
        Top speeds (m/s).
    hull : guidance.hull.Hull, optional
        The team's envelope (worst boat); None: kinematic.
    threat : guidance.hull.Threat, optional
        The intruder's limits; None: kinematic.
    gain : float, optional
        Evaluate the bound for this k' instead of choosing it.
    room_m : float
        Water-side room for a U-turn (inf: open water off S).

    Returns
    -------
    DynamicCertificate

    Examples
    --------
    >>> from guidance.geometry import Region
    >>> from guidance.hull import Hull
    >>> r = Region([[0, 0], [1000, 0], [1000, 800], [0, 800]], [[0, 0], [1000, 0]])
    >>> d = dynamic_certificate(r, 5, 10.0, 15.0)
    >>> d.value_m == d.kinematic_m == certificate(r, 5, 10.0, 15.0)
    True
    >>> d = dynamic_certificate(r, 5, 10.0, 15.0, Hull(0.5, turn_rate_deg_s=45.0))
    >>> d.kinematic_m < d.value_m <= 1000 / 10
    True
    """
    from .hull import KINEMATIC

    hull = KINEMATIC if hull is None else hull
    n = _n(n)
    v_r, v_i = float(v_r), float(v_i)
    speed_ratio(v_r, v_i)
    g = None if gain is None else float(gain)
    return _dynamic_cached(region, n, v_r, v_i, hull, threat, g, float(room_m))


def team_size_certified_dynamic(region, eps_m, v_r, v_i, hull=None, threat=None, *, n_max=1000,
                                room_m=math.inf):
    """Smallest n whose dynamic certificate (with its best gain) is <= eps; None if none up to ``n_max``.

    A bisection between two counts: the dynamic certificate is at least the kinematic eps* (so n is
    at least ``team_size_certified``), never above the static barrier's L / (2n) (so
    ``team_size_static`` boats are enough), and does not grow with n (each term is non-increasing
    in n for a fixed gain, and the gain is chosen to minimise their sum).
    """
    from .hull import KINEMATIC

    hull = KINEMATIC if hull is None else hull
    eps_m = float(eps_m)
    lo = team_size_certified(region, eps_m, v_r, v_i, n_max=n_max)
    if hull.kinematic or lo is None:
        return lo
    hi = min(team_size_static(region.boundary.length_m, eps_m) or n_max, n_max)

    def ok(n):
        return dynamic_certificate(region, n, v_r, v_i, hull, threat, room_m=room_m).value_m <= eps_m + 1e-9

    if not ok(hi):
        return None
    while lo < hi:              # invariant: ok(hi); every n below lo fails
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid + 1
    return hi
