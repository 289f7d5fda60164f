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


# -- the cached (per cell) transform -------------------------------------------------------------

#: (frame, lon0, lat0): the shipped site's frame over its water; a UTM zone 5 deg off its central
#: meridian at 70 N (convergence about 4.7 deg, turning fastest with longitude); the default frame
#: at 70 N, 5 km off its centre
CELL_FRAMES = {
    "sydney-heads": (None, None, None),
    "utm33-70N": ("EPSG:32633", 20.0, 70.0),
    "aeqd-70N": ("centred", 20.0, 70.0),
}


def _cell_frame(name):
    crs, lon0, lat0 = CELL_FRAMES[name]
    if crs is None:
        from pathlib import Path

        from mav_bridge.config import load_team

        team = load_team(Path(__file__).resolve().parent.parent / "configs" / "sydney-heads" / "team.toml")
        frame = team.site.frame
        minx, miny, maxx, maxy = team.site.region.polygon.bounds
        lon_a, lat_a = (float(v) for v in frame.to_lonlat(minx, miny))
        lon_b, lat_b = (float(v) for v in frame.to_lonlat(maxx, maxy))
        return frame, (min(lon_a, lon_b), max(lon_a, lon_b)), (min(lat_a, lat_b), max(lat_a, lat_b))
    frame = LocalFrame.centred(lon0 - 0.04, lat0 - 0.02) if crs == "centred" else LocalFrame(crs)
    return frame, (lon0 - 0.05, lon0 + 0.05), (lat0 - 0.05, lat0 + 0.05)


@pytest.mark.parametrize("name", sorted(CELL_FRAMES))
def test_cell_transform_is_within_its_stated_bound_of_the_exact_one(name):
    """The transform on the Jacobian of a point's 0.001 deg cell (what the daemon uses every period)
    is within CELL_REL_ERROR (1e-5) of the exact one, relative to the exact result, both ways, at 300
    points spread over the site's cells; exact at the cells' centres; and each way the inverse of the
    other. The bound is not loose by orders: at 70 N the error reaches more than a third of it."""
    from mav_bridge.geo import CELL_REL_ERROR, JACOBIAN_CELL_DEG

    frame, (lon_lo, lon_hi), (lat_lo, lat_hi) = _cell_frame(name)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(300):
        lon, lat = rng.uniform(lon_lo, lon_hi), rng.uniform(lat_lo, lat_hi)
        vn, ve = rng.uniform(-10, 10, 2)
        eg, ng = (float(np.asarray(v)) for v in frame.true_to_grid(lon, lat, vn, ve))
        got = frame.true_to_grid_cell(lon, lat, vn, ve)
        err = np.hypot(got[0] - eg, got[1] - ng) / np.hypot(eg, ng)
        assert err <= CELL_REL_ERROR
        tn, te = (float(np.asarray(v)) for v in frame.grid_to_true(lon, lat, ve, vn))   # a grid vector
        back = frame.grid_to_true_cell(lon, lat, ve, vn)
        err_back = np.hypot(back[0] - tn, back[1] - te) / np.hypot(tn, te)
        assert err_back <= CELL_REL_ERROR
        worst = max(worst, err, err_back)
        assert frame.grid_to_true_cell(lon, lat, *got) == pytest.approx((vn, ve), abs=1e-9)
        centre = (round(lon / JACOBIAN_CELL_DEG) * JACOBIAN_CELL_DEG, round(lat / JACOBIAN_CELL_DEG) * JACOBIAN_CELL_DEG)
        exact_c = [float(np.asarray(v)) for v in frame.true_to_grid(*centre, vn, ve)]
        assert frame.true_to_grid_cell(*centre, vn, ve) == pytest.approx(exact_c, abs=1e-12)
    if name != "sydney-heads":
        assert worst > CELL_REL_ERROR / 3


def test_cell_transform_depends_on_the_point_only():
    """The cache holds one Jacobian per cell and frame: a point's result is the same whatever was asked
    before (so decide stays a function of its inputs), across two frames of the same CRS, for any
    point of the cell; a non-finite point takes the exact transform (nan, no error)."""
    a, b = LocalFrame("EPSG:32633"), LocalFrame("EPSG:32633")
    lon, lat = 20.0002, 70.0003                     # in the cell centred on (20.000, 70.000)
    first = a.true_to_grid_cell(lon, lat, 3.0, 4.0)
    b.true_to_grid_cell(lon + 0.002, lat - 0.0006, 1.0, 1.0)       # another cell
    b.true_to_grid_cell(lon - 0.0006, lat + 0.0001, 1.0, 1.0)      # same cell, another point, asked first
    assert b.true_to_grid_cell(lon, lat, 3.0, 4.0) == first
    assert a.true_to_grid_cell(lon - 0.0006, lat + 0.0001, 3.0, 4.0) == b.true_to_grid_cell(lon, lat, 3.0, 4.0)
    assert all(np.isnan(v) for v in a.true_to_grid_cell(float("nan"), lat, 3.0, 4.0))
    assert all(np.isnan(v) for v in a.grid_to_true_cell(lon, float("nan"), 3.0, 4.0))
