"""Geofence geometry of the mock autopilot: pure functions on points in a local north/east frame (m).

A ``Fence`` is what the fence items mean: inclusion and exclusion polygons (MAV_CMD_NAV_FENCE_
POLYGON_VERTEX_*), inclusion and exclusion circles, and the return point. The breach rule is a
predicate the autopilot calls on its fixed-rate check:

- ``violation_m(fence, p)``: how far ``p`` is from where the fence allows it (0 inside): the
  largest of its distance into an exclusion polygon or circle and its distance outside an
  inclusion polygon or circle. ArduPilot needs the boat inside every inclusion polygon
  (``require_all_inclusions``); PX4 inside at least one.
- ``breached`` = violation > 0.
- ``moves_out(fence, p, v)``: a velocity that increases the violation at ``p`` (a setpoint that
  takes a breached boat further out; ArduPilot Rover's avoidance refuses those).

Polygons are lists of (north_m, east_m) vertices, open (the last vertex is not repeated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["Fence", "point_in_polygon", "distance_to_boundary_m", "violation_m", "moves_out", "EMPTY"]

Point = tuple[float, float]


@dataclass(frozen=True)
class Fence:
    inclusions: tuple[tuple[Point, ...], ...] = ()
    exclusions: tuple[tuple[Point, ...], ...] = ()
    circle_inclusions: tuple[tuple[Point, float], ...] = ()     # (centre, radius_m)
    circle_exclusions: tuple[tuple[Point, float], ...] = ()
    return_point: Point | None = None
    require_all_inclusions: bool = True

    @property
    def empty(self) -> bool:
        return not (self.inclusions or self.exclusions or self.circle_inclusions or self.circle_exclusions)


EMPTY = Fence()


def point_in_polygon(p: Point, poly) -> bool:
    """Even-odd rule (a point on an edge may go either way).

    >>> sq = [(0, 0), (0, 10), (10, 10), (10, 0)]
    >>> point_in_polygon((5, 5), sq), point_in_polygon((15, 5), sq)
    (True, False)
    """
    x, y = p
    inside = False
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < xc:
                inside = not inside
    return inside


def _nearest_on_segment(p: Point, a: Point, b: Point) -> Point:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / L2))
    return (ax + t * dx, ay + t * dy)


def distance_to_boundary_m(p: Point, poly) -> float:
    """Distance from ``p`` to the polygon's boundary.

    >>> distance_to_boundary_m((15, 5), [(0, 0), (0, 10), (10, 10), (10, 0)])
    5.0
    """
    best = math.inf
    n = len(poly)
    for i in range(n):
        q = _nearest_on_segment(p, poly[i], poly[(i + 1) % n])
        best = min(best, math.hypot(p[0] - q[0], p[1] - q[1]))
    return best


def violation_m(fence: Fence, p: Point) -> float:
    """How far (m) ``p`` is from where the fence allows it; 0 when allowed.

    >>> f = Fence(inclusions=(((0, 0), (0, 10), (10, 10), (10, 0)),), exclusions=(((4, 4), (4, 6), (6, 6), (6, 4)),))
    >>> violation_m(f, (2, 2)), violation_m(f, (13, 5)), violation_m(f, (5, 5))
    (0.0, 3.0, 1.0)
    """
    worst = 0.0
    outside_incl = []
    for poly in fence.inclusions:
        if not point_in_polygon(p, poly):
            outside_incl.append(distance_to_boundary_m(p, poly))
    for (c, r) in fence.circle_inclusions:
        d = math.hypot(p[0] - c[0], p[1] - c[1]) - r
        if d > 0:
            outside_incl.append(d)
    n_incl = len(fence.inclusions) + len(fence.circle_inclusions)
    if outside_incl:
        if fence.require_all_inclusions or len(outside_incl) == n_incl:
            worst = max(outside_incl) if fence.require_all_inclusions else min(outside_incl)
    for poly in fence.exclusions:
        if point_in_polygon(p, poly):
            worst = max(worst, distance_to_boundary_m(p, poly))
    for (c, r) in fence.circle_exclusions:
        d = r - math.hypot(p[0] - c[0], p[1] - c[1])
        if d > 0:
            worst = max(worst, d)
    return worst


def moves_out(fence: Fence, p: Point, v: Point, *, dt_s: float = 0.1) -> bool:
    """True if moving at ``v`` (m/s north, east) from ``p`` increases the violation.

    >>> f = Fence(inclusions=(((0, 0), (0, 10), (10, 10), (10, 0)),))
    >>> moves_out(f, (12, 5), (1, 0)), moves_out(f, (12, 5), (-1, 0)), moves_out(f, (12, 5), (0, 0))
    (True, False, False)
    """
    if v[0] == 0 and v[1] == 0:
        return False
    now = violation_m(fence, p)
    ahead = violation_m(fence, (p[0] + v[0] * dt_s, p[1] + v[1] * dt_s))
    return ahead > now + 1e-9
