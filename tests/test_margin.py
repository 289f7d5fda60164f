"""Side maxima (eq. 6) and escape margin (eq. 10) are exact (DESIGN sec. 2 and 6).

The oracle is a dense brute force: g = beta - k alpha on >= 20,001 equally
spaced points of S. g is (1 + k)-Lipschitz along S, so with spacing D the
true maximum lies in [brute, brute + (1 + k) D / 2]; an exact method must land
in that interval (to 1e-6 relative). For k > 1 this fails for any method that
looks only at side ends, which is what the paper's eq. 16 does.
"""

import doctest
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import guidance.margin
from guidance import (
    GuidanceError,
    Region,
    escape_margin,
    escape_margin_batch,
    margin_error_bound_m,
    side_maxima,
    side_maxima_batch,
)
from margin_oracle import REL, assert_within, brute, convex_scenario, danger


def check_against_brute(region, c, x, k):
    w, s_worst = escape_margin(region, c, x, k, 1.0)
    m_minus, m_plus = side_maxima(region, c, x, k, 1.0)
    w_b, sides_b, bound = brute(region, c, x, k)
    assert_within(w, w_b, bound)
    sides = np.ravel(np.column_stack([m_minus, m_plus]))
    for j in range(sides.size):
        assert_within(sides[j], sides_b[j], bound)
    # W is the max of the side maxima, and the worst point really has danger W
    assert w == pytest.approx(sides.max(), abs=1e-12)
    assert 0.0 <= s_worst <= region.boundary.length_m
    assert danger(region, c, x, k, s_worst) == pytest.approx(w, abs=1e-9 * max(1.0, abs(w)))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(convex_scenario(0.2, 1.0))
def test_exact_equals_dense_brute_force_k_at_most_1(scn):
    """DESIGN sec. 2, eq. 16: for k <= 1 the side ends give the exact side maxima."""
    check_against_brute(*scn)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(convex_scenario(1.0001, 3.0))
def test_exact_equals_dense_brute_force_k_above_1(scn):
    """DESIGN sec. 2: for k > 1 the closed-form interior candidates make the maxima exact."""
    check_against_brute(*scn)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(st.data())
def test_batch_equals_one_at_a_time(data):
    """The batch variants are the same function, row by row (convex R)."""
    region, c0, _, k = data.draw(convex_scenario(0.2, 3.0))
    rows = data.draw(st.integers(1, 6))
    n = c0.size
    length = region.boundary.length_m
    ring = np.asarray(region.polygon.exterior.coords)[:-1]
    cs, xs = [], []
    for _ in range(rows):
        frac = data.draw(st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n))
        cs.append(np.sort(frac) * length)
        w = np.array(data.draw(st.lists(st.floats(0.01, 1.0), min_size=ring.shape[0], max_size=ring.shape[0])))
        xs.append((w / w.sum()) @ ring)
    cs, xs = np.array(cs), np.array(xs)
    w_b, s_b = escape_margin_batch(region, cs, xs, k, 1.0)
    mm_b, mp_b = side_maxima_batch(region, cs, xs, k, 1.0)
    assert w_b.shape == (rows,) and mm_b.shape == (rows, n)
    for i in range(rows):
        w, s = escape_margin(region, cs[i], xs[i], k, 1.0)
        mm, mp = side_maxima(region, cs[i], xs[i], k, 1.0)
        assert w_b[i] == pytest.approx(w, abs=1e-11)
        # both paths return a true worst point (they may break a near-tie differently)
        assert danger(region, cs[i], xs[i], k, s_b[i]) == pytest.approx(w, abs=1e-9 * max(1.0, abs(w)))
        np.testing.assert_allclose(mm_b[i], mm, atol=1e-11)
        np.testing.assert_allclose(mp_b[i], mp, atol=1e-11)


# -- explicit cases ------------------------------------------------------------------
SEG10 = Region([(0, 0), (10, 0), (10, 10), (0, 10)], [(0, 0), (10, 0)])


def eq16_margin(c, x, k, length):
    """The paper's H form (eq. 16): danger at the gap midpoints and the ends only."""
    c = np.asarray(c, float)
    pts = np.concatenate([[0.0], 0.5 * (c[:-1] + c[1:]), [length]])
    beta = np.min(np.abs(pts[:, None] - c[None, :]), axis=1)
    return float(np.max(beta - k * np.hypot(pts - x[0], x[1])))


def test_k_above_1_worst_point_inside_a_side():
    """S = [0, 10], boats 6.03 and 9.45, intruder (4.38, 1.12), k = 1.52: the worst point is inside a side."""
    c, x, k = [6.03, 9.45], np.array([4.38, 1.12]), 1.52
    w, s = escape_margin(SEG10, c, x, k, 1.0)
    # closed form: minus side of boat 1, s* = s0 - h / sqrt(k^2 - 1)
    s_star = 4.38 - 1.12 / math.sqrt(k * k - 1)
    w_star = (6.03 - s_star) - k * math.hypot(s_star - 4.38, 1.12)
    assert s == pytest.approx(s_star, abs=1e-12)
    assert w == pytest.approx(w_star, abs=1e-12)
    assert w == pytest.approx(0.368, abs=1e-3)
    assert 0.0 < s < 6.03                                  # strictly inside S_1^-
    h_form = eq16_margin(c, x, k, 10.0)
    assert h_form == pytest.approx(-0.842, abs=1e-3)      # midpoints/ends say "safe"
    m_minus, m_plus = side_maxima(SEG10, c, x, k, 1.0)
    assert m_minus[0] == pytest.approx(w_star, abs=1e-12)
    w_b, _, bound = brute(SEG10, c, x, k)
    assert_within(w, w_b, bound)


def test_design_counterexample_margin():
    """DESIGN sec. 3: S = [0, 100], one boat at 50, intruder (50, 50), V_I 4.2, V_R 3: W = -0.51 m."""
    r = Region([(0, 0), (100, 0), (100, 1000), (0, 1000)], [(0, 0), (100, 0)])
    w, s = escape_margin(r, [50.0], [50.0, 50.0], 3.0, 4.2)
    assert w == pytest.approx(50 - (3 / 4.2) * math.hypot(50, 50), abs=1e-12)
    assert round(w, 2) == -0.51
    assert s == 0.0                                   # tie between both ends: the smaller s
    m_minus, m_plus = side_maxima(r, [50.0], [50.0, 50.0], 3.0, 4.2)
    assert m_minus[0] == m_plus[0] == w


def test_paper_five_boats_static_barrier_margin_matches_eq16():
    """k < 1 (paper sec. 5 speeds): W equals the H form of eq. 16 exactly."""
    r = Region([(0, 0), (100, 0), (100, 100), (0, 100)], [(0, 0), (100, 0)])
    c = [10.0, 30.0, 50.0, 70.0, 90.0]
    x = np.array([37.0, 20.0])
    w, s = escape_margin(r, c, x, 3.0, 4.2)
    assert w == pytest.approx(eq16_margin(c, x, 3.0 / 4.2, 100.0), abs=1e-12)
    assert s == 40.0


def test_boats_at_the_ends_and_coincident():
    c = [0.0, 0.0, 10.0]
    m_minus, m_plus = side_maxima(SEG10, c, [3.0, 2.0], 1.0, 2.0)
    k_a = lambda s: 0.5 * math.hypot(s - 3.0, 2.0)
    assert m_minus[0] == pytest.approx(-k_a(0.0))            # S_1^- = {P1}
    assert m_plus[0] == pytest.approx(-k_a(0.0))             # S_1^+ = [0, 0]
    assert m_minus[1] == pytest.approx(-k_a(0.0))
    assert m_plus[1] == pytest.approx(5.0 - k_a(5.0))
    assert m_plus[2] == pytest.approx(-k_a(10.0))            # S_3^+ = {P2}


def test_k_equal_1_uses_the_side_ends():
    """At k = 1 exactly the stationary point is at infinity: g is monotone on each side."""
    w, s = escape_margin(SEG10, [5.0], [2.0, 1.0], 1.0, 1.0)
    assert w == pytest.approx(max(5 - math.hypot(2, 1), 5 - math.hypot(8, 1)))
    assert s == 0.0


# -- non-convex R ------------------------------------------------------------------------
L_SHAPE = Region([(0, 0), (10, 0), (10, 4), (4, 4), (4, 10), (0, 10)], [(0, 10), (0, 0), (10, 0)])


@pytest.mark.parametrize(
    "c, x, k",
    [
        ([5.0, 12.0], [9.0, 2.0], 0.7),
        ([2.0, 9.0, 17.0], [2.0, 9.0], 1.0),
        ([5.0, 12.0], [9.0, 2.0], 1.6),
        ([1.0, 19.0], [3.0, 3.0], 2.5),
    ],
)
def test_nonconvex_margin_within_its_stated_bound(c, x, k):
    """Non-convex R: exact for k <= 1 (eq. 16 with the 1-Lipschitz geodesic alpha) and for k > 1
    (visibility pieces), over-estimating by at most margin_error_bound_m (the pieces' slack, the region's tolerance)."""
    w, s = escape_margin(L_SHAPE, c, x, k, 1.0)
    m_minus, m_plus = side_maxima(L_SHAPE, c, x, k, 1.0)
    w_b, sides_b, bound = brute(L_SHAPE, c, x, k)
    ours = margin_error_bound_m(L_SHAPE, k, 1.0)
    assert 0.0 < ours <= 2 * k * (guidance.margin.PIECE_SLACK * 20.0 + guidance.margin.cover_offset_m(L_SHAPE))
    tol = REL * max(1.0, abs(w_b))
    assert w_b - tol <= w <= w_b + bound + ours + tol
    sides = np.ravel(np.column_stack([m_minus, m_plus]))
    assert np.all(sides >= sides_b - tol) and np.all(sides <= sides_b + bound + ours + tol)
    assert danger(L_SHAPE, c, x, k, s) == pytest.approx(w, abs=1e-9)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(st.floats(0.05, 9.95), st.floats(0.05, 9.95),
       st.lists(st.floats(0.0, 20.0), min_size=1, max_size=5), st.floats(0.2, 3.0))
def test_nonconvex_random_within_bound(x0, x1, cs, k):
    """Random intruders in the L-shaped R (reflex corner): exact for k <= 1 (eq. 16 holds since
    the geodesic alpha is 1-Lipschitz along S) and for k > 1, within margin_error_bound_m."""
    x = (x0, x1)
    if not (x0 <= 4.0 or x1 <= 4.0):
        x = (x1 * 0.4, x0)                 # fold the missing square into the upper arm
    c = np.sort(cs)
    w, s = escape_margin(L_SHAPE, c, x, k, 1.0)
    w_b, sides_b, bound = brute(L_SHAPE, c, x, k)
    ours = margin_error_bound_m(L_SHAPE, k, 1.0)
    tol = REL * max(1.0, abs(w_b))
    assert w_b - tol <= w <= w_b + bound + ours + tol
    m_minus, m_plus = side_maxima(L_SHAPE, c, x, k, 1.0)
    sides = np.ravel(np.column_stack([m_minus, m_plus]))
    assert np.all(sides >= sides_b - tol) and np.all(sides <= sides_b + bound + ours + tol)


def test_error_bound_formula():
    assert margin_error_bound_m(SEG10, 3.0, 1.0) == 0.0
    delta = guidance.margin.cover_offset_m(L_SHAPE)
    assert margin_error_bound_m(L_SHAPE, 0.5, 1.0) == pytest.approx(2 * 0.5 * (guidance.margin.PIECE_SLACK * 20.0 + delta))
    assert margin_error_bound_m(L_SHAPE, 2.0, 1.0) == pytest.approx(2 * 2.0 * (guidance.margin.PIECE_SLACK * 20.0 + delta))


# -- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "c, x, v_r, v_i, fragment",
    [
        ([3.0, 2.0], [5, 5], 1, 1, "boat 1 at 2.0 m is before boat 0 at 3.0 m"),
        ([3.0, float("nan")], [5, 5], 1, 1, "boat 1 is not finite"),
        ([-1.0], [5, 5], 1, 1, "boat 0 is -1.0 m, outside S"),
        ([11.0], [5, 5], 1, 1, "outside S = [0, 10.0]"),
        ([], [5, 5], 1, 1, "n >= 1"),
        ([[1.0]], [5, 5], 1, 1, "shape (n,)"),
        ([1.0], [5, 5, 5], 1, 1, "x must have shape (2,)"),
        ([1.0], [5, float("inf")], 1, 1, "intruder: position is not finite"),
        ([1.0], [5, 5], 0.0, 1, "v_r must be finite and > 0"),
        ([1.0], [5, 5], 1, -2, "v_i must be finite and > 0"),
        ([1.0], [5, 5], "fast", 1, "must be numbers"),
    ],
)
def test_bad_input_raises_guidance_error(c, x, v_r, v_i, fragment):
    with pytest.raises(GuidanceError) as err:
        escape_margin(SEG10, c, x, v_r, v_i)
    assert fragment in str(err.value)
    with pytest.raises(GuidanceError):
        side_maxima(SEG10, c, x, v_r, v_i)


def test_bad_batch_input_names_the_row():
    with pytest.raises(GuidanceError, match="boat 1 of row 1"):
        escape_margin_batch(SEG10, [[1.0, 2.0], [3.0, 1.0]], [[5, 5], [5, 5]], 1, 1)
    with pytest.raises(GuidanceError, match=r"x must have shape \(2, 2\)"):
        escape_margin_batch(SEG10, [[1.0, 2.0], [3.0, 4.0]], [[5, 5]], 1, 1)
    with pytest.raises(GuidanceError, match="expected a guidance.Region"):
        escape_margin("not a region", [1.0], [5, 5], 1, 1)


def test_positions_within_rounding_of_the_ends_are_clamped():
    w, s = escape_margin(SEG10, [-1e-12, 10.0 + 1e-12], [5.0, 5.0], 1.0, 2.0)
    assert w == pytest.approx(5.0 - 0.5 * 5.0)
    assert s == 5.0


def test_docstring_examples():
    failed, tried = doctest.testmod(guidance.margin)
    assert tried >= 3 and failed == 0


def test_large_batch_is_processed_in_chunks_with_the_same_results():
    """Many rows on a 300-vertex arc: the batch is split into row chunks; results are unchanged."""
    th = np.linspace(np.pi * 1.1, np.pi * 1.9, 300)
    s_pts = np.column_stack([50 * np.cos(th), 50 * np.sin(th)])
    region = Region(np.vstack([s_pts, [[s_pts[-1, 0], 10.0], [s_pts[0, 0], 10.0]]]), s_pts)
    rng = np.random.default_rng(7)
    rows, n = 400, 6
    assert rows > guidance.margin._CHUNK_ELEMENTS // (2 * 300 + 2 * n + 2)      # really chunked
    cs = np.sort(rng.uniform(0, region.boundary.length_m, (rows, n)), axis=1)
    xs = np.column_stack([rng.uniform(-30, 30, rows), rng.uniform(-40, 5, rows)])
    assert region.contains(xs).all()
    for k in (0.7, 1.8):
        w_b, s_b = escape_margin_batch(region, cs, xs, k, 1.0)
        mm_b, mp_b = side_maxima_batch(region, cs, xs, k, 1.0)
        for i in range(0, rows, 37):
            w, s = escape_margin(region, cs[i], xs[i], k, 1.0)
            mm, mp = side_maxima(region, cs[i], xs[i], k, 1.0)
            assert w_b[i] == pytest.approx(w, abs=1e-11)
            assert danger(region, cs[i], xs[i], k, s_b[i]) == pytest.approx(w, abs=1e-9)
            np.testing.assert_allclose(mm_b[i], mm, atol=1e-11)
            np.testing.assert_allclose(mp_b[i], mp, atol=1e-11)


@pytest.mark.parametrize("k", [0.6, 1.0, 1.7])
@pytest.mark.parametrize("which", ["arc", "lshape"])
def test_one_kernel_batch_rows_equal_single_calls_to_the_last_bit(which, k):
    """Scalar, batch and the paper law's side maxima are one kernel: row b of a batch is the
    single call on row b, bit for bit, worst point included (convex and non-convex R)."""
    from guidance.margin import side_maxima_with_team
    if which == "arc":
        th = np.linspace(np.pi * 1.1, np.pi * 1.9, 40)
        s_pts = np.column_stack([50 * np.cos(th), 50 * np.sin(th)])
        region = Region(np.vstack([s_pts, [[s_pts[-1, 0], 10.0], [s_pts[0, 0], 10.0]]]), s_pts)
        xs = np.column_stack(np.linspace([-30, -40], [30, 5], 9).T)
    else:
        region = L_SHAPE
        xs = np.array([[9.0, 2.0], [2.0, 9.0], [3.0, 3.0], [1.0, 1.0], [3.9, 8.0], [9.5, 3.5], [0.5, 5.0],
                       [2.0, 2.0], [7.0, 1.0]])
    rng = np.random.default_rng(11)
    cs = np.sort(rng.uniform(0, region.boundary.length_m, (xs.shape[0], 4)), axis=1)
    cs[0, 1] = cs[0, 0]
    cs[1, 0] = 0.0
    kw = {}
    w_b, s_b = escape_margin_batch(region, cs, xs, k, 1.0, **kw)
    mm_b, mp_b = side_maxima_batch(region, cs, xs, k, 1.0, **kw)
    for i in range(xs.shape[0]):
        assert (w_b[i], s_b[i]) == escape_margin(region, cs[i], xs[i], k, 1.0, **kw)
        mm, mp = side_maxima(region, cs[i], xs[i], k, 1.0, **kw)
        assert mm.tolist() == mm_b[i].tolist() and mp.tolist() == mp_b[i].tolist()
        c, mm2, mp2 = side_maxima_with_team(region, cs[i], xs[i], k, 1.0, **kw)
        assert c.tolist() == cs[i].tolist() and mm2.tolist() == mm.tolist() and mp2.tolist() == mp.tolist()
        assert w_b[i] == max(mm.max(), mp.max())
