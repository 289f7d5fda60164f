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

import math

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
]


def _k(v_r, v_i) -> float:
    """k = min(V_R / V_I, 1) after checking both speeds."""
    return min(speed_ratio(v_r, v_i), 1.0)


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


def certified_targets(region, n, x, v_r, v_i):
    """The certified formation c_i* (i = 1..n) for intruder position x (2,) -> (n,)."""
    k = _k(v_r, v_i)
    return formation_targets(region.boundary.length_m, _n(n), k, threat_point(region, x))


def certified_patrol_targets(region, n, v_r, v_i):
    """Patrol posture before any intruder is seen: the formation about a = L / 2 (DESIGN sec. 3).

    From this posture the formation error at detection is at most k L / 2,
    never more than from the static barrier.

    >>> from guidance.geometry import Region
    >>> r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
    >>> certified_patrol_targets(r, 2, 1.0, 2.0).round(6).tolist()
    [37.5, 62.5]
    """
    k = _k(v_r, v_i)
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
