"""Putting S onto R's boundary (see ``mav_bridge.config``, "Snapping"): which ring S follows,
the stretch of it between P1 and P2, and how far S was moved."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from ..errors import ConfigError
from ..geo import LocalFrame
from .geojson import Feature
from .schema import fmt_ll

#: S farther than this from the water (and farther than R's size) is "far outside R"
FAR_OUTSIDE_M = 1000.0


def dense(line, step_m: float) -> np.ndarray:
    """Points along a (Multi)LineString at most ``step_m`` apart, its vertices included."""
    parts = getattr(line, "geoms", [line])
    pts = [np.asarray(shapely.segmentize(g, step_m).coords)[:, :2] for g in parts if not g.is_empty]
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def beyond(a, b, tol_m: float, *, where: bool = True) -> tuple[float, np.ndarray | None] | None:
    """None if every point of line ``a`` lies within ``tol_m`` of line ``b``; else how far and where.

    The decision is exact (``a`` covered by ``b`` grown by tol_m; the round
    joins of the buffer are 64-gons, so at most 0.03 % of tol_m is lost); only
    the reported distance is sampled (about 2000 points, at least every 5 cm
    on short pieces) along the parts of ``a`` that stick out.
    """
    zone = b.buffer(tol_m, quad_segs=16)
    if zone.covers(a):
        return None
    if not where:
        return math.inf, None
    out = a.difference(zone)
    if out.is_empty:          # numerically on the buffer's edge
        out = a
    pts = dense(out, max(out.length / 2000.0, 0.05))
    d = shapely.distance(b, shapely.points(pts))
    i = int(np.argmax(d))
    return max(float(d[i]), tol_m), pts[i]


def gap_m(a: LineString, b: LineString) -> float:
    """Hausdorff distance of two nearly coincident polylines (vertices of each to the other)."""
    va = np.asarray(a.coords)[:, :2]
    vb = np.asarray(b.coords)[:, :2]
    return float(max(shapely.distance(b, shapely.points(va)).max(), shapely.distance(a, shapely.points(vb)).max()))


def ring_portion(ring: np.ndarray, t1: float, t2: float, forward: bool) -> np.ndarray:
    """The stretch of a closed ring from arc position t1 to t2, going forward or backward."""
    seg = np.hypot(*np.diff(ring, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    perim = float(cum[-1])
    line = LineString(ring)

    def at(t):
        return np.asarray(line.interpolate(t % perim).coords[0][:2])

    if not forward:
        rev = ring[::-1].copy()
        return ring_portion(rev, perim - t1, perim - t2, True)
    span = (t2 - t1) % perim
    pts = [at(t1)]
    # ring vertices strictly between t1 and t1 + span (going forward, wrapping)
    rel = (cum[:-1] - t1) % perim
    order = np.argsort(rel)
    for i in order:
        if 1e-6 < rel[i] < span - 1e-6:
            pts.append(ring[i])
    pts.append(at(t2))
    out = np.asarray(pts)
    # drop vertices within 1 cm of the previous one (snapped ends next to ring vertices)
    keep = [0]
    for i in range(1, len(out)):
        if np.hypot(*(out[i] - out[keep[-1]])) > 0.01:
            keep.append(i)
    if keep[-1] != len(out) - 1:
        keep[-1] = len(out) - 1
    return out[keep]


def snap_guarded(s_m: np.ndarray, region: Polygon, frame: LocalFrame, *, file: Path, feat: Feature,
                  water: Polygon, tol_m: float) -> tuple[np.ndarray, float]:
    """S (metres) -> the stretch of R's boundary it follows, and how far it was moved."""
    s_line = LineString(s_m)
    rings = [np.asarray(region.exterior.coords)] + [np.asarray(h.coords) for h in region.interiors]
    # the ring S follows: the one it lies within tol_m of (else the nearest, for the message)
    ring, worst = None, None
    for r in sorted(rings, key=lambda r: LineString(r).distance(Point(s_m[0]))):
        off = beyond(s_line, LineString(r), tol_m)
        if off is None:
            ring = r
            break
        if worst is None:
            worst = off
    if ring is None:
        d_max, where = worst
        # Far outside the water: most likely swapped coordinates or the wrong file.
        gap = float(shapely.distance(water, s_line))
        size = float(np.hypot(*(np.asarray(water.bounds[2:]) - np.asarray(water.bounds[:2]))))
        if gap > max(FAR_OUTSIDE_M, size):
            raise ConfigError(
                f"the guarded line lies {gap / 1000:.1f} km from the water polygon (R is {size / 1000:.1f} km "
                "across): are longitude and latitude swapped? GeoJSON positions are [longitude, latitude]",
                file=file, key=feat.label)
        lon, lat = frame.to_lonlat(where[0], where[1])
        ends = shapely.distance(region.boundary, shapely.points(s_m[[0, -1]]))
        raise ConfigError(
            f"the guarded line is not on the water polygon's boundary: {d_max:.2f} m off at "
            f"{fmt_ll(float(lon), float(lat))} (P1 is {ends[0]:.2f} m off, P2 {ends[1]:.2f} m; "
            f"snapping tolerance {tol_m} m)",
            file=file, key=feat.label)
    rline = LineString(ring)
    t1 = rline.project(Point(s_m[0]))
    t2 = rline.project(Point(s_m[-1]))
    if abs(t1 - t2) < 1e-6:
        raise ConfigError("the guarded line starts and ends at the same point of the water's boundary",
                          file=file, key=feat.label)
    fails = []
    for forward in (True, False):
        portion = ring_portion(ring, t1, t2, forward)
        if portion.shape[0] < 2:
            continue
        p_line = LineString(portion)
        # S along the boundary, and the boundary between P1 and P2 along S (S must not cut a bay)
        off = beyond(p_line, s_line, tol_m) or beyond(s_line, p_line, tol_m)
        if off is None:
            return portion, gap_m(s_line, p_line)
        fails.append(off)
    gap, at = min(fails, key=lambda f: f[0])
    lon, lat = frame.to_lonlat(at[0], at[1])
    raise ConfigError(
        f"the guarded line leaves the water polygon's boundary between P1 and P2: the boundary is "
        f"{gap:.2f} m from S at {fmt_ll(float(lon), float(lat))} (snapping tolerance {tol_m} m)",
        file=file, key=feat.label)


