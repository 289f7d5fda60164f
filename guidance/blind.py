"""What the boats do when they cannot see the intruder: the blind posture and the patrol posture
by detection range, with the guarantees they keep (DESIGN sec. 3 "Sensing").

Everything is measured along S (arc length, metres); the miss of a crossing at s is the distance
from s to the nearest boat (DESIGN beta(P)). The tuned formation of gain g about a point a,

    F_g(a)_i = g a + (1 - g) b_i,     b_i = (2 i - 1) L / (2 n),

has every point s of S within

    (1 - g) L / (2 n) + g |s - a|                                        (F)

of a boat (the nearest b_i is within L / (2n) of s). That one inequality gives both bounds here.

**The blind posture.** An intruder last seen at x0 (its report's age ``elapsed_s`` when the
posture starts) can be at a point s of S only from tau(s) = alpha(x0, F(s)) / v_i - elapsed
on (alpha: the shortest path in R, so the stretch of S it can have reached grows at v_i from
x0: :func:`reachable_stretch`). Nothing more is known, so the posture is a function of time
alone: from where the boats are at the loss, c_i(0), each moves straight to its static-barrier
point b_i, all arriving together,

    c_i*(t) = (1 - lam(t)) c_i(0) + lam(t) b_i,    lam(t) = min(t / T, 1),    T = max_i |b_i - c_i(0)| / u_b,

so no target moves faster than u_b and the order of the boats is kept. A crossing at s at a
time t >= tau(s) misses by D(s, lam) = min_i |c_i*(t) - s|. Between two boats the nearest one
changes only where s is their midpoint, and each |c_i* - s| is piecewise linear in lam, so the
largest D over lam in [lam(tau(s)), 1] is at one of those ends or at a midpoint crossing; the
posture's geometric guarantee

    G_geo = max_s max_{lam >= lam(tau(s))} D(s, lam)

is exact up to the sampling of s (a stated term, :data:`SAMPLE_M`), and tends to the static
barrier's L / (2n). The boats track the targets through their hulls: the dynamic
certificate's terms come on top, the tracking lag at v_r (a boat may be moving at up to v_r
along S at the loss and its target then moves at most u_b <= v_r either way:
``guidance.certified.tracking_lag`` covers a start, a stop and a reversal at that speed) and
the latency term v_r tau_lat:

    G = G_geo + lag(v_r) + v_r latency,

computed from the state at the loss (the boats' positions, x0, the elapsed time). u_b = v_r:
G_geo never grows with u_b (a faster posture reaches every lam sooner, so the lam left to each
s after tau(s) is a subset), and the other terms do not depend on it (:func:`blind_plan`).

**The patrol posture by detection range.** Before any intruder is seen the boats hold
P_g = F_g(L / 2), 0 <= g <= k' (g = k': the centred formation, the default; g = 0: the static
barrier). An intruder first tracked at distance d from S reaches S no sooner than d / v_i
later; meanwhile each boat closes on its law target at v_r (the target moves at most
k' v_i <= v_r, so a boat chasing it loses nothing but its start), less the start lag of its
hull. At a crossing at s the law's target of boat i is k' s + (1 - k') b_i (up to the
curvature term), so by the triangle inequality

    miss(s) <= min_i [ (1 - k') |b_i - s| + max(|P_g,i - k' s - (1 - k') b_i| + lag(v_r) - v_r d / v_i, 0) ]
               + lag_dyn + latency_dyn + curvature_dyn,

the last three the dynamic certificate's at gain k' (so that for d -> inf the bound is the
in-formation dynamic certificate). :func:`patrol_plan` takes the g that minimises its maximum
over s (ties, within :data:`PATROL_TIE_M`, go to the centred formation).

Pure: numpy only, through ``guidance.certified`` and ``guidance.hull``.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from .certified import dynamic_certificate, formation_targets, tracking_lag
from .errors import GuidanceError, check_positive, speed_ratio
from .hull import KINEMATIC
from .team import static_barrier, team_size

__all__ = ["reachable_stretch", "alpha_lower_bound", "ALPHA_EXACT_POINTS", "BlindPlan", "BlindGuarantee", "blind_targets", "blind_velocities", "blind_plan",
           "blind_guarantee",
           "site_blind_guarantee", "PatrolPlan", "patrol_plan", "patrol_guarantee", "patrol_targets",
           "SAMPLE_M", "PATROL_GAINS", "PATROL_TIE_M"]

#: S is sampled at most this far apart (m; and at most L / 500) for the guarantees' maxima over s
SAMPLE_M = 2.0
#: patrol gains tried, as fractions of k' (0: static barrier, 1: centred formation)
PATROL_GAINS = 41
#: patrol guarantees closer than this (m) are a tie, resolved toward the centred formation
PATROL_TIE_M = 1e-6


def _samples(length_m: float) -> np.ndarray:
    """S sampled at most :data:`SAMPLE_M` and at most L / 500 apart."""
    k = max(2, int(math.ceil(length_m / min(SAMPLE_M, length_m / 500.0))) + 1)
    return np.linspace(0.0, length_m, k)


def reachable_stretch(region, x0, reach_m):
    """(lo_m, hi_m): the smallest stretch of S holding every point within ``reach_m`` of ``x0`` in R.

    ``reach_m`` = v_i t for an intruder last seen at x0 t seconds ago. alpha is 1-Lipschitz along
    S, so the stretch found on samples :data:`SAMPLE_M` apart is widened by half a spacing (it
    never leaves out a reachable point). None when no point of S is within reach.

    >>> from guidance.geometry import Region
    >>> r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
    >>> [round(float(v), 1) for v in reachable_stretch(r, [50.0, 30.0], 50.0)]
    [9.9, 90.1]
    >>> reachable_stretch(r, [50.0, 30.0], 20.0) is None
    True
    """
    s = _samples(region.boundary.length_m)
    a = region.alpha(np.asarray(x0, dtype=float).reshape(2), s)
    h = s[1] - s[0]
    ok = a - 0.5 * h <= float(reach_m)
    if not ok.any():
        return None
    L = region.boundary.length_m
    return float(max(s[ok].min() - 0.5 * h, 0.0)), float(min(s[ok].max() + 0.5 * h, L))


#: a non-convex R: alpha is computed exactly at this many points of S, bounded below in between
ALPHA_EXACT_POINTS = 65


def alpha_lower_bound(region, x0, s_m):
    """alpha(x0, F(s)) on ``s_m`` (exact for a convex R), or a lower bound of it for a non-convex R.

    A non-convex R costs a shortest path per point, so alpha is exact on :data:`ALPHA_EXACT_POINTS`
    points of S and bounded below elsewhere by max(|x0 - F(s)|, alpha(s_j) - |s - s_j|) (a path in R
    is no shorter than the straight line, and alpha is 1-Lipschitz along S). A lower bound makes the
    intruder reach S no later than it can, so a guarantee computed from it still holds.
    """
    x = np.asarray(x0, dtype=float).reshape(2)
    s = np.asarray(s_m, dtype=float)
    if region.is_convex or s.size <= ALPHA_EXACT_POINTS:
        return region.alpha(x, s)
    sj = np.linspace(float(s.min()), float(s.max()), ALPHA_EXACT_POINTS)
    aj = region.alpha(x, sj)
    pts = region.boundary.point_at(s)
    straight = np.hypot(pts[..., 0] - x[0], pts[..., 1] - x[1])
    return np.maximum(straight, np.max(aj[None, :] - np.abs(s[:, None] - sj[None, :]), axis=1))


class BlindPlan(NamedTuple):
    """The blind posture from a loss: each boat from ``c0_m`` (its arc length then, rank order) to its
    barrier point ``b_m``, all arriving after ``duration_s``; ``speed_m_s`` = u_b, the fastest target's."""

    c0_m: tuple
    b_m: tuple
    duration_s: float
    speed_m_s: float


def _lam(plan: BlindPlan, t_s):
    if plan.duration_s <= 0:
        return np.ones_like(np.asarray(t_s, dtype=float))
    return np.clip(np.asarray(t_s, dtype=float) / plan.duration_s, 0.0, 1.0)


def blind_targets(plan: BlindPlan, t_s):
    """The blind posture's targets (n,) at ``t_s`` after it started: (1 - lam) c_i(0) + lam b_i.

    >>> p = BlindPlan(c0_m=(40.0, 50.0), b_m=(25.0, 75.0), duration_s=5.0, speed_m_s=5.0)
    >>> blind_targets(p, 0.0).tolist(), blind_targets(p, 2.0).tolist(), blind_targets(p, 60.0).tolist()
    ([40.0, 50.0], [34.0, 60.0], [25.0, 75.0])
    """
    lam = float(_lam(plan, t_s))
    return (1.0 - lam) * np.asarray(plan.c0_m, dtype=float) + lam * np.asarray(plan.b_m, dtype=float)


def blind_velocities(plan: BlindPlan, t_s):
    """d c_i* / dt (n,) at ``t_s`` (m/s): (b_i - c_i(0)) / T while the boats are on their way, then 0."""
    if plan.duration_s <= 0 or t_s >= plan.duration_s:
        return np.zeros(len(plan.c0_m))
    return (np.asarray(plan.b_m, dtype=float) - np.asarray(plan.c0_m, dtype=float)) / plan.duration_s


class BlindGuarantee(NamedTuple):
    """The blind guarantee (metres) and its terms; ``plan`` the posture it holds for."""

    value_m: float
    geometric_m: float
    lag_m: float
    latency_m: float
    sampling_m: float
    worst_s_m: float
    plan: BlindPlan

    def as_dict(self) -> dict:
        return {"blind_guarantee_m": self.value_m, "geometric_m": self.geometric_m, "lag_m": self.lag_m,
                "latency_m": self.latency_m, "sampling_m": self.sampling_m, "worst_s_m": self.worst_s_m,
                "speed_m_s": self.plan.speed_m_s, "duration_s": self.plan.duration_s}


@functools.lru_cache(maxsize=64)
def _lags(hull, v_r: float, speeds: tuple) -> tuple:
    """tracking_lag at each speed (one computation per hull, v_r and speed set; ~0.5 s)."""
    return tuple(float(v) for v in tracking_lag(np.asarray(speeds, dtype=float), hull, v_r))


def _geometric(c0, b, lam0, s):
    """max over s of max over lam in [lam0(s), 1] of min_i |(1 - lam) c0_i + lam b_i - s|, and its argmax s.

    The boats keep their order, so the nearest boat to s changes only where s is the midpoint of
    two adjacent boats; between such points the distance to one boat is |linear in lam|, largest
    at an end. The candidates per s are therefore lam0, 1 and the lam where s is the midpoint of
    boats i, i+1 (then the distance is half their gap). O(K n).
    """
    p0 = (1.0 - lam0)[:, None] * c0[None, :] + lam0[:, None] * b[None, :]             # (K, n) at lam0
    d = np.maximum(np.min(np.abs(p0 - s[:, None]), axis=1), np.min(np.abs(b[None, :] - s[:, None]), axis=1))
    if c0.size > 1:
        m0 = 0.5 * (c0[1:] + c0[:-1])                                                   # midpoints at lam = 0
        mb = 0.5 * (b[1:] + b[:-1])                                                     # and at lam = 1
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (s[:, None] - m0[None, :]) / (mb - m0)[None, :]                       # (K, n-1)
        ok = np.isfinite(lam) & (lam >= lam0[:, None]) & (lam <= 1.0)
        lam = np.where(ok, lam, 0.0)
        gap = (1.0 - lam) * (c0[1:] - c0[:-1])[None, :] + lam * (b[1:] - b[:-1])[None, :]
        d = np.maximum(d, np.max(np.where(ok, 0.5 * gap, -np.inf), axis=1))
    j = int(np.argmax(d))
    return float(d[j]), float(s[j])


def blind_guarantee(region, n, v_r, v_i, hull=None, *, c0_m, x0, elapsed_s=0.0, speed_m_s=None,
                    alpha_m=None):
    """The blind guarantee for an intruder last seen at ``x0`` (local m) ``elapsed_s`` before the posture
    starts, the n boats at ``c0_m`` (arc lengths, any order) then.

    ``speed_m_s`` None: u_b = v_r, the best (module docstring); else the posture with that u_b. ``alpha_m``: alpha(x0, F(s)) on the samples
    of S (``_samples``), when the caller has it.

    Examples
    --------
    >>> from guidance.geometry import Region
    >>> r = Region([[0, 0], [1000, 0], [1000, 800], [0, 800]], [[0, 0], [1000, 0]])
    >>> g = blind_guarantee(r, 5, 10.0, 15.0, c0_m=[100, 300, 500, 700, 900], x0=[500.0, 700.0])
    >>> round(g.geometric_m, 3), g.plan.duration_s          # already at the static barrier: L / (2n)
    (100.0, 0.0)
    >>> round(g.value_m - g.geometric_m, 3)                 # a kinematic hull: only the sampling term
    1.667
    """
    hull = KINEMATIC if hull is None else hull
    n = team_size(n, "blind_guarantee")
    v_r, v_i = float(v_r), float(v_i)
    speed_ratio(v_r, v_i)
    L = region.boundary.length_m
    c0 = np.sort(np.clip(np.asarray(c0_m, dtype=float).reshape(-1), 0.0, L))
    if c0.size != n:
        raise GuidanceError(f"blind_guarantee: c0_m holds {c0.size} boats, n = {n}")
    b = static_barrier(L, n)
    s = _samples(L)
    if alpha_m is None:
        alpha_m = alpha_lower_bound(region, x0, s)
    tau = np.maximum(np.asarray(alpha_m, dtype=float) / v_i - float(elapsed_s), 0.0)
    span = float(np.max(np.abs(b - c0)))
    ubs = (v_r if speed_m_s is None else min(check_positive(speed_m_s, "speed_m_s", "blind_guarantee"), v_r),)
    at = (v_r,) * len(ubs)           # the boats may move at up to v_r at the loss; the targets at u_b <= v_r
    lags = _lags(hull, v_r, at)
    h = s[1] - s[0]
    best = None
    for ub, u, lag in zip(ubs, at, lags):
        duration = span / ub
        lam0 = np.clip(tau / duration, 0.0, 1.0) if duration > 0 else np.ones_like(tau)
        geo, worst = _geometric(c0, b, lam0, s) if duration > 0 else (float(np.max(np.min(
            np.abs(b[None, :] - s[:, None]), axis=1))), math.nan)
        # between samples: the distance moves 1 per metre of s, and lam0 at most 1 / (v_i T) per metre
        # (alpha is 1-Lipschitz), which moves a boat at most span / (v_i T) = u_b / v_i per metre
        sampling = float(0.5 * h * (1.0 + ub / v_i))
        latency = u * hull.latency_s
        value = float(geo + sampling + lag + latency)
        if best is None or value < best.value_m - 1e-9:
            best = BlindGuarantee(value, geo, lag, latency, sampling, worst,
                                  BlindPlan(tuple(map(float, c0)), tuple(map(float, b)), float(duration), ub))
    return best


def blind_plan(region, n, v_r, v_i, hull=None, **kw) -> BlindPlan:
    """The blind posture with the best guarantee (:func:`blind_guarantee`'s ``plan``)."""
    return blind_guarantee(region, n, v_r, v_i, hull, **kw).plan


def site_blind_guarantee(region, n, v_r, v_i, hull=None, threat=None, *, elapsed_s=0.0, grid_m=None):
    """The worst blind guarantee over loss points x0 of R (a grid), the boats in formation at the loss.

    For each x0 the boats are at the tuned formation about a(x0) (gain k' of the dynamic
    certificate), and the intruder is lost ``elapsed_s`` before the
    blind posture starts (the daemon's hold-over). The grid's spacing is ``grid_m`` (default:
    R's larger side / 24); a loss point between grid points can give a larger value (the
    printed figure is for the grid). Returns (value_m, x0 of the worst, BlindGuarantee).
    """
    from .certified import threat_point

    hull = KINEMATIC if hull is None else hull
    d = dynamic_certificate(region, n, v_r, v_i, hull, threat)
    minx, miny, maxx, maxy = region.polygon.bounds
    step = float(grid_m) if grid_m else max(maxx - minx, maxy - miny) / 24.0
    xs = np.arange(minx + step / 2, maxx, step)
    ys = np.arange(miny + step / 2, maxy, step)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    pts = pts[region.contains(pts)]
    if pts.shape[0] == 0:
        raise GuidanceError("site_blind_guarantee: no grid point falls in R")
    s = _samples(region.boundary.length_m)
    alphas = region.path_lengths(pts, np.broadcast_to(region.boundary.point_at(s), (pts.shape[0], s.size, 2)))
    a_all = np.asarray(threat_point(region, pts), dtype=float).reshape(-1)
    c_all = formation_targets(region.boundary.length_m, n, d.gain, a_all)               # (P, n)
    worst = None
    for j in range(pts.shape[0]):
        g = blind_guarantee(region, n, v_r, v_i, hull, c0_m=c_all[j], x0=pts[j], elapsed_s=elapsed_s,
                            alpha_m=alphas[j])
        if worst is None or g.value_m > worst[2].value_m:
            worst = (g.value_m, pts[j], g)
    return worst


# ----------------------------------------------------------------------------
# the patrol posture chosen by the detection range
# ----------------------------------------------------------------------------
class PatrolPlan(NamedTuple):
    """The patrol posture F_g(L / 2) (``gain`` g) and the guarantee from it at first detection (m)."""

    gain: float
    value_m: float
    law_gain: float
    detection_range_m: float


def patrol_targets(length_m, n, gain):
    """The patrol posture F_g(L / 2): g L / 2 + (1 - g) b_i (g = 0: the static barrier)."""
    return formation_targets(length_m, team_size(n, "patrol_targets"), float(gain), 0.5 * float(length_m))


@functools.lru_cache(maxsize=64)
def _start_lag(hull, v_r: float) -> float:
    return float(tracking_lag([v_r], hull, v_r)[0])


def patrol_guarantee(region, n, v_r, v_i, hull=None, threat=None, *, detection_range_m, gain):
    """The guarantee from the patrol posture F_gain(L / 2) at first detection ``detection_range_m``
    from S, under the tuned law (module docstring). m."""
    hull = KINEMATIC if hull is None else hull
    n = team_size(n, "patrol_guarantee")
    d_m = float(detection_range_m)
    if not d_m >= 0:
        raise GuidanceError(f"patrol_guarantee: detection_range_m must be >= 0 (got {detection_range_m!r})")
    dyn = dynamic_certificate(region, n, v_r, v_i, hull, threat)
    return _patrol_value(region.boundary.length_m, n, float(v_r), float(v_i), dyn, _start_lag(hull, float(v_r)),
                         d_m, np.array([float(gain)]))[0]


def _patrol_value(L, n, v_r, v_i, dyn, start_lag, d_m, gains):
    """The patrol guarantee for each patrol gain in ``gains`` (G,)."""
    k = dyn.gain
    s = _samples(L)
    b = static_barrier(L, n)
    target = k * s[:, None] + (1.0 - k) * b[None, :]                         # (K, n) law targets at crossing s
    closed = v_r * d_m / v_i - start_lag
    out = np.empty(len(gains))
    for j, g in enumerate(gains):
        p = g * 0.5 * L + (1.0 - g) * b                                        # (n,)
        err = np.maximum(np.abs(p[None, :] - target) - closed, 0.0)
        per_s = np.min((1.0 - k) * np.abs(b[None, :] - s[:, None]) + err, axis=1)
        out[j] = float(np.max(per_s))
    h = s[1] - s[0]
    # per_s changes by at most (1 - k) + k = 1 per metre of s: half a spacing of sampling error
    return out + 0.5 * h + dyn.lag_m + dyn.latency_m + dyn.curvature_m


def patrol_plan(region, n, v_r, v_i, hull=None, threat=None, *, detection_range_m=None) -> PatrolPlan:
    """The patrol posture for a detection range: the g in [0, k'] with the smallest patrol guarantee
    (ties to the centred formation g = k'). ``detection_range_m`` None: the centred formation, as
    without sensing limits, and ``value_m`` nan (no detection range, no patrol guarantee)."""
    hull = KINEMATIC if hull is None else hull
    n = team_size(n, "patrol_plan")
    dyn = dynamic_certificate(region, n, v_r, v_i, hull, threat)
    if detection_range_m is None:
        return PatrolPlan(dyn.gain, math.nan, dyn.gain, math.nan)
    d_m = float(detection_range_m)
    if not d_m >= 0:
        raise GuidanceError(f"patrol_plan: detection_range_m must be >= 0 (got {detection_range_m!r})")
    gains = np.linspace(0.0, dyn.gain, PATROL_GAINS)
    vals = _patrol_value(region.boundary.length_m, n, float(v_r), float(v_i), dyn, _start_lag(hull, float(v_r)),
                         d_m, gains)
    best = float(np.min(vals))
    j = int(np.flatnonzero(vals <= best + PATROL_TIE_M)[-1])              # ties: the largest g (centred)
    return PatrolPlan(float(gains[j]), float(vals[j]), dyn.gain, d_m)
