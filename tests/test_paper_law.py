"""The paper's law (eq. 7 / 17) and the static barrier (sec. 4.3), DESIGN sec. 2.

Invariants checked: each boat runs toward its more dangerous side (judged by
an independent brute force), exact and 1e-9 m ties give 0, a boat never moves
into a neighbour it touches (or is within the minimum spacing of) nor off
the ends of S (eq. 2), the boundary layer is v_r clip(dM / delta), and for
k <= 1 the law is eq. 17 written with the H numbers of eq. 16.
"""

import doctest
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import importlib
from guidance import (
    TIE_TOL_M,
    GuidanceError,
    Region,
    escape_margin,
    paper_law,
    paper_law_batch,
    side_maxima,
    static_barrier,
)
from guidance.team import order_constraint, sign_rule
from margin_oracle import brute, convex_scenario

SLOW = dict(deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
SEG100 = Region([(0, 0), (100, 0), (100, 100), (0, 100)], [(0, 0), (100, 0)])


@settings(max_examples=80, **SLOW)
@given(convex_scenario(0.2, 3.0))
def test_law_moves_toward_the_larger_side(scn):
    """Eq. 7: u_i = +v_r when M_i^+ clearly exceeds M_i^- (by more than the brute force's
    error), -v_r in the opposite case, unless the order constraint blocks the move."""
    region, c, x, k = scn
    u = paper_law(region, c, x, k, 1.0)
    _, sides, bound = brute(region, c, x, k)
    m_minus, m_plus = sides[0::2], sides[1::2]
    clear = 2 * bound + 1e-6
    length = region.boundary.length_m
    ahead = np.append(np.diff(c), length - c[-1])
    behind = np.insert(np.diff(c), 0, c[0])
    for i in range(c.size):
        if m_plus[i] - m_minus[i] > clear:
            assert u[i] == (k if ahead[i] > TIE_TOL_M else 0.0)
        elif m_minus[i] - m_plus[i] > clear:
            assert u[i] == (-k if behind[i] > TIE_TOL_M else 0.0)
        assert u[i] in (-k, 0.0, k)


@settings(max_examples=80, **SLOW)
@given(convex_scenario(0.2, 3.0), st.floats(0.0, 5.0), st.floats(0.0, 3.0))
def test_law_never_moves_into_a_neighbour_or_off_s(scn, spacing, delta):
    """Eq. 2: a boat within min spacing of a neighbour never moves toward it; none leaves S."""
    region, c, x, k = scn
    u = paper_law(region, c, x, k, 1.0, delta_m=delta, min_spacing_m=spacing)
    assert np.all(np.abs(u) <= k)
    gaps = np.diff(c)
    touching = gaps <= spacing + TIE_TOL_M
    assert not np.any(touching & (u[:-1] > 0)), (c, u)
    assert not np.any(touching & (u[1:] < 0)), (c, u)
    if c[0] <= TIE_TOL_M:
        assert u[0] >= 0
    if c[-1] >= region.boundary.length_m - TIE_TOL_M:
        assert u[-1] <= 0


def test_coincident_boats_do_not_pass_each_other():
    """k = 2: two boats at 40, intruder just right of them (hand-computed side maxima)."""
    x_right, x_left = (45.0, 0.5), (35.0, 0.5)
    # both want +; the rear one is at its neighbour and waits, the front one goes
    assert paper_law(SEG100, [40.0, 40.0], x_right, 8.4, 4.2).tolist() == [0.0, 8.4]
    # mirror image: the rear one goes left, the front one ties (both its sides peak at 40)
    assert paper_law(SEG100, [40.0, 40.0], x_left, 8.4, 4.2).tolist() == [-8.4, 0.0]
    # within the minimum spacing the rear boat also waits ...
    assert paper_law(SEG100, [40.0, 44.0], x_right, 8.4, 4.2, min_spacing_m=5.0).tolist() == [0.0, 8.4]
    # ... and outside it both close in on the intruder
    assert paper_law(SEG100, [40.0, 46.0], x_right, 8.4, 4.2, min_spacing_m=5.0).tolist() == [8.4, -8.4]
    assert paper_law(SEG100, [40.0, 46.0], x_right, 8.4, 4.2, min_spacing_m=6.0).tolist() == [0.0, 0.0]


def test_a_boat_at_an_end_of_s_is_never_sent_off_it():
    """At P1 the minus side is {P1}, which the plus side contains, so eq. 7 gives u >= 0 there;
    the law's end-of-S clamp is the safety net for commands computed from rounded maxima."""
    u = paper_law(SEG100, [0.0, 100.0], [50.0, 1.0], 3.0, 4.2)
    assert u.tolist() == [3.0, -3.0]
    c = np.array([[0.0, 50.0, 100.0]])
    m_minus = np.array([[1.0, 0.0, -1.0]])     # boat 1 would go -, boat 3 +: both off S
    m_plus = np.array([[-1.0, 0.0, 1.0]])
    u = order_constraint(c, sign_rule(m_minus, m_plus, 3.0, 0.0), 0.0, 100.0)
    assert u.tolist() == [[0.0, 0.0, 0.0]]


def test_exact_tie_gives_zero():
    """Static barrier, intruder on the perpendicular through the middle boat: sides tie exactly."""
    c = static_barrier(100.0, 5)
    u = paper_law(SEG100, c, [50.0, 30.0], 3.0, 4.2)
    assert u[2] == 0.0
    assert u[0] > 0 and u[1] > 0 and u[3] < 0 and u[4] < 0          # the others close in


def test_tie_tolerance_is_1e_9_m():
    c = static_barrier(100.0, 5)
    m_minus, m_plus = side_maxima(SEG100, c, [50.0 + 1e-10, 30.0], 3.0, 4.2)
    assert 0 < abs(m_plus[2] - m_minus[2]) <= TIE_TOL_M               # a float difference ...
    assert paper_law(SEG100, c, [50.0 + 1e-10, 30.0], 3.0, 4.2)[2] == 0.0   # ... is a tie
    m_minus, m_plus = side_maxima(SEG100, c, [50.0 + 1e-6, 30.0], 3.0, 4.2)
    assert abs(m_plus[2] - m_minus[2]) > TIE_TOL_M
    assert paper_law(SEG100, c, [50.0 + 1e-6, 30.0], 3.0, 4.2)[2] == 3.0


@settings(max_examples=60, **SLOW)
@given(convex_scenario(0.2, 3.0), st.floats(1e-3, 10.0))
def test_boundary_layer_is_a_clipped_ratio(scn, delta):
    """DESIGN sec. 2: u_i = v_r clip((M_i^+ - M_i^-) / delta, -1, 1) (before eq. 2 blocking)."""
    region, c, x, k = scn
    m_minus, m_plus = side_maxima(region, c, x, k, 1.0)
    u = paper_law(region, c, x, k, 1.0, delta_m=delta)
    expected = k * np.clip((m_plus - m_minus) / delta, -1, 1)
    expected[np.abs(m_plus - m_minus) <= TIE_TOL_M] = 0.0
    free = (u != 0) | (expected == 0)
    np.testing.assert_allclose(u[free], expected[free], rtol=1e-12, atol=1e-15)
    blocked = ~free
    # a zeroed command must be one the order constraint forbids
    length = region.boundary.length_m
    ahead = np.append(np.diff(c), length - c[-1])
    behind = np.insert(np.diff(c), 0, c[0])
    assert np.all(((expected > 0) & (ahead <= TIE_TOL_M) | (expected < 0) & (behind <= TIE_TOL_M))[blocked])


def h_numbers(c, x, k, length):
    """Eq. 16 written out for a straight S on the x axis (independent of guidance.margin)."""
    c = np.asarray(c, float)
    n = c.size
    a = lambda s: math.hypot(s - x[0], x[1])
    h_minus = [c[0] - k * a(0.0)] + [(c[i] - c[i - 1]) / 2 - k * a((c[i] + c[i - 1]) / 2) for i in range(1, n)]
    h_plus = [(c[i + 1] - c[i]) / 2 - k * a((c[i] + c[i + 1]) / 2) for i in range(n - 1)]
    h_plus += [length - c[-1] - k * a(length)]
    return np.array(h_minus), np.array(h_plus)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.floats(0.5, 99.5), min_size=1, max_size=8, unique=True),
       st.floats(-20.0, 120.0), st.floats(0.5, 80.0), st.floats(0.2, 1.0))
def test_k_at_most_1_is_eq17(cs, x0, x1, k):
    """For k <= 1 eq. 7 with exact side maxima equals eq. 17 with the H numbers of eq. 16."""
    c = np.sort(cs)
    x = (x0, x1)
    h_minus, h_plus = h_numbers(c, x, k, 100.0)
    m_minus, m_plus = side_maxima(SEG100, c, x, k, 1.0)
    np.testing.assert_allclose(m_minus, h_minus, atol=1e-9)
    np.testing.assert_allclose(m_plus, h_plus, atol=1e-9)
    u = paper_law(SEG100, c, x, k, 1.0)
    d = h_plus - h_minus
    clear = np.abs(d) > 1e-6
    np.testing.assert_array_equal(u[clear], k * np.sign(d[clear]))


@settings(max_examples=30, **SLOW)
@given(st.data())
def test_batch_equals_one_at_a_time(data):
    region, c0, _, k = data.draw(convex_scenario(0.2, 3.0))
    rows = data.draw(st.integers(1, 5))
    length = region.boundary.length_m
    ring = np.asarray(region.polygon.exterior.coords)[:-1]
    cs = np.sort(np.array([data.draw(st.lists(st.floats(0, 1), min_size=c0.size, max_size=c0.size))
                           for _ in range(rows)]), axis=1) * length
    w = np.array([data.draw(st.lists(st.floats(0.01, 1), min_size=len(ring), max_size=len(ring)))
                  for _ in range(rows)])
    xs = (w / w.sum(axis=1, keepdims=True)) @ ring
    delta = data.draw(st.sampled_from([0.0, 0.5]))
    spacing = data.draw(st.sampled_from([0.0, 2.0]))
    ub = paper_law_batch(region, cs, xs, k, 1.0, delta_m=delta, min_spacing_m=spacing)
    assert ub.shape == cs.shape
    for i in range(rows):
        u = paper_law(region, cs[i], xs[i], k, 1.0, delta_m=delta, min_spacing_m=spacing)
        np.testing.assert_allclose(ub[i], u, atol=1e-12)


def test_k_above_1_law_is_eq7_not_eq17():
    """For k > 1 eq. 17 (midpoints and ends) can point a boat the wrong way; we apply eq. 7."""
    seg = Region([(0, 0), (10, 0), (10, 10), (0, 10)], [(0, 0), (10, 0)])
    c, x, k = [8.42, 9.47], (7.44, 2.48), 2.27
    h_minus, h_plus = h_numbers(c, x, k, 10.0)
    assert h_plus[0] - h_minus[0] > 3.0                   # eq. 17 would send boat 1 toward P2
    m_minus, m_plus = side_maxima(seg, c, x, k, 1.0)
    assert m_minus[0] - m_plus[0] > 1.9                   # the real danger is behind it (s < 8.42)
    _, sides, bound = brute(seg, c, x, k)
    assert sides[0] - sides[1] > 1.9
    assert paper_law(seg, c, x, k, 1.0)[0] == -k


# -- static barrier ----------------------------------------------------------------------
def test_static_barrier_positions_and_gap():
    np.testing.assert_allclose(static_barrier(100.0, 5), [10, 30, 50, 70, 90])
    np.testing.assert_allclose(static_barrier(7.0, 1), [3.5])
    # sec. 4.3: the largest distance from a point of S to the nearest boat is L / (2n)
    c = static_barrier(100.0, 4)
    w, _ = escape_margin(SEG100, c, [50.0, 50.0], 1e-9, 1.0)
    assert w == pytest.approx(100.0 / 8, abs=1e-6)


@pytest.mark.parametrize("args, fragment", [
    ((0.0, 3), "length_m must be finite and > 0"),
    ((float("nan"), 3), "length_m must be finite and > 0"),
    ((10.0, 0), "n must be an integer >= 1"),
    ((10.0, 2.5), "n must be an integer >= 1"),
    (("ten", 2), "length_m must be a number"),
])
def test_static_barrier_rejects_bad_input(args, fragment):
    with pytest.raises(GuidanceError, match=fragment):
        static_barrier(*args)


@pytest.mark.parametrize("kw, fragment", [
    ({"delta_m": -1.0}, "delta_m must be finite and >= 0"),
    ({"min_spacing_m": float("inf")}, "min_spacing_m must be finite and >= 0"),
    ({"delta_m": "wide"}, "delta_m must be a number"),
])
def test_law_rejects_bad_options(kw, fragment):
    with pytest.raises(GuidanceError, match=fragment):
        paper_law(SEG100, [50.0], [50.0, 50.0], 3.0, 4.2, **kw)
    with pytest.raises(TypeError):
        paper_law(SEG100, [50.0], [50.0, 50.0], 3.0, 4.2, delta=1.0)    # misspelt keyword


def test_docstring_examples():
    failed, tried = doctest.testmod(importlib.import_module("guidance.paper_law"))
    assert tried >= 3 and failed == 0
