"""Shared oracle for the margin and law tests: a dense brute force and random convex scenarios.

g = beta - k alpha is (1 + k)-Lipschitz along S (beta and alpha are both
1-Lipschitz in arc length), so sampling S every D metres finds the maximum
to within (1 + k) D / 2: the true value lies in [brute, brute + bound].
"""

import numpy as np
import shapely
from hypothesis import assume
from hypothesis import strategies as st

from guidance import Region

SAMPLES = 20001
REL = 1e-6


def brute(region, c, x, k, samples=SAMPLES):
    """Dense g on S: returns (W_brute, sides_brute (2n,), sampling error bound)."""
    b = region.boundary
    s = np.linspace(0.0, b.length_m, samples)
    c = np.asarray(c, dtype=float)
    alpha = region.alpha(np.asarray(x, dtype=float), s)
    g = np.min(np.abs(s[:, None] - c[None, :]), axis=1) - k * alpha
    bound = (1.0 + k) * (b.length_m / (samples - 1)) / 2.0
    # sides: [0, c1], [c1, m1], [m1, c2], ... [cn, L]
    mids = 0.5 * (c[:-1] + c[1:])
    bp = np.concatenate([[0.0], np.ravel(np.column_stack([c, np.append(mids, b.length_m)]))])
    g_bp = np.min(np.abs(bp[:, None] - c[None, :]), axis=1) - k * region.alpha(np.asarray(x, float), bp)
    sides = np.empty(2 * c.size)
    for j in range(2 * c.size):
        inside = (s >= bp[j]) & (s <= bp[j + 1])
        sides[j] = max(g_bp[j], g_bp[j + 1], g[inside].max() if inside.any() else -np.inf)
    return max(g.max(), g_bp.max()), sides, bound


def danger(region, c, x, k, s):
    return float(np.min(np.abs(np.asarray(c) - s)) - k * region.alpha(np.asarray(x, float), [s])[0])


def assert_within(exact, brute_value, bound):
    tol = REL * max(1.0, abs(brute_value))
    assert brute_value - tol <= exact <= brute_value + bound + tol, (exact, brute_value, bound)


@st.composite
def convex_scenario(draw, k_lo, k_hi):
    """Random convex R (hull of random points), S a chain of 2-8 consecutive hull vertices,
    n = 1..8 sorted boats (ends and coincident boats included), an intruder in R, k in range."""
    pts = draw(st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=3, max_size=14))
    hull = shapely.MultiPoint(pts).convex_hull
    assume(hull.geom_type == "Polygon" and hull.area > 10.0)
    ring = np.asarray(shapely.normalize(hull).exterior.coords)[:-1]
    m = ring.shape[0]
    edges = np.hypot(*np.diff(np.vstack([ring, ring[:1]]), axis=0).T)
    assume(edges.min() > 1e-3)
    chain = draw(st.integers(2, min(8, m)))
    start = draw(st.integers(0, m - 1))
    s_pts = ring[(start + np.arange(chain)) % m]
    if draw(st.booleans()):
        s_pts = s_pts[::-1]
    region = Region(shapely.Polygon(ring), s_pts)
    weights = np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=m, max_size=m)))
    assume(weights.sum() > 1e-6)
    x = (weights / weights.sum()) @ ring
    n = draw(st.integers(1, 8))
    frac = draw(st.lists(st.one_of(st.floats(0.0, 1.0), st.sampled_from([0.0, 1.0])), min_size=n, max_size=n))
    c = np.sort(np.array(frac)) * region.boundary.length_m
    if n >= 2 and draw(st.booleans()):
        c[1] = c[0]                                   # two boats at the same point
    k = draw(st.floats(k_lo, k_hi))
    return region, c, x, k
