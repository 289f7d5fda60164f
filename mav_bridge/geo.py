"""The local metric frame of a site: lon/lat <-> metres, grid <-> true directions.

One place in the code builds projections, always with ``always_xy=True``
(longitude first, as in GeoJSON; DESIGN sec. 5). By default the frame is an
azimuthal equidistant projection centred on the site (distances from the
centre are exact, and across a site a few kilometres wide every distance agrees
with the geodesic to far better than 0.1 %); a team file may name another
projected CRS instead (``[frame] crs = "EPSG:32756"``).

The guidance core computes velocities in the frame's grid axes (x east-ish,
y north-ish). An autopilot wants true north/east (DESIGN sec. 4). The two
differ by the meridian convergence (several degrees in a UTM zone far from its
central meridian at high latitude) and by the projection's scale factor; for a
non-conformal projection (the azimuthal equidistant one) also by a small
shear. ``grid_to_true`` therefore applies the exact local Jacobian of the
projection, measured with the WGS 84 geodesic: no small-angle shortcut.

The daemon converts a few velocities every setpoint period and the exact
Jacobian costs two geodesic steps and three projections each time, so the frame
also offers the same transform on a Jacobian cached per cell of
``JACOBIAN_CELL_DEG`` (``true_to_grid_cell``, ``grid_to_true_cell``), with the
error bound ``CELL_REL_ERROR`` stated and tested against the exact one.
"""

from __future__ import annotations

import math

import numpy as np
from pyproj import CRS, Geod, Proj, Transformer
from pyproj.exceptions import CRSError

__all__ = ["LocalFrame", "GEOD", "JACOBIAN_CELL_DEG", "CELL_REL_ERROR"]

#: the WGS 84 ellipsoid: RFC 7946 coordinates and every geodesic distance we report
GEOD = Geod(ellps="WGS84")

# A step of 1 m along true north/east: the projection is linear to ~1e-7 over it.
_STEP_M = 1.0

#: the cached transform takes the Jacobian at the centre of the cell of this many degrees of
#: longitude by as many of latitude that holds the point (about 110 m x 90 m at 34 deg S)
JACOBIAN_CELL_DEG = 1e-3
#: the cached transform's error, relative to the exact result (derivation in LocalFrame.true_to_grid_cell)
CELL_REL_ERROR = 1e-5
#: cells remembered per frame before the cache starts again (a boat stays within a few)
_CELL_CACHE_SIZE = 4096


class LocalFrame:
    """A projected metric frame, built once.

    Parameters
    ----------
    crs : str or pyproj.CRS
        A projected CRS in metres (anything ``pyproj.CRS.from_user_input``
        accepts: ``"EPSG:32756"``, a PROJ string, WKT).

    Raises
    ------
    ValueError
        If the CRS is unknown, not projected, or not in metres (the message
        names the CRS; the config loader wraps it into a ``ConfigError``).

    Examples
    --------
    >>> f = LocalFrame.centred(151.30, -33.83)
    >>> x, y = f.to_local(151.30, -33.83)
    >>> round(float(x), 6), round(float(y), 6)
    (0.0, 0.0)
    >>> LocalFrame("EPSG:4326")
    Traceback (most recent call last):
    ...
    ValueError: CRS 'EPSG:4326' is not a projected CRS (WGS 84 is geographic, in degrees); name a projected CRS in metres, e.g. a UTM zone
    """

    def __init__(self, crs):
        label = crs if isinstance(crs, str) else getattr(crs, "name", str(crs))
        try:
            crs_obj = CRS.from_user_input(crs)
        except CRSError as exc:
            detail = " ".join(str(exc).split())
            raise ValueError(f"CRS {label!r} is not a CRS pyproj knows ({detail})") from None
        if not crs_obj.is_projected:
            raise ValueError(
                f"CRS {label!r} is not a projected CRS ({crs_obj.name} is geographic, in degrees); "
                "name a projected CRS in metres, e.g. a UTM zone"
            )
        units = {ax.unit_name for ax in crs_obj.axis_info}
        if not units <= {"metre", "meter", "m"}:
            raise ValueError(f"CRS {label!r} has axis units {sorted(units)}, not metres")
        self.crs = crs_obj
        self.label = label
        self._fwd = Transformer.from_crs("EPSG:4326", crs_obj, always_xy=True)
        self._inv = Transformer.from_crs(crs_obj, "EPSG:4326", always_xy=True)
        self._proj = Proj(crs_obj)
        self._cells: dict[tuple[int, int], np.ndarray] = {}     # (lon cell, lat cell) -> jacobian

    @classmethod
    def centred(cls, lon0_deg: float, lat0_deg: float) -> "LocalFrame":
        """The default frame: azimuthal equidistant on WGS 84 centred at (lon0, lat0)."""
        lon0 = float(lon0_deg)
        lat0 = float(lat0_deg)
        frame = cls(f"+proj=aeqd +lat_0={lat0:.9f} +lon_0={lon0:.9f} +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs")
        frame.label = f"azimuthal equidistant at ({lon0:.6f}, {lat0:.6f})"
        return frame

    def __repr__(self) -> str:
        return f"LocalFrame({self.label!r})"

    @property
    def description(self) -> str:
        """One line naming the frame (for reports)."""
        if self.label.startswith("azimuthal"):
            return self.label
        return f"{self.label} ({self.crs.name})"

    # -- positions -------------------------------------------------------------
    def to_local(self, lon_deg, lat_deg):
        """Longitude/latitude (degrees, WGS 84) -> frame metres (x_m, y_m); vectorised."""
        x, y = self._fwd.transform(np.asarray(lon_deg, dtype=float), np.asarray(lat_deg, dtype=float),
                                   errcheck=True)
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_lonlat(self, x_m, y_m):
        """Frame metres -> (lon_deg, lat_deg) on WGS 84; vectorised."""
        lon, lat = self._inv.transform(np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float),
                                       errcheck=True)
        return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)

    def points_to_local(self, lonlat) -> np.ndarray:
        """An (N, 2) array of [lon, lat] -> (N, 2) array of [x_m, y_m]."""
        a = np.asarray(lonlat, dtype=float).reshape(-1, 2)
        x, y = self.to_local(a[:, 0], a[:, 1])
        return np.column_stack([x, y])

    def points_to_lonlat(self, xy) -> np.ndarray:
        """An (N, 2) array of [x_m, y_m] -> (N, 2) array of [lon_deg, lat_deg]."""
        a = np.asarray(xy, dtype=float).reshape(-1, 2)
        lon, lat = self.to_lonlat(a[:, 0], a[:, 1])
        return np.column_stack([lon, lat])

    # -- directions --------------------------------------------------------------
    def jacobian(self, lon_deg, lat_deg) -> np.ndarray:
        """Grid metres per true metre at each point, shape (..., 2, 2).

        Column 0 is the grid image (dx, dy) of one metre due true east, column
        1 that of one metre due true north, both measured by stepping along
        the WGS 84 geodesic and projecting. For a conformal projection this is
        ``k * rotation(-gamma)`` (scale factor k, meridian convergence gamma).
        """
        lon = np.asarray(lon_deg, dtype=float)
        lat = np.asarray(lat_deg, dtype=float)
        lon, lat = np.broadcast_arrays(lon, lat)
        x0, y0 = self.to_local(lon, lat)
        lon_e, lat_e, _ = GEOD.fwd(lon, lat, np.full(lon.shape, 90.0), np.full(lon.shape, _STEP_M))
        lon_n, lat_n, _ = GEOD.fwd(lon, lat, np.zeros(lon.shape), np.full(lon.shape, _STEP_M))
        xe, ye = self.to_local(lon_e, lat_e)
        xn, yn = self.to_local(lon_n, lat_n)
        j = np.empty(lon.shape + (2, 2))
        j[..., 0, 0] = (xe - x0) / _STEP_M
        j[..., 1, 0] = (ye - y0) / _STEP_M
        j[..., 0, 1] = (xn - x0) / _STEP_M
        j[..., 1, 1] = (yn - y0) / _STEP_M
        return j

    def grid_to_true(self, lon_deg, lat_deg, ve_grid, vn_grid):
        """A velocity in the frame's grid axes at (lon, lat) -> (vn_true, ve_true), m/s.

        ``ve_grid``/``vn_grid`` are along the frame's x/y axes in frame metres
        per second; the result is in true metres per second along true north
        and east (the NED convention MAVLink setpoints use). Vectorised.
        """
        j = self.jacobian(lon_deg, lat_deg)
        vg = np.stack(np.broadcast_arrays(np.asarray(ve_grid, float), np.asarray(vn_grid, float)), axis=-1)
        vt = np.linalg.solve(j, vg[..., None])[..., 0]
        return vt[..., 1], vt[..., 0]

    def true_to_grid(self, lon_deg, lat_deg, vn_true, ve_true):
        """A true north/east velocity at (lon, lat) -> (ve_grid, vn_grid) in frame axes; vectorised."""
        j = self.jacobian(lon_deg, lat_deg)
        vt = np.stack(np.broadcast_arrays(np.asarray(ve_true, float), np.asarray(vn_true, float)), axis=-1)
        vg = np.einsum("...ij,...j->...i", j, vt)
        return vg[..., 0], vg[..., 1]

    def cell_jacobian(self, lon_deg: float, lat_deg: float) -> np.ndarray | None:
        """The exact :meth:`jacobian` (2, 2) at the centre of the ``JACOBIAN_CELL_DEG`` cell holding
        (lon, lat); None when the point is not finite. Remembered per cell: the result depends on the
        point only, not on what was asked before."""
        if not (math.isfinite(lon_deg) and math.isfinite(lat_deg)):
            return None
        key = (round(lon_deg / JACOBIAN_CELL_DEG), round(lat_deg / JACOBIAN_CELL_DEG))
        j = self._cells.get(key)
        if j is None:
            j = np.asarray(self.jacobian(key[0] * JACOBIAN_CELL_DEG, key[1] * JACOBIAN_CELL_DEG),
                           dtype=float).reshape(2, 2)
            if len(self._cells) > _CELL_CACHE_SIZE:
                self._cells.clear()
            self._cells[key] = j
        return j

    def true_to_grid_cell(self, lon_deg: float, lat_deg: float, vn_true: float, ve_true: float):
        """:meth:`true_to_grid` of one vector on the Jacobian of its cell (:meth:`cell_jacobian`):
        (ve_grid, vn_grid) as floats. A non-finite point takes the exact transform.

        Error bound: |result - exact| <= ``CELL_REL_ERROR`` * |exact|. The point is at most half a
        cell, h = 0.0005 deg = 8.7e-6 rad, from its cell's centre in longitude and in latitude. For
        a conformal projection J = k R(-gamma) (scale k, meridian convergence gamma), and across h
        gamma turns by at most |d gamma / d lon| h + |d gamma / d lat| h: in a transverse Mercator
        (UTM) zone d gamma / d lon is about sin(lat) <= 1 and d gamma / d lat about
        (lon - lon0) cos(lat), below 0.06 within a zone, while k changes by less than 1e-6 per cell.
        So |J(cell) - J(point)| <= 1e-5 |J|, a 0.1 mm/s error at 10 m/s; the default azimuthal
        equidistant frame turns its convergence the same way within a site (tests/test_geo.py
        checks both kinds against the exact transform, at 34 deg S and 70 deg N).

        >>> f = LocalFrame.centred(151.30, -33.83)
        >>> [round(float(v), 9) for v in f.true_to_grid_cell(151.30, -33.83, 1.0, 0.0)]
        [0.0, 1.0]
        """
        j = self.cell_jacobian(float(lon_deg), float(lat_deg))
        if j is None:
            ve_g, vn_g = self.true_to_grid(lon_deg, lat_deg, vn_true, ve_true)
            return float(np.asarray(ve_g)), float(np.asarray(vn_g))
        ve, vn = float(ve_true), float(vn_true)
        return float(j[0, 0] * ve + j[0, 1] * vn), float(j[1, 0] * ve + j[1, 1] * vn)

    def grid_to_true_cell(self, lon_deg: float, lat_deg: float, ve_grid: float, vn_grid: float):
        """:meth:`grid_to_true` of one vector on the Jacobian of its cell: (vn_true, ve_true) as
        floats, the inverse of :meth:`true_to_grid_cell`; the same error bound, ``CELL_REL_ERROR``
        relative to the exact result."""
        j = self.cell_jacobian(float(lon_deg), float(lat_deg))
        if j is None:
            vn, ve = self.grid_to_true(lon_deg, lat_deg, ve_grid, vn_grid)
            return float(np.asarray(vn)), float(np.asarray(ve))
        det = j[0, 0] * j[1, 1] - j[0, 1] * j[1, 0]
        xe, xn = float(ve_grid), float(vn_grid)
        ve = (j[1, 1] * xe - j[0, 1] * xn) / det
        vn = (j[0, 0] * xn - j[1, 0] * xe) / det
        return float(vn), float(ve)

    def meridian_convergence_deg(self, lon_deg, lat_deg):
        """Angle from true north to grid north, clockwise positive, degrees (pyproj's factors)."""
        f = self._proj.get_factors(np.asarray(lon_deg, float), np.asarray(lat_deg, float), errcheck=True)
        return np.asarray(f.meridian_convergence, dtype=float)

    def scale_error(self, lon_deg, lat_deg):
        """Largest |scale - 1| of the projection in any direction at each point (Tissot's axes)."""
        f = self._proj.get_factors(np.asarray(lon_deg, float), np.asarray(lat_deg, float), errcheck=True)
        a = np.asarray(f.tissot_semimajor, dtype=float)
        b = np.asarray(f.tissot_semiminor, dtype=float)
        return np.maximum(np.abs(a - 1.0), np.abs(b - 1.0))
