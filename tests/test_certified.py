"""The certified law, its certificate and team sizes (DESIGN sec. 3)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from guidance import GuidanceError, Region, escape_margin
from guidance.certified import (barrier_points, certificate, certified_law, certified_patrol_targets,
                                certified_targets, curvature_term, team_size_certified,
                                team_size_paper_claim, team_size_static, threat_interval, threat_point)
from guidance.sim import simulate

BOX = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
_X = np.linspace(0, 100, 11)
_BAY_S = np.column_stack([_X, 15 * ((_X - 50) / 50) ** 2])
BAY = Region(np.vstack([_BAY_S, [[100, 80], [0, 80]]]), _BAY_S)        # convex R, curved S
TENT = Region([[0, 0], [50, 20], [100, 0], [100, 80], [0, 80]], [[0, 0], [50, 20], [100, 0]])


def _straight_region(length, angle, height, pieces):
    """A straight S of `pieces` collinear edges at `angle`, R the rectangle above it."""
    u = np.array([math.cos(angle), math.sin(angle)])
    nrm = np.array([-u[1], u[0]])
    s = np.linspace(0, length, pieces + 1)
    S = s[:, None] * u
    ring = np.vstack([S, [S[-1] + height * nrm, S[0] + height * nrm]])
    return Region(ring, S)


@settings(max_examples=60, deadline=None)
@given(length=st.floats(1.0, 5000.0), angle=st.floats(-math.pi, math.pi), n=st.integers(1, 40),
       v_r=st.floats(0.1, 20.0), v_i=st.floats(0.1, 20.0), pieces=st.integers(1, 4))
def test_certificate_on_straight_s_is_one_minus_k_l_over_2n(length, angle, n, v_r, v_i, pieces):
    """DESIGN sec. 3: on a straight S the certificate is exactly eps* = (1 - k) L / (2n), k = min(V_R/V_I, 1)."""
    r = _straight_region(length, angle, 0.5 * length, pieces)
    k = min(v_r / v_i, 1.0)
    assert certificate(r, n, v_r, v_i) == pytest.approx((1 - k) * r.boundary.length_m / (2 * n), abs=1e-9)


def test_certificate_values():
    assert certificate(BOX, 5, 3.0, 4.2) == pytest.approx(2.857142857142857, abs=1e-12)
    assert certificate(BOX, 1, 3.0, 4.2) == pytest.approx(14.285714285714286, abs=1e-12)
    assert certificate(BOX, 3, 5.0, 4.2) == 0.0                       # k >= 1: boats shadow a(x)
    # curved S, convex R: the curvature term is k (L - |P1 P2|) / 2 (the chord is the shortest path)
    k = 3.0 / 4.2
    L = BAY.boundary.length_m
    assert certificate(BAY, 5, 3.0, 4.2) == pytest.approx((1 - k) * L / 10 + k * (L - 100.0) / 2, abs=1e-12)


def test_curvature_term_grid_agrees_with_closed_form_within_stated_bound():
    k = 3.0 / 4.2
    exact = curvature_term(BAY, k)
    assert exact > 1.0
    for h in (4.0, 1.0, 0.5):
        grid = curvature_term(BAY, k, grid_m=h)
        assert exact - k * h / math.sqrt(2) - 1e-12 <= grid <= exact + 1e-12
    # a tent poking into the water: the shortest P1-P2 path is S itself, no curvature term
    assert curvature_term(TENT, k) == pytest.approx(0.0, abs=1e-9)
    assert curvature_term(TENT, k, grid_m=1.0) <= 1e-9
    assert curvature_term(BOX, k) == 0.0


@pytest.mark.parametrize("region", [BOX, BAY, TENT], ids=["straight", "bay", "tent"])
@settings(max_examples=60, deadline=None)
@given(fx=st.floats(0, 1), fy=st.floats(0, 1))
def test_threat_point_satisfies_its_inequality(region, fx, fy):
    """|c(P) - a(x)| <= alpha(x, P) + max(lo - hi, 0) / 2 for every P of S (DESIGN sec. 3)."""
    minx, miny, maxx, maxy = region.polygon.bounds
    x = np.array([minx + fx * (maxx - minx), miny + fy * (maxy - miny)])
    if not region.contains(x):
        return
    a = float(threat_point(region, x))
    lo, hi = threat_interval(region, x)
    s = np.linspace(0, region.boundary.length_m, 2001)
    alpha = region.alpha(x, s)
    slack = max(float(lo - hi), 0.0) / 2
    assert np.all(np.abs(s - a) <= alpha + slack + 1e-9)
    assert 0.0 <= a <= region.boundary.length_m
    # lo and hi are the closed forms of max (c - alpha) and min (c + alpha); Region treats a path
    # that grazes a reflex corner within its tolerance as straight, hence the loose abs for the tent
    tol = 1e-6 if region.is_convex else 1e-3
    assert float(lo) == pytest.approx(np.max(s - alpha), abs=tol)
    assert float(hi) == pytest.approx(np.min(s + alpha), abs=tol)


@pytest.mark.parametrize("region", [BOX, BAY], ids=["straight", "bay"])
@settings(max_examples=60, deadline=None)
@given(p=st.tuples(st.floats(1, 99), st.floats(16, 79)), q=st.tuples(st.floats(1, 99), st.floats(16, 79)))
def test_threat_point_is_1_lipschitz(region, p, q):
    """a(x) moves at most as fast as the intruder: |a(p) - a(q)| <= |p - q| (convex R)."""
    p, q = np.array(p), np.array(q)
    assert abs(float(threat_point(region, p)) - float(threat_point(region, q))) <= np.hypot(*(p - q)) + 1e-9


@settings(max_examples=100, deadline=None)
@given(c=st.lists(st.floats(0, 100), min_size=1, max_size=8), x=st.tuples(st.floats(0, 100), st.floats(0.1, 80)),
       dt=st.floats(0.001, 2.0), v_r=st.floats(0.5, 6.0))
def test_certified_law_bounded_reaches_target_keeps_order(c, x, dt, v_r):
    c = np.sort(np.array(c))
    u = certified_law(BOX, c, x, v_r, 4.2, dt=dt)
    target = certified_targets(BOX, c.size, x, v_r, 4.2)
    assert np.all(np.abs(u) <= v_r + 1e-12)
    close = np.abs(target - c) <= v_r * dt
    assert np.allclose((c + u * dt)[close], target[close], atol=1e-9)
    assert np.all(np.diff(c + u * dt) >= -1e-9)                         # eq. 2: no passing


def test_targets_and_patrol_posture():
    k = 3.0 / 4.2
    b = barrier_points(100.0, 5)
    assert b.tolist() == [10.0, 30.0, 50.0, 70.0, 90.0]
    assert np.allclose(certified_targets(BOX, 5, [30.0, 40.0], 3.0, 4.2), k * 30 + (1 - k) * b)
    patrol = certified_patrol_targets(BOX, 5, 3.0, 4.2)
    assert np.allclose(patrol, k * 50 + (1 - k) * b)
    assert np.allclose(patrol + patrol[::-1], 100.0)                    # symmetric about L / 2
    assert np.allclose(certified_patrol_targets(BOX, 3, 5.0, 4.2), 50.0)   # k >= 1: all at a = L / 2


def test_margin_stays_below_certificate_along_a_run():
    """DESIGN sec. 3: from formation, W(t) <= eps* at all times, whatever the intruder does."""
    dt = 0.01
    res = simulate(BOX, v_r=3.0, v_i=4.2, intruder_start=[20.0, 60.0], attacker="greedy", law="certified",
                   n=5, boats_start="formation", dt_s=dt, t_max_s=100)
    cert = certificate(BOX, 5, 3.0, 4.2)
    w = [escape_margin(BOX, res.boats_s_m[i], res.intruders_xy_m[i, 0], 3.0, 4.2)[0]
         for i in range(0, res.t_s.size, 25)]
    assert max(w) <= cert + (3.0 + 4.2) * dt
    assert max(w) > cert - 0.5            # the greedy intruder does press the bound


def test_team_sizes():
    assert team_size_static(100.0, 10.0) == 5
    assert team_size_static(100.0, 9.99) == 6
    assert team_size_static(100.0, 0.0) is None
    # eq. 20: L / (2n) <= eps + d k  ->  n >= 100 / (2 (1 + 50 * 3 / 4.2))
    assert team_size_paper_claim(100.0, 1.0, 50.0, 3.0, 4.2) == math.ceil(100 / (2 * (1 + 50 * 3 / 4.2)))
    assert team_size_paper_claim(100.0, 0.0, 0.0, 3.0, 4.2) is None
    for eps in (0.5, 1.0, 2.857142857142857, 3.0, 14.3):
        n = team_size_certified(BOX, eps, 3.0, 4.2)
        assert certificate(BOX, n, 3.0, 4.2) <= eps
        assert n == 1 or certificate(BOX, n - 1, 3.0, 4.2) > eps
    assert team_size_certified(BOX, 0.0, 3.0, 4.2) is None
    assert team_size_certified(BOX, 0.0, 5.0, 4.2) == 1
    curv = curvature_term(BAY, 3.0 / 4.2)
    assert team_size_certified(BAY, curv * 0.99, 3.0, 4.2) is None     # below the curvature term: no n
    n = team_size_certified(BAY, curv + 1.0, 3.0, 4.2)
    assert certificate(BAY, n, 3.0, 4.2) <= curv + 1.0 < certificate(BAY, n - 1, 3.0, 4.2)


def test_bad_inputs_are_named():
    with pytest.raises(GuidanceError, match="v_r"):
        certificate(BOX, 5, 0.0, 4.2)
    with pytest.raises(GuidanceError, match="n: "):
        certificate(BOX, 0, 3.0, 4.2)
    with pytest.raises(GuidanceError, match="dt"):
        certified_law(BOX, [50.0], [50.0, 50.0], 3.0, 4.2, dt=0.0)


def test_team_size_certified_is_immediate_and_none_for_a_hopeless_eps():
    """A tiny eps needs more boats than n_max: None at once (it used to count down from 1e300)."""
    from guidance import Boundary, Region
    from guidance.certified import certificate, team_size_certified

    b = Boundary([[0, 0], [100, 0]])
    r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], b)
    assert team_size_certified(r, 1e-300, 3.0, 4.2) is None
    for eps in (0.5, 2.857142857142857, 3.0, 14.3):
        n = team_size_certified(r, eps, 3.0, 4.2)
        assert certificate(r, n, 3.0, 4.2) <= eps < (certificate(r, n - 1, 3.0, 4.2) if n > 1 else float("inf"))
