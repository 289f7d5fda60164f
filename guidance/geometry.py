"""Geometry of the guarded line S and the water region R (DESIGN sec. 2).

Everything is in a local metric frame (metres). ``Boundary`` is the polyline
S parameterised by arc length s in [0, L] (the paper's curvilinear coordinate
c(P), P1 at s = 0). ``Region`` is the water polygon R with the distance
alpha(x, P): the length of the shortest path from x to P inside R (eq. 11 for
a convex R; for a non-convex R, the exact shortest path through R's reflex
vertices, found on the visibility graph).

Shortest paths in R have one implementation, ``Region.path_lengths`` (B
points, each to its own K targets); ``path_length`` and ``alpha`` are its
one-point forms and ``first_turn`` reads the first leg of the same paths.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.sparse.csgraph import shortest_path
from shapely.geometry import LineString, Polygon

from .errors import GuidanceError

__all__ = ["Boundary", "Region"]


def _as_points(points, what: str) -> np.ndarray:
    try:
        arr = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise GuidanceError(f"{what}: not an array of (x, y) points: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise GuidanceError(f"{what}: expected shape (N, 2), got {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise GuidanceError(f"{what}: vertex {i} is not finite: {arr[i].tolist()}")
    return arr


class Boundary:
    """The guarded polyline S, P1 first, in metres.

    Parameters
    ----------
    points : array_like, shape (K, 2)
        Vertices of S in order from P1 to P2. At least 2, all finite, no
        zero-length edge, no self-intersection.

    Examples
    --------
    >>> b = Boundary([[0, 0], [3, 4]])
    >>> b.length_m
    5.0
    >>> b.point_at(2.5).tolist()
    [1.5, 2.0]
    >>> Boundary([[0, 0], [0, 0]])
    Traceback (most recent call last):
    ...
    guidance.errors.GuidanceError: boundary: edge from vertex 0 to vertex 1 has zero length at (0.0, 0.0)
    """

    def __init__(self, points):
        pts = _as_points(points, "boundary")
        if pts.shape[0] < 2:
            raise GuidanceError(f"boundary: needs at least 2 vertices, got {pts.shape[0]}")
        edges = np.diff(pts, axis=0)
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        scale = max(float(np.ptp(pts, axis=0).max()), 1.0)
        zero = np.flatnonzero(lengths <= 1e-12 * scale)
        if zero.size:
            i = int(zero[0])
            raise GuidanceError(
                f"boundary: edge from vertex {i} to vertex {i + 1} has zero length "
                f"at ({pts[i, 0]}, {pts[i, 1]})"
            )
        line = LineString(pts)
        if not line.is_simple:
            raise GuidanceError(
                f"boundary: self-intersecting near vertex {_first_crossing(pts)}"
            )
        self.vertices = pts
        self.edge_vectors = edges
        self.edge_lengths_m = lengths
        self.edge_units = edges / lengths[:, None]
        #: arc length of each vertex, shape (K,)
        self.vertex_s_m = np.concatenate([[0.0], np.cumsum(lengths)])
        self.length_m = float(self.vertex_s_m[-1])
        self.line = line
        cross = edges[:-1, 0] * edges[1:, 1] - edges[:-1, 1] * edges[1:, 0]
        self.is_straight = bool(np.all(np.abs(cross) <= 1e-12 * lengths[:-1] * lengths[1:]))

    def __repr__(self) -> str:
        return f"Boundary({self.vertices.shape[0]} vertices, length_m={self.length_m:.3f})"

    @property
    def p1(self) -> np.ndarray:
        return self.vertices[0]

    @property
    def p2(self) -> np.ndarray:
        return self.vertices[-1]

    def edge_index(self, s_m) -> np.ndarray:
        """Index of the edge holding arc length ``s_m`` (at a vertex, the next edge); vectorised.

        >>> Boundary([[0, 0], [1, 0], [1, 1]]).edge_index([0.0, 1.0, 2.0]).tolist()
        [0, 1, 1]
        """
        idx = np.searchsorted(self.vertex_s_m, s_m, side="right") - 1
        return np.clip(idx, 0, self.edge_lengths_m.size - 1)

    def point_at(self, s_m):
        """F(s): the point of S at arc length ``s_m`` (clamped to [0, L]); vectorised."""
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m)
        i = self.edge_index(s)
        return self.vertices[i] + (s - self.vertex_s_m[i])[..., None] * self.edge_units[i]

    def tangent_at(self, s_m):
        """Unit tangent of S at ``s_m`` (pointing from P1 to P2); at a vertex, the next edge's."""
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m)
        return self.edge_units[self.edge_index(s)]

    def project(self, points):
        """(arc length, distance) of the nearest point of S to each point; vectorised.

        Ties between edges go to the lowest edge index (deterministic).
        """
        p = np.asarray(points, dtype=float)
        flat = p.reshape(-1, 2)
        a = self.vertices[:-1]
        s = np.empty(flat.shape[0])
        dist = np.empty(flat.shape[0])
        # rows in chunks so the (rows, edges) temporaries stay small (a dense sampling
        # of a long S would otherwise allocate N * E * 16 bytes at once)
        step = max(1, (1 << 18) // a.shape[0])
        for lo in range(0, flat.shape[0], step):
            part = flat[lo : lo + step]
            rel = part[:, None, :] - a[None, :, :]                  # (N, E, 2)
            t = np.einsum("nek,ek->ne", rel, self.edge_units)
            t = np.clip(t, 0.0, self.edge_lengths_m[None, :])
            foot = a[None] + t[..., None] * self.edge_units[None]
            d = np.hypot(part[:, None, 0] - foot[..., 0], part[:, None, 1] - foot[..., 1])
            e = np.argmin(d, axis=1)
            rows = np.arange(part.shape[0])
            s[lo : lo + step] = self.vertex_s_m[e] + t[rows, e]
            dist[lo : lo + step] = d[rows, e]
        return s.reshape(p.shape[:-1]), dist.reshape(p.shape[:-1])

    def arclength_of(self, points):
        """c(P): arc length of the projection of each point onto S; vectorised."""
        return self.project(points)[0]


def _first_crossing(pts: np.ndarray) -> int:
    segs = [LineString(pts[i : i + 2]) for i in range(len(pts) - 1)]
    for i, a in enumerate(segs):
        for j in range(i + 2, len(segs)):
            if a.intersects(segs[j]):
                return j
        if i + 1 < len(segs):
            inter = a.intersection(segs[i + 1])
            if inter.geom_type != "Point":   # overlapping consecutive edges fold back
                return i + 1
    return 0


class Region:
    """The water region R (a shapely Polygon, holes allowed) and its guarded line S.

    ``alpha(x, s_m)`` is the length of the shortest path inside R from the
    point x to F(s). For a convex R it is the straight-line distance (eq. 11).
    Otherwise it is exact: the shortest path bends only at reflex vertices of
    R (those of the outer ring with interior angle > 180 degrees and the
    convex corners of holes), so we build the visibility graph on them once
    (all-pairs distances by Dijkstra) and, per query, join x and F(s) to the
    vertices they see.

    Parameters
    ----------
    polygon : shapely.Polygon or array_like (M, 2)
        The water polygon R.
    boundary : Boundary or array_like (K, 2)
        S; every vertex must lie on R's boundary within 1e-6 of R's size.
    """

    def __init__(self, polygon, boundary):
        if not isinstance(polygon, Polygon):
            ring = _as_points(polygon, "region")
            if ring.shape[0] < 3:
                raise GuidanceError(f"region: needs at least 3 vertices, got {ring.shape[0]}")
            polygon = Polygon(ring)
        if polygon.is_empty or polygon.area <= 0:
            raise GuidanceError("region: polygon is empty or has zero area")
        if not polygon.is_valid:
            reason = shapely.is_valid_reason(polygon)
            raise GuidanceError(f"region: invalid polygon ({reason})")
        polygon = shapely.normalize(polygon)
        polygon = Polygon(*_orient(polygon))
        if not isinstance(boundary, Boundary):
            boundary = Boundary(boundary)
        self.polygon = polygon
        self.boundary = boundary
        minx, miny, maxx, maxy = polygon.bounds
        self.size_m = float(np.hypot(maxx - minx, maxy - miny))
        self.tolerance_m = 1e-6 * self.size_m
        ring = polygon.boundary
        d = shapely.distance(ring, shapely.points(boundary.vertices))
        off = np.flatnonzero(d > self.tolerance_m)
        if off.size:
            i = int(off[0])
            raise GuidanceError(
                f"region: vertex {i} of S at ({boundary.vertices[i, 0]:.6g}, "
                f"{boundary.vertices[i, 1]:.6g}) is {d[i]:.6g} m off R's boundary "
                f"(tolerance {self.tolerance_m:.3g} m)"
            )
        mids = 0.5 * (boundary.vertices[:-1] + boundary.vertices[1:])
        dm = shapely.distance(ring, shapely.points(mids))
        offm = np.flatnonzero(dm > self.tolerance_m)
        if offm.size:
            i = int(offm[0])
            raise GuidanceError(
                f"region: edge {i}-{i + 1} of S leaves R's boundary "
                f"(its midpoint is {dm[i]:.6g} m off)"
            )
        hull = polygon.convex_hull
        self.is_convex = bool(
            len(polygon.interiors) == 0 and hull.area - polygon.area <= 1e-9 * hull.area
        )
        # A slightly grown copy decides "segment lies in R" robustly for segments
        # that run along R's edges or graze its vertices.
        self._cover = polygon.buffer(self.tolerance_m * 10, join_style="mitre")
        shapely.prepare(self._cover)
        shapely.prepare(self.polygon)
        if not self.is_convex:
            self._build_visibility()

    def __repr__(self) -> str:
        kind = "convex" if self.is_convex else "non-convex"
        return f"Region({kind}, area_m2={self.polygon.area:.1f}, {self.boundary!r})"

    # -- containment ---------------------------------------------------------
    def contains(self, points):
        """True where a point is in R (boundary included, within tolerance); vectorised."""
        p = np.asarray(points, dtype=float)
        flat = p.reshape(-1, 2)
        inside = shapely.contains_xy(self._cover, flat[:, 0], flat[:, 1])
        return inside.reshape(p.shape[:-1])

    def segments_inside(self, a, b):
        """True where the straight segment a -> b lies in R; vectorised over rows."""
        a = np.asarray(a, dtype=float).reshape(-1, 2)
        b = np.asarray(b, dtype=float).reshape(-1, 2)
        a, b = np.broadcast_arrays(a, b)
        same = np.all(np.abs(a - b) <= 1e-12, axis=1)
        coords = np.stack([a, b], axis=1)
        out = np.empty(a.shape[0], dtype=bool)
        if np.any(~same):
            lines = shapely.linestrings(coords[~same])
            out[~same] = shapely.covers(self._cover, lines)
        if np.any(same):
            out[same] = shapely.contains_xy(self._cover, a[same, 0], a[same, 1])
        return out

    # -- shortest paths --------------------------------------------------------
    def _build_visibility(self) -> None:
        nodes = []
        ext = np.asarray(self.polygon.exterior.coords)[:-1]
        nodes.append(ext[_reflex_mask(ext, outer=True)])
        for hole in self.polygon.interiors:
            h = np.asarray(hole.coords)[:-1]
            nodes.append(h[_reflex_mask(h, outer=False)])
        nodes = np.concatenate(nodes) if nodes else np.zeros((0, 2))
        self._nodes = nodes
        m = nodes.shape[0]
        if m == 0:
            self._node_dist = np.zeros((0, 0))
            return
        ii, jj = np.triu_indices(m, k=1)
        vis = self.segments_inside(nodes[ii], nodes[jj]) if ii.size else np.zeros(0, bool)
        w = np.full((m, m), np.inf)
        dist = np.hypot(*(nodes[ii] - nodes[jj]).T) if ii.size else np.zeros(0)
        w[ii[vis], jj[vis]] = dist[vis]
        w[jj[vis], ii[vis]] = dist[vis]
        np.fill_diagonal(w, 0.0)
        dense = np.where(np.isfinite(w), w, 0.0)
        # csgraph treats 0 as "no edge"; distinct nodes are never at distance 0
        self._node_dist = shortest_path(dense, method="D", directed=False)

    def _legs(self, P: np.ndarray) -> np.ndarray:
        """Straight distance from each point P (Q, 2) to each visibility node, (Q, m); inf where
        that segment leaves R."""
        nodes = self._nodes
        m = nodes.shape[0]
        seen = self.segments_inside(np.repeat(P, m, axis=0), np.tile(nodes, (P.shape[0], 1)))
        d = np.hypot(nodes[None, :, 0] - P[:, None, 0], nodes[None, :, 1] - P[:, None, 1])
        return np.where(seen.reshape(-1, m), d, np.inf)

    def _via_nodes(self, P: np.ndarray) -> np.ndarray:
        """Shortest distance in R from each point P (Q, 2) to each visibility node, (Q, m)."""
        return np.min(self._legs(P)[:, :, None] + self._node_dist[None, :, :], axis=1)

    def path_lengths(self, X, targets):
        """Shortest path lengths inside R from each point X[b] to each of its targets.

        Parameters
        ----------
        X : array_like, shape (B, 2)
        targets : array_like, shape (B, K, 2)

        Returns
        -------
        ndarray, shape (B, K)
            The straight-line distance where the segment lies in R (always when R
            is convex, eq. 11); otherwise the shortest path bending at R's reflex
            vertices; inf where no path exists.

        >>> r = Region([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], [[0, 0], [2, 0]])
        >>> r.path_lengths([[0.5, 1.5]], [[[0.5, 0.5], [1.5, 0.5]]]).round(6).tolist()
        [[1.0, 1.414214]]
        """
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        T = np.asarray(targets, dtype=float).reshape(X.shape[0], -1, 2)
        straight = np.hypot(T[..., 0] - X[:, None, 0], T[..., 1] - X[:, None, 1])
        if self.is_convex:
            return straight
        B, K = straight.shape
        direct = self.segments_inside(np.repeat(X, K, axis=0), T.reshape(-1, 2)).reshape(B, K)
        if direct.all():
            return straight
        out = straight.copy()
        rows, cols = np.nonzero(~direct)
        if self._nodes.shape[0] == 0:
            out[rows, cols] = np.inf
            return out
        need, which = np.unique(rows, return_inverse=True)
        via = self._via_nodes(X[need])                                  # x -> each node
        out[rows, cols] = np.min(via[which] + self._legs(T[rows, cols]), axis=1)
        return out

    def path_length(self, x, targets):
        """Shortest path length inside R from one point ``x`` (2,) to each target (..., 2)."""
        x = np.asarray(x, dtype=float).reshape(1, 2)
        t = np.asarray(targets, dtype=float)
        return self.path_lengths(x, t.reshape(1, -1, 2))[0].reshape(t.shape[:-1])

    def first_turn(self, X, T, *, skip_within_m: float = 0.0):
        """Where to head next on the shortest path in R from each X[b] to T[b]; X, T (B, 2).

        T[b] itself when the straight segment lies in R (always when R is
        convex), else the first reflex vertex of the shortest path. A vertex
        within ``skip_within_m`` of X[b] (the one it stands on) is not a first
        turn. Rows with no path keep T[b].
        """
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        T = np.asarray(T, dtype=float).reshape(-1, 2)
        if self.is_convex:
            return T
        direct = self.segments_inside(X, T)
        if direct.all() or self._nodes.shape[0] == 0:
            return T
        out = T.copy()
        rows = np.flatnonzero(~direct)
        leg = self._legs(X[rows])                                      # (R, m) x -> node
        cost = np.where(leg > skip_within_m, leg + self._via_nodes(T[rows]), np.inf)
        j = np.argmin(cost, axis=1)
        ok = np.isfinite(cost[np.arange(rows.size), j])
        out[rows[ok]] = self._nodes[j[ok]]
        return out

    def alpha(self, x, s_m):
        """alpha(x, F(s)): shortest-path length in R from x to the point of S at ``s_m``.

        Vectorised over ``s_m``. Straight-line distance when R is convex (eq. 11).
        """
        return self.path_length(x, self.boundary.point_at(s_m))


def _orient(polygon: Polygon):
    """Exterior counter-clockwise, holes clockwise (shapely.normalize does the reverse)."""
    ext = np.asarray(polygon.exterior.coords)
    if shapely.LinearRing(ext).is_ccw is False:
        ext = ext[::-1]
    holes = []
    for h in polygon.interiors:
        hc = np.asarray(h.coords)
        if shapely.LinearRing(hc).is_ccw:
            hc = hc[::-1]
        holes.append(hc)
    return ext, holes


def _reflex_mask(ring: np.ndarray, *, outer: bool) -> np.ndarray:
    """Vertices where the water side turns by more than 180 degrees.

    The exterior ring is counter-clockwise (water on the left): a right turn is
    reflex. Hole rings are clockwise (water on the left again): the same test.
    """
    prev = np.roll(ring, 1, axis=0)
    nxt = np.roll(ring, -1, axis=0)
    e1 = ring - prev
    e2 = nxt - ring
    cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    scale = np.hypot(*e1.T) * np.hypot(*e2.T)
    return cross < -1e-12 * scale
