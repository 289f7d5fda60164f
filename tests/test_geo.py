"""LocalFrame: positions round-trip, distances match the geodesic, grid <-> true directions.

DESIGN sec. 4-5: one frame per site, built with pyproj (always_xy); distances
in it agree with WGS 84 geodesics to 0.1 % across a site; velocities computed
in grid axes are turned into true north/east with the meridian convergence.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Proj

from mav_bridge.geo import GEOD, LocalFrame

SETTINGS = settings(max_examples=100, deadline=None)

centres = st.tuples(st.floats(-179.0, 179.0), st.floats(-75.0, 75.0))
offsets = st.tuples(st.floats(-20_000.0, 20_000.0), st.floats(-20_000.0, 20_000.0))


@SETTINGS
@given(centre=centres, off=st.lists(offsets, min_size=1, max_size=20))
def test_round_trip_within_1_mm(centre, off):
    """Invariant: lon/lat -> metres -> lon/lat returns the same point within 1 mm (geodesic)."""
    frame = LocalFrame.centred(*centre)
    xy = np.asarray(off)
    lon, lat = frame.to_lonlat(xy[:, 0], xy[:, 1])
    x, y = frame.to_local(lon, lat)
    lon2, lat2 = frame.to_lonlat(x, y)
    _, _, d = GEOD.inv(lon, lat, lon2, lat2)
    assert np.max(d) < 1e-3
    assert np.max(np.hypot(x - xy[:, 0], y - xy[:, 1])) < 1e-3


@SETTINGS
@given(centre=centres, a=offsets, b=offsets)
def test_frame_distances_match_geodesic(centre, a, b):
    """Invariant: across a site 40 km wide, frame distance = geodesic distance within 0.1 %."""
    frame = LocalFrame.centred(*centre)
    pa, pb = np.asarray(a), np.asarray(b)
    d_frame = float(np.hypot(*(pa - pb)))
    if d_frame < 1.0:
        return
    lon, lat = frame.to_lonlat([pa[0], pb[0]], [pa[1], pb[1]])
    _, _, d_geo = GEOD.inv(lon[0], lat[0], lon[1], lat[1])
    assert abs(d_frame - d_geo) <= 1e-3 * d_geo


def test_utm_frame_distances_match_geodesic_at_sydney():
    """The MGA/UTM zone 56 frame near Sydney (about 1 degree off its meridian) also keeps 0.1 %."""
    frame = LocalFrame("EPSG:32756")
    lon = np.array([151.2936, 151.2814, 151.3262, 151.3140])
    lat = np.array([-33.8206, -33.8340, -33.8130, -33.8440])
    x, y = frame.to_local(lon, lat)
    for i in range(4):
        for j in range(i + 1, 4):
            _, _, d_geo = GEOD.inv(lon[i], lat[i], lon[j], lat[j])
            d = np.hypot(x[i] - x[j], y[i] - y[j])
            assert abs(d - d_geo) <= 1e-3 * d_geo


def _true_azimuth_of_grid_step(frame, lon, lat, ve_g, vn_g, dt_s=10.0):
    """Move dt_s along a grid velocity in the frame; return the geodesic azimuth and distance of the move."""
    x, y = frame.to_local(lon, lat)
    lon2, lat2 = frame.to_lonlat(x + ve_g * dt_s, y + vn_g * dt_s)
    az, _, dist = GEOD.inv(lon, lat, lon2, lat2)
    return float(az), float(dist)


@pytest.mark.parametrize("label, crs, lon, lat", [
    # UTM 33N has its central meridian at 15 E; at 19 E, 60 N the site is 220 km off it
    ("UTM 33N, 60 N, 4 deg east of the central meridian", "EPSG:32633", 19.0, 60.0),
    # default frame centred at (10 E, 60 N); the site is 20 km east of the frame's centre
    ("azimuthal equidistant, 60 N, 20 km east of the centre", None, None, 60.0),
])
def test_true_north_velocity_at_60_deg(label, crs, lon, lat):
    """A velocity due true north becomes a grid velocity turned by -gamma, and drives due north."""
    if crs is None:
        frame = LocalFrame.centred(10.0, 60.0)
        lon_arr, lat_arr = frame.to_lonlat(20_000.0, 0.0)
        lon, lat = float(lon_arr), float(lat_arr)
    else:
        frame = LocalFrame(crs)
    gamma = float(Proj(frame.crs).get_factors(lon, lat).meridian_convergence)
    assert abs(gamma) > 0.25, f"{label}: grid north should differ from true north here (gamma {gamma})"
    ve_g, vn_g = frame.true_to_grid(lon, lat, 10.0, 0.0)          # 10 m/s due true north
    grid_bearing = np.degrees(np.arctan2(float(ve_g), float(vn_g)))
    # true north lies gamma to the left of grid north (pyproj: gamma = angle true north -> grid north)
    assert grid_bearing == pytest.approx(-gamma, abs=1e-3)
    # independent of pyproj's factors: driving that grid velocity goes due north at 10 m/s
    az, dist = _true_azimuth_of_grid_step(frame, lon, lat, float(ve_g), float(vn_g))
    assert az == pytest.approx(0.0, abs=1e-3)
    assert dist == pytest.approx(100.0, rel=1e-5)
    # and back: grid_to_true of it is due north at 10 m/s
    vn, ve = frame.grid_to_true(lon, lat, ve_g, vn_g)
    assert float(vn) == pytest.approx(10.0, rel=1e-9)
    assert float(ve) == pytest.approx(0.0, abs=1e-8)


def test_grid_north_in_true_axes_is_turned_by_convergence():
    """Grid north at 19 E, 60 N in UTM 33N points gamma = 3.47 degrees east of true north."""
    frame = LocalFrame("EPSG:32633")
    vn, ve = frame.grid_to_true(19.0, 60.0, 0.0, 1.0)
    gamma = float(frame.meridian_convergence_deg(19.0, 60.0))
    assert gamma == pytest.approx(3.4655, abs=1e-3)
    assert np.degrees(np.arctan2(float(ve), float(vn))) == pytest.approx(gamma, abs=1e-3)
    # one grid metre is 1 / k true metres (UTM scale factor k = 1.00021 here)
    k = float(Proj(frame.crs).get_factors(19.0, 60.0).meridional_scale)
    assert np.hypot(float(vn), float(ve)) == pytest.approx(1.0 / k, rel=1e-6)


@SETTINGS
@given(centre=centres, off=offsets, v=st.tuples(st.floats(-20, 20), st.floats(-20, 20)))
def test_grid_true_inverse(centre, off, v):
    """Invariant: true_to_grid and grid_to_true are inverses (vectorised or not)."""
    frame = LocalFrame.centred(*centre)
    lon, lat = frame.to_lonlat(*off)
    ve_g, vn_g = frame.true_to_grid(lon, lat, v[0], v[1])
    vn, ve = frame.grid_to_true(lon, lat, ve_g, vn_g)
    assert float(vn) == pytest.approx(v[0], abs=1e-9)
    assert float(ve) == pytest.approx(v[1], abs=1e-9)


def test_vectorised_shapes():
    frame = LocalFrame.centred(151.3, -33.83)
    lon = np.full((3, 4), 151.3)
    lat = np.linspace(-33.85, -33.80, 12).reshape(3, 4)
    x, y = frame.to_local(lon, lat)
    assert x.shape == (3, 4)
    vn, ve = frame.grid_to_true(lon, lat, np.ones((3, 4)), 0.0)
    assert vn.shape == ve.shape == (3, 4)


@pytest.mark.parametrize("crs, words", [
    ("EPSG:4326", "not a projected CRS"),
    ("EPSG:999999", "not a CRS pyproj knows"),
    ("+proj=utm +zone=56 +south +units=ft", "not metres"),
])
def test_bad_crs_rejected(crs, words):
    with pytest.raises(ValueError, match=words):
        LocalFrame(crs)
