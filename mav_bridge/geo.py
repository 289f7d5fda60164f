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
"""

from __future__ import annotations

import numpy as np
from pyproj import CRS, Geod, Proj, Transformer
from pyproj.exceptions import CRSError

__all__ = ["LocalFrame", "GEOD"]

#: the WGS 84 ellipsoid: RFC 7946 coordinates and every geodesic distance we report
GEOD = Geod(ellps="WGS84")

# A step of 1 m along true north/east: the projection is linear to ~1e-7 over it.
_STEP_M = 1.0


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
