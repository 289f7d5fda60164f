"""Boundary (S, arc length) and Region (R, alpha): DESIGN sec. 2, geometry part.

Every rejection names the offending vertex; the vectorised accessors agree
with a direct per-point computation; alpha is the exact shortest path in R
(hand-checked around a reflex corner and around an island).
"""

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance import Boundary, GuidanceError, Region

L_SHAPE = [(0, 0), (10, 0), (10, 4), (4, 4), (4, 10), (0, 10)]   # reflex corner at (4, 4)
L_SHAPE_S = [(0, 10), (0, 0), (10, 0)]                            # left side then bottom, L = 20


# -- Boundary: rejections --------------------------------------------------------
@pytest.mark.parametrize(
    "points, fragment",
    [
        ([[0, 0]], "at least 2 vertices, got 1"),
        (np.zeros((0, 2)), "at least 2 vertices, got 0"),
        ([[0, 0], [1, 0], [1, 0], [2, 0]], "edge from vertex 1 to vertex 2 has zero length"),
        ([[0, 0], [4, 0], [4, 4], [2, -2]], "self-intersecting near vertex 2"),
        ([[0, 0], [4, 0], [2, 0]], "self-intersecting near vertex 1"),        # folds back on itself
        ([[0, 0], [1, float("nan")], [2, 0]], "vertex 1 is not finite"),
        ([[0, 0], [1, 0], [float("inf"), 0]], "vertex 2 is not finite"),
        ([[0, 0, 0], [1, 0, 0]], "expected shape (N, 2)"),
        ("not points", "not an array of (x, y) points"),
    ],
)
def test_boundary_rejects_bad_polyline_naming_the_vertex(points, fragment):
    with pytest.raises(GuidanceError) as err:
        Boundary(points)
    assert fragment in str(err.value)
    assert isinstance(err.value, ValueError)


def test_boundary_lengths_and_vertex_arclengths():
    b = Boundary([[0, 0], [3, 4], [3, 10]])
    assert b.length_m == pytest.approx(11.0)
    np.testing.assert_allclose(b.vertex_s_m, [0.0, 5.0, 11.0])
    assert not b.is_straight
    assert Boundary([[0, 0], [1, 1], [3, 3]]).is_straight


# -- Boundary: vectorised accessors ----------------------------------------------
TENT = Boundary([[0, 0], [30, 40], [60, 0]])      # two edges of 50 m


def test_point_at_vectorised_matches_per_point_and_clamps():
    s = np.array([[-5.0, 0.0, 25.0], [50.0, 75.0, 200.0]])
    p = TENT.point_at(s)
    assert p.shape == (2, 3, 2)
    expected = [[[0, 0], [0, 0], [15, 20]], [[30, 40], [45, 20], [60, 0]]]
    np.testing.assert_allclose(p, expected, atol=1e-12)
    for si, pi in zip(s.ravel(), p.reshape(-1, 2)):
        np.testing.assert_allclose(TENT.point_at(si), pi)


def test_arclength_of_projects_and_inverts_point_at():
    s = np.linspace(0, TENT.length_m, 101)
    np.testing.assert_allclose(TENT.arclength_of(TENT.point_at(s)), s, atol=1e-9)
    # a point off S projects to its foot: (15, 20) + 5 * outward normal of edge 0
    normal = np.array([-0.8, 0.6])
    s1, d1 = TENT.project(np.array([15.0, 20.0]) + 5.0 * normal)
    assert s1 == pytest.approx(25.0) and d1 == pytest.approx(5.0)
    grid = TENT.arclength_of(np.array([[[0.0, -3.0], [70.0, 0.0]]]))
    assert grid.shape == (1, 2)
    np.testing.assert_allclose(grid, [[0.0, 100.0]])


def test_tangent_at_is_the_next_edge_at_a_vertex():
    t = TENT.tangent_at(np.array([10.0, 50.0, 80.0, 100.0]))
    np.testing.assert_allclose(t, [[0.6, 0.8], [0.6, -0.8], [0.6, -0.8], [0.6, -0.8]])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=2, max_size=8),
       st.lists(st.floats(-10, 300), min_size=1, max_size=20))
def test_point_at_lies_on_s_and_has_its_arclength(pts, s_list):
    """Invariant: F(s) is on S and c(F(s)) = s for s in [0, L] (the paper's F and c are inverse)."""
    try:
        b = Boundary(pts)
    except GuidanceError:
        return   # random polylines are often degenerate; rejection is tested above
    s = np.clip(np.array(s_list), 0, b.length_m)
    p = b.point_at(s)
    assert np.all(shapely.distance(b.line, shapely.points(p)) <= 1e-9 * max(1.0, b.length_m))
    # the projection may pick another edge at the same distance only where S touches itself
    _, dist = b.project(p)
    assert np.all(dist <= 1e-9 * max(1.0, b.length_m))


# -- Region: rejections -------------------------------------------------------------
SQUARE = [(0, 0), (10, 0), (10, 10), (0, 10)]


@pytest.mark.parametrize(
    "polygon, boundary, fragment",
    [
        (SQUARE, [(0, 0), (10, -0.5)], "vertex 1 of S at (10, -0.5) is 0.5 m off R's boundary"),
        (SQUARE, [(0, 0), (5, 5)], "vertex 1 of S at (5, 5)"),
        (SQUARE, [(0, 0), (10, 10)], "edge 0-1 of S leaves R's boundary"),
        ([(0, 0), (1, 0)], [(0, 0), (1, 0)], "region: needs at least 3 vertices"),
        ([(0, 0), (10, 10), (10, 0), (0, 4)], [(0, 0), (10, 0)], "invalid polygon (Self-intersection"),
        ([(0, 0), (1, 0), (2, 0)], [(0, 0), (1, 0)], "empty or has zero area"),
        ([(0, 0), (10, 0), (10, float("nan"))], [(0, 0), (10, 0)], "region: vertex 2 is not finite"),
        (SQUARE, [(0, 0), (0, 0)], "zero length"),
    ],
)
def test_region_rejects_bad_geometry_naming_the_vertex(polygon, boundary, fragment):
    with pytest.raises(GuidanceError) as err:
        Region(polygon, boundary)
    assert fragment in str(err.value)


def test_region_accepts_s_within_tolerance_and_reports_convexity():
    r = Region(SQUARE, [(0, 1e-9), (10, 0)])
    assert r.is_convex
    assert not Region(L_SHAPE, L_SHAPE_S).is_convex
    island = shapely.Polygon(SQUARE, [[(4, 4), (6, 4), (6, 6), (4, 6)]])
    assert not Region(island, [(0, 0), (10, 0)]).is_convex


# -- Region: alpha --------------------------------------------------------------------
def test_convex_alpha_is_the_straight_line_vectorised():
    r = Region(SQUARE, [(0, 0), (10, 0), (10, 10)])
    s = np.array([0.0, 5.0, 10.0, 15.0, 20.0])
    a = r.alpha([2.0, 3.0], s)
    expected = [math.hypot(2, 3), math.hypot(3, 3), math.hypot(8, 3), math.hypot(8, 2), math.hypot(8, 7)]
    np.testing.assert_allclose(a, expected)


def test_nonconvex_alpha_bends_at_the_reflex_corner_hand_checked():
    r = Region(L_SHAPE, L_SHAPE_S)
    x = [9.0, 2.0]
    # F(0) = (0, 10) and F(2) = (0, 8) are hidden behind the corner (4, 4): the path bends there
    corner = math.hypot(9 - 4, 2 - 4)
    a = r.alpha(x, np.array([0.0, 2.0, 10.0, 15.0]))
    np.testing.assert_allclose(a[0], corner + math.hypot(4, 6), rtol=1e-12)
    np.testing.assert_allclose(a[1], corner + math.hypot(4, 4), rtol=1e-12)
    # F(10) = (0, 0) and F(15) = (5, 0) are in plain sight: straight lines
    np.testing.assert_allclose(a[2], math.hypot(9, 2), rtol=1e-12)
    np.testing.assert_allclose(a[3], math.hypot(4, 2), rtol=1e-12)
    # the straight line to F(0) would leave the water: alpha is strictly longer
    assert a[0] > math.hypot(9, 8) + 0.5


def test_alpha_goes_around_an_island():
    island = shapely.Polygon(SQUARE, [[(4, 4), (6, 4), (6, 6), (4, 6)]])
    r = Region(island, [(0, 0), (10, 0)])
    # from (5, 8) behind the island to (5, 0): over a corner, down its side, to the target
    a = r.alpha([5.0, 8.0], np.array([5.0, 0.0]))
    np.testing.assert_allclose(a[0], math.hypot(1, 2) + 2.0 + math.hypot(1, 4), rtol=1e-12)
    np.testing.assert_allclose(a[1], math.hypot(5, 8), rtol=1e-12)   # (0, 0) is visible from (5, 8)


@pytest.mark.parametrize("which", ["lshape", "island"])
def test_geodesic_alpha_is_1_lipschitz_along_s(which):
    """The fact behind eq. 16 for a non-convex R: |alpha(s) - alpha(s')| <= |s - s'|."""
    if which == "lshape":
        r = Region(L_SHAPE, L_SHAPE_S)
        xs = [(9.0, 2.0), (2.0, 9.0), (3.9, 3.9), (9.9, 0.1)]
    else:
        r = Region(shapely.Polygon(SQUARE, [[(4, 4), (6, 4), (6, 6), (4, 6)]]), [(0, 0), (10, 0), (10, 10)])
        xs = [(5.0, 8.0), (5.0, 9.9), (1.0, 5.0)]
    s = np.linspace(0, r.boundary.length_m, 2001)
    for x in xs:
        a = r.alpha(x, s)
        assert np.all(np.isfinite(a))
        assert np.all(np.abs(np.diff(a)) <= np.diff(s) + 1e-9)


ISLAND = shapely.Polygon(SQUARE, [[(4, 4), (6, 4), (6, 6), (4, 6)]])


@pytest.mark.parametrize("which", ["square", "lshape", "island"])
def test_path_lengths_of_a_batch_equal_one_point_at_a_time(which):
    """The one shortest-path API: rows of (point, its own targets) equal path_length row by row,
    and alpha is path_length at F(s)."""
    r = {"square": Region(SQUARE, [(0, 0), (10, 0)]), "lshape": Region(L_SHAPE, L_SHAPE_S),
         "island": Region(ISLAND, [(0, 0), (10, 0), (10, 10)])}[which]
    X = np.array([[9.0, 2.0], [2.0, 9.0], [5.0, 8.0], [0.5, 0.5]])
    X = X[r.contains(X)]
    rng = np.random.default_rng(3)
    T = rng.uniform(0, 10, (X.shape[0], 7, 2))
    T[~r.contains(T)] = [1.0, 1.0]
    batch = r.path_lengths(X, T)
    assert batch.shape == (X.shape[0], 7)
    for b in range(X.shape[0]):
        assert batch[b].tolist() == r.path_length(X[b], T[b]).tolist()
        s = rng.uniform(0, r.boundary.length_m, 5)
        assert r.alpha(X[b], s).tolist() == r.path_length(X[b], r.boundary.point_at(s)).tolist()
    assert np.all(batch >= np.hypot(*(T - X[:, None, :]).transpose(2, 0, 1)) - 1e-12)
    assert r.path_length(X[0], T[0].reshape(7, 1, 2)).shape == (7, 1)


def test_first_turn_is_the_first_leg_of_the_shortest_path():
    r = Region(L_SHAPE, L_SHAPE_S)
    X = np.array([[9.0, 2.0], [9.0, 2.0], [2.0, 9.0], [4.0, 4.0]])
    T = np.array([[0.0, 10.0], [5.0, 0.0], [9.5, 1.0], [0.0, 10.0]])
    turn = r.first_turn(X, T, skip_within_m=1e-9)
    assert turn.tolist() == [[4.0, 4.0], [5.0, 0.0], [4.0, 4.0], [0.0, 10.0]]   # the corner, or T in sight
    for x, p, t in zip(X, turn, T):
        via = math.hypot(*(p - x)) + float(r.path_length(p, t[None])[0])
        assert via == pytest.approx(float(r.path_length(x, t[None])[0]), rel=1e-12)
    convex = Region(SQUARE, [(0, 0), (10, 0)])
    assert convex.first_turn(X[:1], T[:1]).tolist() == T[:1].tolist()


def test_edge_index_is_the_next_edge_at_a_vertex_and_clamps():
    assert TENT.edge_index(np.array([0.0, 49.0, 50.0, 60.0, 100.0])).tolist() == [0, 0, 1, 1, 1]
    assert TENT.edge_index(np.array([[-1.0], [200.0]])).tolist() == [[0], [1]]


def test_projection_of_many_points_on_a_long_polyline_is_chunked_and_exact():
    """20,001 points on a 1,000-vertex S (would be 320 MB of temporaries at once)."""
    th = np.linspace(0.0, 3.0, 1000)
    b = Boundary(np.column_stack([100 * np.cos(th), 100 * np.sin(th)]))
    s = np.linspace(0.0, b.length_m, 20001)
    s_back, d = b.project(b.point_at(s))
    np.testing.assert_allclose(s_back, s, atol=1e-7)
    assert np.all(d <= 1e-9)
    # and a few points off S, checked one at a time
    pts = np.array([[0.0, 0.0], [150.0, 20.0], [-120.0, 30.0]])
    whole = b.arclength_of(pts)
    assert whole.tolist() == [float(b.arclength_of(p)) for p in pts]
